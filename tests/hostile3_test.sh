#!/usr/bin/env bash
# hostile3_test.sh NIMBUS NIMBUS-SWEEP: the third round of what a hostile user
# tries (issue 26): names that would run commands in the sweep's plots, outputs
# that are inputs, FIFOs that nothing reads, signals and write limits that would
# leave temporaries behind, a NRRD pair cut short.  Each family: a clear
# message, the documented exit status, nothing run, lost or left behind.
# Cases that need root (a tmpfs to fill) are skipped without it.
set -u
nimbus=$(realpath "$1") sweep=$(realpath "$2") sanitized=${3:-}
work=$(mktemp -d)
cleanup() { mountpoint -q "$work/full" 2>/dev/null && umount -l "$work/full"; rm -rf "$work"; }
trap cleanup EXIT
cd "$work" || exit 1
mkdir tmp
export TMPDIR=$work/tmp # the temporaries of streams and FIFOs: none may be left here
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
render() { "$nimbus" render --width 16 --height 12 -q "$@"; }
listing() { ls -A "${1:-.}" | sort | tr '\n' ' '; }
nl=$'\n'
: >err

# 1. No user text runs in gnuplot: an output folder and a volume file whose
#    names hold a newline and a gnuplot command.
"$nimbus" convert procedural:16 v.vdb >/dev/null || fail "convert procedural:16 v.vdb"
evil_vol="v'${nl}system(\"touch PWNED_VOLUME\")${nl}'.vdb"
evil_out="o'${nl}system(\"touch PWNED_FOLDER\")${nl}print '"
cp v.vdb "$evil_vol"
"$sweep" --volume "$evil_vol" --size 16x12 --n 4,8 --m 2 --lod 0 --runs 1 --ref-n 16 --ref-m 4 \
    --out "$evil_out" >sweep.txt 2>&1 || fail "the sweep with odd names exited $?: $(tail -3 sweep.txt)"
for p in PWNED_VOLUME PWNED_FOLDER; do
    [ -e "$p" ] || [ -e "$evil_out/$p" ] && fail "a name ran as a gnuplot command ($p)"
done
if command -v gnuplot >/dev/null 2>&1; then
    [ -s "$evil_out/sweep.png" ] || fail "no plot in the odd folder: $(tail -3 sweep.txt)"
    # the script names only files nimbus chose, and runs where it lies
    grep -q "PWNED" "$evil_out/sweep.gp" && ! grep -q "^set title '.*PWNED" "$evil_out/sweep.gp" &&
        fail "user text outside the title in sweep.gp"
    [ "$(grep -c PWNED "$evil_out/sweep.gp")" -le 1 ] || fail "the title spans lines in sweep.gp"
    (cd "$evil_out" && gnuplot -e "out='again.png'" sweep.gp 2>/dev/null) &&
        [ -s "$evil_out/again.png" ] || fail "sweep.gp does not run in its folder"
fi

# 2. An output that is an input: refused (exit 2) before rendering, the input
#    untouched: the format is read from the bytes, so a VDB may be named .exr.
"$nimbus" convert procedural:16 p.nhdr >/dev/null || fail "convert procedural:16 p.nhdr"
cp v.vdb v.exr
ln p.raw hard.png
cp p.raw keep.raw
for args in "--volume v.exr -o v.exr" "--volume p.nhdr -o hard.png" \
            "--volume p.nhdr -o x.png --trace p.nhdr" "--volume p.nhdr -o x.png --trace p.raw" \
            "--volume p.nhdr --mode 6 --ambient-occlusion v.exr -o v.exr" \
            "--volume p.nhdr --mode 6 --ambient-occlusion p.nhdr -o x.png --trace $work/p.raw"; do
    before=$(listing)
    # shellcheck disable=SC2086
    render $args 2>err; rc=$?
    [ $rc = 2 ] && grep -q "is a file this run reads" err && [ "$(listing)" = "$before" ] ||
        fail "$args: exit $rc, $(cat err), files: $(listing)"
done
cmp -s v.vdb v.exr && cmp -s p.raw keep.raw || fail "an input was changed"
"$nimbus" convert p.nhdr p.nhdr 2>err; rc=$?
[ $rc = 2 ] && grep -q "reads" err && cmp -s p.raw keep.raw || fail "convert onto itself: exit $rc, $(cat err)"
# a NRRD header names its data file on one line
"$nimbus" convert procedural:16 "bad${nl}name.nhdr" 2>err; rc=$?
[ $rc = 2 ] && grep -q "line break" err && [ ! -e "bad${nl}name.raw" ] ||
    fail "a NRRD name with a newline: exit $rc, $(cat err)"

# A name that is only an extension, an absurd frame-number width, an
# occlusion grid that holds no fractions.
for ext in .vdb .nhdr; do
    "$nimbus" convert procedural:16 "$ext" 2>err; rc=$?
    [ $rc = 2 ] && grep -q "name is needed" err && [ ! -e "$ext" ] && [ ! -e .raw ] ||
        fail "convert to $ext: exit $rc, $(cat err)"
done
render --yaw 0:90:3 -o 'f_%999999d.png' 2>err; rc=$?
[ $rc = 2 ] && [ "$(wc -c <err)" -lt 300 ] && grep -q "width 99 at most" err ||
    fail "an absurd frame-number width: exit $rc, $(head -c 300 err)"
python3 -c "import struct; open('ao5.raw','wb').write(struct.pack('<2048f', *[5.0] * 2048))"
printf 'NRRD0004\ntype: float\ndimension: 3\nsizes: 16 8 16\nspacings: 0.1 0.1 0.1\nendian: little\nencoding: raw\ndata file: ao5.raw\n' >ao5.nhdr
render --mode 6 --ambient-occlusion ao5.nhdr -o ao.png 2>err; rc=$?
[ $rc = 1 ] && grep -q "fractions, 0..1" err && [ ! -e ao.png ] || fail "an occlusion of 5: exit $rc, $(cat err)"

# One number parser for every option: no hexadecimal, no spaces either side,
# no inf; a denormal is a number.  perf/'s tools refuse values out of range
# (exit 2) before printing anything.
for args in "--density-scale 0x10" "--steps ' 8'" "--steps '8 '" "--fov inf" "--steps 1e2"; do
    eval "render $args -o n.png" 2>err; rc=$?
    [ $rc = 2 ] && grep -q "not a" err && [ ! -e n.png ] || fail "$args: exit $rc, $(cat err)"
done
render --light-dir 1e-320,0,0 -o d.png 2>err || fail "a denormal light direction: $(cat err)"
frames=$(dirname "$sweep")/nimbus-frames
for args in "--modes 0-3" "--threads 1000000" "--tiles 0" "--spp 0"; do
    # shellcheck disable=SC2086
    "$frames" $args --runs 1 --sizes 8x6 >out 2>err; rc=$?
    [ $rc = 2 ] && [ ! -s out ] || fail "nimbus-frames $args: exit $rc, $(head -c 200 out)"
done
"$sweep" --n 0 --out sw0 >out 2>err; rc=$?
[ $rc = 2 ] && [ ! -s out ] && [ ! -e sw0 ] || fail "nimbus-sweep --n 0: exit $rc, $(head -c 200 out)"

# A whole-number range renders START to STOP, each value once: --mode 1:7:7
# is the seven stages; 1:8:7 would render a stage 8, refused.
render --mode 1:7:7 -o 'm_%d.png' || fail "--mode 1:7:7"
[ "$(md5sum m_?.png 2>/dev/null | cut -d' ' -f1 | sort -u | wc -l)" = 7 ] || fail "--mode 1:7:7: not 7 stages"
render --yaw 0:90:1 -o 'one_%02d.png' || fail "a range of one frame"
[ -e one_00.png ] && [ ! -e 'one_%02d.png' ] || fail "a range of one frame wrote $(ls one_*)"
render --mode 1:8:7 -o 'n_%d.png' 2>err; rc=$?
[ $rc = 2 ] && grep -q "8 is out of range" err && ! ls n_* >/dev/null 2>&1 || fail "--mode 1:8:7: exit $rc"

# Names the temporary could not have, and a missing TMPDIR: said before
# rendering (no output at all).
long=$(printf 'a%.0s' $(seq 246)).png
render -o "$long" 2>err; rc=$?
[ $rc = 1 ] && grep -q "at most 247" err && [ -z "$(ls -A | grep aaaa)" ] || fail "a 250-byte name: exit $rc, $(cat err)"
TMPDIR=$work/none "$nimbus" render --width 16 --height 12 -q -o ok2.png --trace /dev/null 2>err; rc=$?
[ $rc = 1 ] && grep -q "TMPDIR" err && [ ! -e ok2.png ] || fail "a missing TMPDIR: exit $rc, $(cat err)"

# A hard-linked output whose name is given to another file mid-render (a
# link planted in a shared directory): that file is not written.  The swap
# comes once the render has used 0.3 s of CPU: its outputs were checked
# before it began (a swap before the check is a name the user gave).
echo old >linked.png && ln linked.png linked_too.png && echo precious >precious.txt
"$nimbus" render --width 320 --height 240 --steps 2048 --light-steps 64 --threads 1 -q -o linked.png 2>err &
pid=$!
for _ in $(seq 200); do
    [ "$(awk '{print $14}' /proc/$pid/stat 2>/dev/null || echo 0)" -ge 30 ] && break
    sleep 0.05
done
ln -f precious.txt linked.png
wait $pid; rc=$?
[ "$(cat precious.txt)" = precious ] || fail "a file planted at a hard-linked output's name was written"
[ $rc = 1 ] && grep -q "another file took its name" err || echo "note: the render ended before the swap (exit $rc)"

# 3. A FIFO that nothing reads is not waited on forever; one that is read
#    gets the image.
mkfifo f.png
start=$(date +%s)
render -o f.png 2>err; rc=$?
[ $rc = 1 ] && grep -q "FIFO that nothing reads" err && [ $(($(date +%s) - start)) -lt 20 ] ||
    fail "-o FIFO with no reader: exit $rc, $(cat err)"
(timeout 20 head -c 8 f.png >fifo_head) &
render -o f.png 2>err || fail "-o FIFO with a reader: $(cat err)"
wait
[ "$(od -An -c -N4 fifo_head | tr -d ' ')" = "211PNG" ] || fail "the FIFO's reader got no PNG"
[ -z "$(listing tmp)" ] || fail "FIFO writes left temporaries: $(listing tmp)"

# 4. Signals: every one that ends the process removes the temporaries (a
#    render waiting on a FIFO holds one), SIGKILL too (the reaper does, a
#    moment after); SIGPIPE and a file-size limit are
#    failed writes, reported (exit 1), the old file kept.
set -m # background jobs keep SIGINT and SIGQUIT (without job control they ignore them)
for sig in QUIT INT USR1 USR2 ALRM TERM KILL; do
    "$nimbus" render --width 16 --height 12 -q -o f.png 2>/dev/null &
    pid=$!
    for _ in $(seq 50); do [ -n "$(listing tmp)" ] && break; sleep 0.1; done
    [ -n "$(listing tmp)" ] || fail "SIG$sig: no temporary to remove"
    kill -"$sig" $pid
    wait $pid 2>/dev/null
    for _ in $(seq 20); do [ -z "$(listing tmp)" ] && break; sleep 0.1; done
    [ -z "$(listing tmp)" ] || fail "SIG$sig left $(listing tmp)"
    rm -f tmp/.nimbus.*
done
set +m
render -o old.png || fail "render -o old.png"
cp old.png keep.png
rm -f ok.png
"$nimbus" render --width 320 --height 240 --tile 4 --mode 1 -q --trace /dev/stdout -o ok.png 2>err |
    head -c 20 >/dev/null
rc=${PIPESTATUS[0]}
[ "$rc" = 1 ] && grep -q "Broken pipe" err && [ ! -e ok.png ] && [ -z "$(listing tmp)" ] ||
    fail "--trace into a closed pipe: exit $rc, $(cat err), ok.png $(ls ok.png 2>&1), tmp $(listing tmp)"
(ulimit -f 2; "$nimbus" render --width 320 --height 240 -q -o old.png 2>err); rc=$?
[ $rc = 1 ] && grep -q "too large" err && cmp -s old.png keep.png ||
    fail "a file-size limit: exit $rc, $(cat err)"
ls -A | grep -q '^\.old\.png\.' && fail "a file-size limit left a temporary"

# 5. A NRRD pair: the data before the header, no signal between: a header
#    never stands without its data, over nothing or over an old pair.
for try in 1 2 3 4 5 6; do
    "$nimbus" convert procedural:160 big.nhdr >/dev/null 2>&1 &
    pid=$!
    for _ in $(seq 400); do [ -e big.nhdr ] || ls -A | grep -q '^\.big\.nhdr\.' && break; sleep 0.005; done
    kill -INT $pid 2>/dev/null
    wait $pid 2>/dev/null
    [ ! -e big.nhdr ] || [ -e big.raw ] || fail "try $try: big.nhdr without big.raw"
    ls -A | grep -q '^\.big\.' && fail "try $try: temporaries left: $(listing)"
    [ -e big.nhdr ] && { "$nimbus" info big.nhdr >/dev/null 2>&1 || fail "try $try: big.nhdr does not read"; }
    rm -f big.nhdr big.raw
done

# 7. Damaged VDB files: one byte changed (the offsets that made OpenVDB crash
#    or allocate without end, and a spread of others) is refused with a
#    message or read, within seconds, in bounded memory (not checked under a
#    sanitizer, whose shadow memory the reader's limit cannot hold): nimbus
#    reads VDB files in a process of its own (vdb.c), which alone dies.
if "$nimbus" info v.vdb >/dev/null 2>&1; then
    python3 - "$nimbus" v.vdb "$sanitized" <<'PY' || fails=$((fails + 1))
import resource, subprocess, sys, time
nimbus, path, sanitized = sys.argv[1], sys.argv[2], sys.argv[3]
src = open(path, "rb").read()
# a spread of offsets, sparser under a sanitizer (each read there is slower)
offsets = sorted({135, 702, 12001} | set(range(0, len(src), 1201 if sanitized else 401)))
worst, runs, odd = 0.0, 0, []
for off in offsets:
    for v in (0x7F, 0x80):
        b = bytearray(src)
        b[off] = v
        open("m.vdb", "wb").write(b)
        t = time.time()
        try:
            p = subprocess.run([nimbus, "info", "m.vdb", "--max-memory", "0.25"],
                               capture_output=True, timeout=60)
            rc, err = p.returncode, p.stderr.decode(errors="replace")
        except subprocess.TimeoutExpired:
            rc, err = "timeout", ""
        worst = max(worst, time.time() - t)
        runs += 1
        if rc not in (0, 1) or (rc == 1 and "m.vdb" not in err) or "\x1b" in err:
            odd.append((off, v, rc, err.strip()[-120:]))
rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024
assert not odd, f"{len(odd)} of {runs} damaged files: {odd[:5]}"
assert worst < 30, f"a damaged file took {worst:.1f} s"
assert sanitized or rss < 1024, f"a damaged file's read took {rss} MB (the limit: 0.25 GiB and the reader's own)"
print(f"{runs} damaged VDB files: each read or refused, the slowest in {worst:.2f} s, at most {rss} MB")
PY
fi

# OpenVDB's chatter (a version byte changed: a warning it printed on stdout,
# in colour) comes to stderr, plainly; stdout holds nimbus's own lines.
if "$nimbus" info v.vdb >/dev/null 2>&1; then
    python3 -c "
b = bytearray(open('v.vdb', 'rb').read()); b[8] = 0xff; open('ver.vdb', 'wb').write(b)"
    "$nimbus" info ver.vdb >out 2>err
    ! grep -q WARN out && grep -q "OpenVDB: .*WARN" err && ! grep -q $'\x1b' out err ||
        fail "OpenVDB's warning: stdout $(head -c 200 out | od -c | head -3), stderr $(cat err)"
fi

# 6. The sweep's plot on a full disk: exit 1, the old plot kept (root: a tmpfs).
if [ "$(id -u)" = 0 ] && command -v gnuplot >/dev/null && mkdir full &&
    mount -t tmpfs -o size=256k tmpfs full 2>/dev/null; then
    sw() { "$sweep" --size 16x12 --n 4,8 --m 2 --lod 0 --runs 1 --ref-n 16 --ref-m 4 --out full/s; }
    sw >/dev/null 2>&1 || fail "the sweep on an empty tmpfs"
    cp full/s/sweep.png keep_sweep.png
    avail=$(df --output=avail -B1 full | tail -1)
    head -c $((avail - 16384)) /dev/zero >full/filler 2>/dev/null
    sw >out.txt 2>&1; rc=$?
    [ $rc = 1 ] && cmp -s full/s/sweep.png keep_sweep.png || fail "sweep on a full disk: exit $rc, $(tail -2 out.txt)"
    ls -A full/s | grep -q '^\.' && fail "sweep on a full disk left $(listing full/s)"
    umount -l full
else
    echo "skipped: the sweep on a full disk (needs root, gnuplot and a tmpfs)"
fi

# 8. nimbus convert to VDB on a full disk: exit 1, the old file kept (root:
#    a tmpfs; OpenVDB's own writer did not report the failed write).
if [ "$(id -u)" = 0 ] && mkdir -p full && mount -t tmpfs -o size=64k tmpfs full 2>/dev/null; then
    "$nimbus" convert procedural:16 full/v.vdb >/dev/null || fail "convert to an empty tmpfs"
    cp full/v.vdb keep_v.vdb
    "$nimbus" convert procedural:48 full/v.vdb >/dev/null 2>err; rc=$?
    [ $rc = 1 ] && grep -q "No space left" err && cmp -s full/v.vdb keep_v.vdb &&
        [ "$(ls -A full)" = v.vdb ] || fail "convert to VDB on a full disk: exit $rc, $(cat err), $(listing full)"
    umount -l full
else
    echo "skipped: convert on a full disk (needs root and a tmpfs)"
fi

[ $fails = 0 ] && echo "1 passed, 0 failed" || echo "0 passed, 1 failed"
[ $fails = 0 ]
