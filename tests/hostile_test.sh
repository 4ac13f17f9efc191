#!/usr/bin/env bash
# hostile_test.sh NIMBUS: what a hostile user tries on the command line's
# files.  A failed run exits 1 (2 for a usage error) and leaves no new file
# and no temporary; an old file survives a failed write; links, modes,
# devices and read-only files are respected; FIFOs are refused, not waited
# on; a signal leaves no temporary behind; work is bounded.  Cases that need root (a tmpfs
# to fill, another user) are skipped without it.
set -u
nimbus=$1 frames=${2:-} sanitized=${3:-}
work=$(mktemp -d)
cleanup() { mountpoint -q "$work/full" 2>/dev/null && umount -l "$work/full"; rm -rf "$work"; }
trap cleanup EXIT
cd "$work" || exit 1
fails=0 checked=0
: >err
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
render() { "$nimbus" render --width 16 --height 12 -q "$@"; }
# ls -A of a directory, so hidden temporaries count
listing() { ls -A "${1:-.}" | sort | tr '\n' ' '; }

# 3. Two outputs on one file: exit 2 before rendering, nothing written.
for args in "-o same.png --cost-map same.png" "-o x.png --trace x.png" \
            "-o y.png --cost-map ./y.png" "-o z.png --trace $work/z.png"; do
    checked=$((checked + 1))
    before=$(listing)
    # shellcheck disable=SC2086
    render $args 2>err; rc=$?
    [ $rc = 2 ] && [ "$(listing)" = "$before" ] && grep -q "one file" err ||
        fail "$args: exit $rc, $(cat err), files: $(listing)"
done
ln -s link_target.png link.png
checked=$((checked + 1))
render -o link_target.png --cost-map link.png 2>err; rc=$?
[ $rc = 2 ] || fail "an output and a link to it: exit $rc"
rm -f link.png

# 4. A failed extra output (missing directory, a directory, /dev/full)
# leaves no image: checked before rendering where it can be.
for extra in "--trace nodir/t.json" "--cost-map nodir/c.png" "--trace /dev/full" "--trace ."; do
    checked=$((checked + 1))
    before=$(listing)
    # shellcheck disable=SC2086
    render -o img.png $extra 2>err; rc=$?
    [ $rc = 1 ] && [ "$(listing)" = "$before" ] && [ "$(wc -l <err)" = 1 ] ||
        fail "$extra: exit $rc, $(cat err), files: $(listing)"
done
checked=$((checked + 1))
render -o .png 2>err; rc=$?
[ $rc = 1 ] && grep -q "name is needed" err || fail "-o .png: exit $rc: $(cat err)"

# 2. Devices stay devices, links stay links, modes stay.
checked=$((checked + 1))
render -o a.png --trace /dev/null && [ -c /dev/null ] || fail "--trace /dev/null: $(ls -l /dev/null)"
checked=$((checked + 1))
render -o b.png --trace /dev/stdout >trace.json && grep -q traceEvents trace.json ||
    fail "--trace /dev/stdout printed nothing"
checked=$((checked + 1))
render -o real.png && ln -s real.png sym.png && render --mode 3 -o sym.png &&
    [ -L sym.png ] && render --mode 3 -o direct.png && cmp -s real.png direct.png ||
    fail "a symlink was replaced or not written through"
checked=$((checked + 1))
render -o m.png && chmod 600 m.png && ln m.png hard.png && render --mode 3 -o m.png &&
    [ "$(stat -c '%a %h %i' m.png)" = "$(stat -c '600 2 %i' hard.png)" ] && cmp -s m.png direct.png ||
    fail "mode or hard link lost: $(stat -c '%a %h %i' m.png hard.png)"

# 1. A full disk keeps the old file (a 64 KiB tmpfs, as root).
if [ "$(id -u)" = 0 ] && mkdir full && mount -t tmpfs -o size=64k tmpfs full 2>/dev/null; then
    for f in prev.png prev.exr prev.jpg; do
        render --mode 3 -o "full/$f" || fail "cannot write full/$f"
    done
    cp -a full keep
    dd if=/dev/zero of=full/filler bs=4k 2>/dev/null
    for f in prev.png prev.exr prev.jpg new.png; do
        checked=$((checked + 1))
        before=$(listing full)
        "$nimbus" render --width 400 --height 300 -q -o "full/$f" 2>err; rc=$?
        [ $rc = 1 ] && [ "$(listing full)" = "$before" ] && [ "$(wc -l <err)" = 1 ] ||
            fail "full disk, $f: exit $rc, $(cat err), files: $(listing full)"
        [ ! -e "keep/$f" ] || cmp -s "full/$f" "keep/$f" || fail "full disk: $f was damaged"
    done
    checked=$((checked + 1))
    "$nimbus" render --width 400 --height 300 -q -o ok.png --trace full/t.json 2>err; rc=$?
    [ $rc = 1 ] && [ ! -e ok.png ] || fail "a trace on a full disk: exit $rc, ok.png $(ls ok.png 2>&1)"
    umount -l full
else
    echo "skipped: the full disk (needs root and a tmpfs)"
fi

# 2. A read-only file of another user, from an unprivileged user, in a
# directory that user may write: refused, not replaced (as root).
if [ "$(id -u)" = 0 ] && command -v setpriv >/dev/null && id nobody >/dev/null 2>&1; then
    mkdir -m 755 ro && chown nobody ro && chmod 755 "$work"
    render -o ro/theirs.png && chmod 444 ro/theirs.png
    cp ro/theirs.png keep_theirs.png
    checked=$((checked + 1))
    setpriv --reuid=nobody --regid=nogroup --clear-groups "$nimbus" render --mode 3 --width 16 \
        --height 12 -q -o "$work/ro/theirs.png" 2>err; rc=$?
    [ $rc = 1 ] && cmp -s ro/theirs.png keep_theirs.png && [ "$(stat -c %U ro/theirs.png)" = root ] &&
        grep -q "Permission denied" err || fail "a read-only file: exit $rc, $(cat err)"
else
    echo "skipped: another user's read-only file (needs root and setpriv)"
fi

# 4. A signal during the write leaves no temporary (a large image, so the
# signal falls in its write some of the time; never a temporary left).
for sig in INT TERM; do
    for delay in 0.3 0.6 0.9 1.2; do
        checked=$((checked + 1))
        mkdir -p sig && rm -rf sig/* sig/.[!.]* 2>/dev/null
        "$nimbus" render --mode 1 --width 6000 --height 6000 -q -o sig/big.png 2>/dev/null &
        pid=$!
        sleep "$delay"; kill -s "$sig" $pid 2>/dev/null; wait $pid 2>/dev/null
        left=$(ls -A sig | grep -v '^big.png$')
        [ -z "$left" ] || fail "SIG$sig after $delay s left: $left"
    done
done

# 6. FIFOs, directories and devices as volumes are refused at once.
mkfifo fifo.nhdr
printf 'NRRD0004\ntype: uint8\ndimension: 3\nsizes: 2 2 2\nspacings: 1 1 1\nencoding: raw\ndata file: fifo.raw\n' >h.nhdr
mkfifo fifo.raw
mkdir -p dp && mkfifo dp/other.raw
sed 's/fifo.raw/other.raw/' h.nhdr >h2.nhdr
for v in ./fifo.nhdr ./h.nhdr /dev/zero . "NIMBUS_DATA_PATH=$work/dp ./h2.nhdr"; do
    checked=$((checked + 1))
    if [ "${v#NIMBUS}" != "$v" ]; then
        env "${v%% *}" timeout 20 "$nimbus" render -q -o fifo.png --volume "${v#* }" 2>err
    else
        timeout 20 "$nimbus" render -q -o fifo.png --volume "$v" 2>err
    fi
    rc=$?
    [ $rc = 1 ] && grep -q "regular file\|directory" err || fail "--volume $v: exit $rc, $(cat err)"
done

# 13. Messages say what and why.
msg_check() { # msg_check WANT-REGEX ARGS...: exit 1 or 2, one line, matching
    local want=$1; shift
    checked=$((checked + 1))
    "$@" >/dev/null 2>err; local rc=$?
    { [ $rc = 1 ] || [ $rc = 2 ]; } && [ "$(wc -l <err)" = 1 ] && grep -q -- "$want" err ||
        fail "$*: exit $rc, $(head -c 300 err)"
}
mkdir -p dd && cp h.nhdr dd/h.nhdr && mkdir dd/fifo.raw
msg_check "'dd/fifo.raw': is a directory" "$nimbus" render -q -o m.png --volume dd/h.nhdr
mkdir -p dl && cp h.nhdr dl/h.nhdr && ln -s fifo.raw dl/fifo.raw
msg_check "symbolic links" "$nimbus" render -q -o m.png --volume dl/h.nhdr
msg_check "from NIMBUS_KERNEL" env NIMBUS_KERNEL=junk "$nimbus" render -q -o m.png
long=$(printf 'd%.0s' $(seq 1 200))
long="$long/$long/$long/$long/$long/$long/$long/$long" # 1600 characters: the reason still shows
msg_check "No such file or directory" "$nimbus" render -q -o "$long/x.png"
msg_check "cannot write" "$nimbus" render -q -o m.png --trace nodir/t.json
checked=$((checked + 1))
"$nimbus" render -q -o tiny.png --light-dir 1e-300,0,0 && "$nimbus" render -q -o unit.png --light-dir 1,0,0 &&
    cmp -s tiny.png unit.png || fail "--light-dir 1e-300,0,0 is not the direction 1,0,0"

# 9. Bounded work: an estimate before a long render; --max-seconds refuses
# it, or stops it when it runs over; nothing written either way.
checked=$((checked + 1))
start=$(date +%s)
"$nimbus" render --steps 1000000 --light-steps 1000000 --max-seconds 60 -o months.png 2>err; rc=$?
[ $rc = 1 ] && grep -q "estimated at about .* days" err && [ ! -e months.png ] &&
    [ $(($(date +%s) - start)) -lt 30 ] || fail "N = M = 1e6: exit $rc, $(cat err)"
checked=$((checked + 1))
"$nimbus" render --mode 4 --steps 100000 --max-seconds 2 -o long.png 2>err; rc=$?
[ $rc = 1 ] && grep -q -- "--max-seconds" err && [ "$(wc -l <err)" = 1 ] && [ ! -e long.png ] &&
    [ -z "$(ls -A | grep long)" ] || fail "--max-seconds 2: exit $rc, $(cat err)"
checked=$((checked + 1))
"$nimbus" render --max-seconds -1 -o neg.png 2>err; rc=$?
[ $rc = 2 ] || fail "--max-seconds -1: exit $rc"

# 7. nimbus-frames under a memory limit: "out of memory", not a crash
# (not under the sanitizers, whose shadow memory a limit breaks).
if [ -n "$frames" ] && [ -z "$sanitized" ]; then
    checked=$((checked + 1))
    (ulimit -v 1500000; "$frames" --sizes 16384x16384 --runs 1 --modes 1 >out 2>err); rc=$?
    [ $rc = 1 ] && grep -q "out of memory" err || fail "nimbus-frames 16384x16384 in 1.5 GB: exit $rc, $(cat err)"
fi

echo "$checked cases checked, $fails failures"
[ $fails = 0 ]
