#!/usr/bin/env bash
# convert_test.sh NIMBUS: `nimbus convert` and `nimbus info` from the
# command line: NRRD to VDB and back is the same grid, the VDB renders the
# NRRD's image, bad requests exit 1 or 2 with one line and write nothing.
# Skipped (77) when the build has no OpenVDB.
set -u
nimbus=$1
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work" || exit 1
fails=0 checked=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
if ! "$nimbus" --version | grep -q OpenVDB; then echo "skipped: no OpenVDB in this build"; exit 77; fi

# the procedural cloud: to VDB, back to an 8-bit NRRD, the same bytes
checked=$((checked + 1))
"$nimbus" convert procedural p.vdb >out 2>err && "$nimbus" convert p.vdb p.nhdr --type uint8 >out 2>err &&
    "$nimbus" convert procedural q.nhdr >out 2>err && cmp -s p.raw q.raw ||
    fail "procedural -> VDB -> NRRD is not the same grid: $(cat err)"
checked=$((checked + 1))
grep -q "type: uint8" p.nhdr && grep -q "sizes: 128 64 128" p.nhdr || fail "p.nhdr: $(cat p.nhdr)"
# the VDB renders the NRRD's image: byte for byte in these stages (the
# floats of every stage within 1e-6: test_vdb)
for mode in 1 4; do
    checked=$((checked + 1))
    "$nimbus" render -q --mode "$mode" --volume p.vdb -o v.png && "$nimbus" render -q --mode "$mode" -o n.png &&
        cmp -s v.png n.png || fail "stage $mode: the VDB's image differs from the NRRD's"
done
# to a float NRRD
checked=$((checked + 1))
"$nimbus" convert procedural f.nhdr --type float >/dev/null && grep -q "type: float" f.nhdr &&
    [ "$(stat -c %s f.raw)" = $((128 * 64 * 128 * 4)) ] || fail "a float NRRD"
# info on both formats
checked=$((checked + 1))
"$nimbus" info p.vdb procedural >info.txt 2>&1 && [ "$(grep -c "texels *128 x 64 x 128" info.txt)" = 2 ] &&
    grep -q "occupancy" info.txt && grep -q "memory" info.txt && grep -q "framing *scale 1:" info.txt &&
    grep -q "density (float, fog volume): voxels 0.02 x 0.02 x 0.02, .* active in .*, read as 128 x 64 x 128 texels" info.txt ||
    fail "info: $(cat info.txt)"
# a VDB written sparse: only its occupied voxels active (443 of the 16 x 8 x
# 16 texels of procedural:16), its box kept (in its metadata)
checked=$((checked + 1))
"$nimbus" convert procedural:16 s16.vdb >/dev/null && "$nimbus" info s16.vdb >s16.txt &&
    grep -q "density (float, fog volume): .*, 443 active in 14 x 6 x 13 (index 1, 1, 2 \.\. 14, 6, 14), .* read as 16 x 8 x 16 texels" s16.txt ||
    fail "a sparse VDB: $(cat s16.txt)"
# a downsampled read
checked=$((checked + 1))
"$nimbus" info p.vdb --downsample 2 | grep -q "64 x 32 x 64" || fail "info --downsample 2"
# bad requests: exit, one line, no file
bad() { # bad CODE ARGS...
    local want=$1; shift
    checked=$((checked + 1))
    rm -f out.vdb out.nhdr out.raw
    "$nimbus" "$@" >out 2>err; local rc=$?
    [ $rc = "$want" ] && [ "$(wc -l <err)" = 1 ] && [ ! -e out.vdb ] && [ ! -e out.nhdr ] &&
        [ ! -e out.raw ] && [ -z "$(ls -A | grep '^\.')" ] ||
        fail "$*: exit $rc (want $want), $(cat err)"
}
bad 1 convert no_such_volume out.vdb
bad 2 convert procedural out.xyz
bad 1 convert procedural nodir/out.vdb
bad 2 convert procedural
bad 2 convert procedural out.vdb --type int
bad 2 convert p.vdb out.nhdr --downsample 0
bad 1 convert p.vdb out.nhdr --grid nosuch
bad 1 convert p.vdb out.nhdr --max-memory 0.001
grep -q -- "--downsample" err || fail "the memory limit does not name --downsample: $(cat err)"
bad 1 convert q.nhdr out.vdb --grid density
bad 1 info p.raw
bad 1 render -q -o out.png --volume p.vdb --grid nosuch
bad 2 render -q -o out.png --volume p.vdb --downsample 99
head -c 5000 p.vdb >cut.vdb
bad 1 info cut.vdb

echo "$checked cases checked, $fails failures"
[ $fails = 0 ]
