#!/usr/bin/env bash
# mpi_test.sh NIMBUS NIMBUS-MPI NIMBUS-SWEEP: nimbus-mpi on this machine's
# cores (mpirun --oversubscribe): stills over 1, 2 and 3 ranks are the
# one-process images byte for byte (several stages, both ways of sharing,
# the trace and the cost map too); a sequence over 2 ranks writes the same
# files; a sweep over 2 ranks gives the same figures (times aside); a rank
# that fails stops every rank cleanly; a rank killed mid-frame ends the
# job within a bounded time with no file left; a rank killed mid-sequence,
# while its frame's temporary exists, ends the job within a round, and its
# temporary is removed (nimbus's reaper).
set -u
nimbus=$1 mpi=$2 sweep=$3
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work" || exit 1
fails=0 checked=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
# The pid of rank R of the job whose command line holds PATTERN (not its
# reaper, which has the rank's command line and environment too).
rank_pid() {
    local p
    for p in $(pgrep -f "$2"); do
        [ "$(cat /proc/"$p"/comm 2>/dev/null)" = nimbus-mpi ] &&
            tr '\0' '\n' </proc/"$p"/environ 2>/dev/null | grep -qx "OMPI_COMM_WORLD_RANK=$1" &&
            echo "$p" && return
    done
}
command -v mpirun >/dev/null || { echo "skipped: no mpirun"; exit 77; }
# OpenMPI's hardware discovery (hwloc's GL plugin) connects to X displays:
# the ranks keep off the viewer test's Xvfb, which may come and go meanwhile
unset DISPLAY
export HWLOC_COMPONENTS=-gl
run=(mpirun --oversubscribe)
[ "$(id -u)" = 0 ] && run+=(--allow-run-as-root)

small=(--width 70 --height 45 --tile 16 --threads 1 --steps 24 --light-steps 6)
# stills: 1, 2, 3 ranks, both sharings, against one process
for scene in "--mode 1" "--mode 5" "--mode 7 --spp 2" "--mode 6 --light deep --composite physical"; do
    "$nimbus" render -q "${small[@]}" $scene -o one.exr || fail "render $scene"
    for k in 1 2 3; do
        for share in dynamic static; do
            checked=$((checked + 1))
            rm -f k.exr
            "${run[@]}" -np $k "$mpi" render -q --share $share "${small[@]}" $scene -o k.exr \
                >out 2>err && cmp -s one.exr k.exr ||
                fail "$scene over $k ranks ($share): not the one-process image: $(cat err)"
        done
    done
done

# the trace: every tile once, each rank its own process track; the cost map
checked=$((checked + 1))
"$nimbus" render -q "${small[@]}" --mode 5 --cost-map cost1.png -o one.png || fail "render cost map"
"${run[@]}" -np 2 "$mpi" render "${small[@]}" --mode 5 --trace t.json --cost-map cost2.png \
    --balance -o two.png >out 2>err || fail "2 ranks with --trace: $(cat err)"
cmp -s one.png two.png && cmp -s cost1.png cost2.png || fail "the cost map or image over 2 ranks differs"
grep -q "^rank 1: .* tiles" out && grep -q "sharing of 15 tiles over 2 ranks" out ||
    fail "--balance: $(cat out)"
python3 - t.json <<'PY' || fails=$((fails + 1))
import json, sys
d = json.load(open(sys.argv[1]))
ev = [e for e in d["traceEvents"] if e["ph"] == "X"]
assert sorted(e["name"] for e in ev) == sorted(f"tile {i}" for i in range(15)), "tiles"
procs = {e["pid"]: e["args"]["name"] for e in d["traceEvents"]
         if e["ph"] == "M" and e["name"] == "process_name"}
assert procs == {1: "rank 0", 2: "rank 1"}, procs
assert {e["pid"] for e in ev} <= {1, 2}
print("trace: 15 tiles, each once, on the tracks of 2 ranks")
PY

# a sequence of 5 frames over 2 ranks: the same 5 files
checked=$((checked + 1))
"$nimbus" render -q "${small[@]}" --mode 6 --yaw 0:360:5 -o one_%d.png || fail "the sequence"
"${run[@]}" -np 2 "$mpi" render "${small[@]}" --mode 6 --yaw 0:360:5 -o two_%d.png >out 2>err ||
    fail "the sequence over 2 ranks: $(cat err)"
for i in 0 1 2 3 4; do
    cmp -s one_$i.png two_$i.png || fail "frame $i of the sequence over 2 ranks differs"
done
grep -q "5 frames .* x 2 ranks" out || fail "the sequence's summary: $(cat out)"

# a sweep over 2 ranks: the same figures but the times (and the Pareto
# flags, which follow the times)
checked=$((checked + 1))
opts=(--size 24x18 --n 8,16,32 --m 4,8 --lod 0,1 --runs 1 --ref-n 128 --ref-m 32 --threads 1)
"$sweep" "${opts[@]}" --out s1 >s1.txt 2>&1 || fail "the sweep"
"${run[@]}" -np 2 "$mpi" sweep "${opts[@]}" --out s2 >s2.txt 2>&1 || fail "the sweep over 2 ranks: $(tail -3 s2.txt)"
figures() { cut -d, -f1-3,8-10,12-15 "$1"; }
[ -s s2/sweep.csv ] && [ "$(figures s1/sweep.csv)" = "$(figures s2/sweep.csv)" ] ||
    fail "the sweep's figures over 2 ranks differ"
[ "$(wc -l < s2/sweep.csv)" = 8 ] || fail "the sweep over 2 ranks has $(wc -l < s2/sweep.csv) lines"

# a rank that fails (rank 1 cannot make its renderer): every rank stops,
# rank 0 says why it stopped, nothing is written
checked=$((checked + 1))
rm -f k.png
"${run[@]}" -np 1 "$mpi" render "${small[@]}" -o k.png : -np 1 env NIMBUS_KERNEL=avx9 "$mpi" render \
    "${small[@]}" -o k.png >out 2>err
rc=$?
[ $rc != 0 ] && [ ! -e k.png ] && grep -q "another rank failed" err && grep -q "rank 1: .*avx9" err ||
    fail "a failing rank: exit $rc, $(cat err)"

# bad options: exit 2, one message
checked=$((checked + 1))
"${run[@]}" -np 2 "$mpi" render --share sometimes -o k.png >out 2>err
rc=$?
[ $rc = 2 ] && [ "$(grep -c "not dynamic or static" err)" = 1 ] && [ ! -e k.png ] ||
    fail "--share sometimes: exit $rc, $(cat err)"
"${run[@]}" -np 2 "$mpi" render --steps 0 -o k.png >out 2>err
rc=$?
[ $rc = 2 ] && [ "$(grep -c "steps" err)" = 1 ] || fail "--steps 0 over 2 ranks: exit $rc, $(cat err)"
"${run[@]}" -np 1 "$mpi" render --help | grep -q "share dynamic" || fail "--help"

# ranks that would render different scenes (MPMD: other stages, yaws,
# frame counts, or another copy of the volume): exit 2, nothing written
"$nimbus" convert procedural:16 a.nhdr >/dev/null && "$nimbus" convert procedural:24 b.nhdr >/dev/null ||
    fail "convert procedural"
for pair in "--mode 5|--mode 1" "--yaw 10|--yaw 20" "--yaw 0:90:4 -o s_%d.png|--yaw 0:90:3 -o s_%d.png" \
            "--volume a.nhdr|--volume b.nhdr"; do
    checked=$((checked + 1))
    rm -f x.png s_*.png
    IFS='|' read -r one two <<<"$pair"
    # shellcheck disable=SC2086
    timeout 120 "${run[@]}" -np 1 "$mpi" render -q "${small[@]}" -o x.png $one : \
        -np 1 "$mpi" render -q "${small[@]}" -o x.png $two >out 2>err
    rc=$?
    [ $rc = 2 ] && grep -q "different scenes" err && [ -z "$(ls x.png s_*.png 2>/dev/null)" ] ||
        fail "ranks given $one and $two: exit $rc, $(cat err)"
done
# the same options, each rank in its own folder: the same copy of the data
# renders; a copy with one byte changed (a stale copy) is refused
mkdir -p r0 r1
cp a.nhdr a.raw r0/ && cp a.nhdr a.raw r1/
checked=$((checked + 1))
timeout 120 "${run[@]}" -np 1 -wdir r0 "$mpi" render -q "${small[@]}" --volume a.nhdr -o x.png : \
    -np 1 -wdir r1 "$mpi" render -q "${small[@]}" --volume a.nhdr -o x.png >out 2>err &&
    [ -s r0/x.png ] || fail "two ranks given copies of one volume: $(cat err)"
rm -f r0/x.png
printf '\001' | dd of=r1/a.raw bs=1 seek=100 conv=notrunc 2>/dev/null
checked=$((checked + 1))
timeout 120 "${run[@]}" -np 1 -wdir r0 "$mpi" render -q "${small[@]}" --volume a.nhdr -o x.png : \
    -np 1 -wdir r1 "$mpi" render -q "${small[@]}" --volume a.nhdr -o x.png >out 2>err
rc=$?
[ $rc = 2 ] && grep -q "different scenes" err && [ ! -e r0/x.png ] ||
    fail "a rank with a stale copy of the data: exit $rc, $(cat err)"
# a bad option on one rank only: every rank ends, exit 2, its message said
checked=$((checked + 1))
rm -f x.png
timeout 120 "${run[@]}" -np 1 "$mpi" render -q "${small[@]}" -o x.png : \
    -np 1 "$mpi" render -q "${small[@]}" --steps 0 -o x.png >out 2>err
rc=$?
[ $rc = 2 ] && grep -q "steps" err && grep -q "another rank's options" err && [ ! -e x.png ] ||
    fail "a bad option on rank 1 only: exit $rc, $(cat err)"

# --max-seconds: refused before, or stopped during, the frame on every
# rank together; said once; nothing written
checked=$((checked + 1))
"${run[@]}" -np 2 "$mpi" render --width 640 --height 480 --steps 1024 --light-steps 32 --max-seconds 0.2 \
    -o slow.png >out 2>err
rc=$?
[ $rc = 1 ] && [ ! -e slow.png ] && [ "$(grep -c -- "--max-seconds" err)" = 1 ] ||
    fail "--max-seconds over 2 ranks: exit $rc, $(cat err)"

# a rank killed mid-frame: the job ends, within a bounded time, with no
# image and no temporary left
checked=$((checked + 1))
start=$(date +%s)
timeout 120 "${run[@]}" -np 2 "$mpi" render --width 640 --height 480 --steps 4096 --light-steps 64 \
    -o killed.png >out 2>err &
job=$!
victim=
for _ in $(seq 100); do
    sleep 0.1
    victim=$(rank_pid 1 "nimbus-mpi render --width 640")
    [ -n "$victim" ] && break
done
sleep 1
[ -n "$victim" ] && kill -KILL "$victim"
wait $job
rc=$?
took=$(($(date +%s) - start))
[ -n "$victim" ] && [ $rc != 0 ] && [ $rc != 124 ] && [ $took -lt 60 ] ||
    fail "the killed rank: pid ${victim:-none}, exit $rc after $took s: $(tail -3 err)"
ls -A | grep -q killed && fail "the killed job left $(ls -A | grep killed)"
pgrep -f "nimbus-mpi render --width 640" && fail "ranks are still running"

# a rank failing mid-sequence (frame 1 a FIFO nobody reads: refused after
# 3 s) stops the other a round later: frames 0 and 2 of 400, exit 1, each
# rank's message once
checked=$((checked + 1))
mkdir fifo && mkfifo fifo/f_001.png
timeout 120 "${run[@]}" -np 2 "$mpi" render -q --width 64 --height 48 --steps 16 --light-steps 4 \
    --yaw 0:360:400 -o fifo/f_%03d.png >out 2>err
rc=$?
frames=$(cd fifo && ls -A | grep -v f_001.png | tr '\n' ' ')
[ $rc = 1 ] && [ "$frames" = "f_000.png f_002.png " ] && [ "$(grep -c "f_001.png" err)" = 1 ] &&
    [ "$(grep -c "another rank failed" err)" = 1 ] ||
    fail "a rank failing mid-sequence: exit $rc, frames $frames; $(cat err)"

# a rank killed mid-sequence, its frame's temporary there: frame 1 (rank
# 1's first) is a FIFO, so rank 1 waits for a reader with the frame in a
# temporary in TMPDIR (.nimbus.XXXXXX; OpenMPI keeps its session there too).  Rank 0 goes a round further, then waits on rank 1:
# frames 0 and 2 of 400 are written, no others; the kill ends the job; the
# temporary is gone.
checked=$((checked + 1))
mkdir seq tmp && mkfifo seq/f_001.png
start=$(date +%s)
TMPDIR=$work/tmp timeout 120 "${run[@]}" -np 2 "$mpi" render --width 64 --height 48 --steps 16 \
    --light-steps 4 --yaw 0:360:400 -o seq/f_%03d.png >out 2>err &
job=$!
victim=
for _ in $(seq 100); do
    sleep 0.1
    victim=$(rank_pid 1 "nimbus-mpi render --width 64")
    # rank 1 waits on its FIFO with the temporary; rank 0 has written frame 2
    [ -n "$victim" ] && ls -A tmp | grep -q '^\.nimbus\.' && [ -e seq/f_002.png ] && break
done
left=$(ls -A tmp | grep '^\.nimbus\.')
[ -n "$victim" ] && kill -KILL "$victim"
wait $job
rc=$?
took=$(($(date +%s) - start))
sleep 0.5 # the reaper's moment
frames=$(cd seq && ls -A | grep -v f_001.png | tr '\n' ' ')
[ -n "$victim" ] && [ -n "$left" ] && [ $rc != 0 ] && [ $rc != 124 ] && [ $took -lt 60 ] &&
    [ "$frames" = "f_000.png f_002.png " ] && ! ls -A tmp | grep -q '^\.nimbus\.' ||
    fail "a rank killed mid-sequence: pid ${victim:-none}, temporary '${left}', exit $rc after" \
        "$took s; frames: $frames; left in TMPDIR: $(ls -A tmp | grep '^\.nimbus\.'); $(tail -3 err)"

echo "$((checked - fails)) passed, $fails failed"
[ $fails = 0 ]
