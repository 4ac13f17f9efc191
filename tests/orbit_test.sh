#!/usr/bin/env bash
# tests/orbit_test.sh NIMBUS-FRAMES: nimbus-frames --orbit drives both modes
# along the turn and reports their errors; bad values exit 2 before any
# output.
set -u
frames=$1
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
fail() { echo "FAIL: $*" >&2; exit 1; }
"$frames" --orbit 0.2 --still 0.1 --sizes 64x48 --modes 6 --light deep --reference-spp 2 \
    > "$dir/out" 2> "$dir/err" || fail "the orbit: exit $?, $(cat "$dir/err")"
for mode in temporal preview; do
    line=$(grep "^$mode: [0-9]* frames in" "$dir/out") || fail "no $mode summary: $(cat "$dir/out")"
    # the error along the turn is a number, not nan
    echo "$line" | grep -Eq "; error [0-9.]+% \(practice's single pass [0-9.]+%\)" ||
        fail "$mode: no error measured: $line"
done
[ "$(grep -c '^| [0-9.]* | [0-9.]* | [0-9]* | [0-9]*% | [0-9.]*% | [0-9.]*% |$' "$dir/out")" -ge 2 ] ||
    fail "no rows of frames: $(cat "$dir/out")"
for bad in "--block 9" "--block 0" "--temporal maybe" "--budget -1" "--reference-spp 0" "--orbit 0"; do
    # shellcheck disable=SC2086
    "$frames" $bad --sizes 64x48 --modes 6 > "$dir/out" 2> "$dir/err"
    rc=$?
    [ $rc = 2 ] || fail "$bad: exit $rc, not 2"
    [ ! -s "$dir/out" ] || fail "$bad: printed $(head -c 200 "$dir/out")"
done
echo "ok"
