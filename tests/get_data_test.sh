#!/usr/bin/env bash
# get_data_test.sh GET-DATA NIMBUS SHARED: scripts/get-data against a
# file:// mirror (the practice's volumes in ../shared/volumes): it fetches
# the four files with their checksums, keeps good files, replaces a damaged
# one, refuses a mirror whose file is wrong, leaves no partial file, and
# nimbus finds what it fetched.
set -u
get=$1 nimbus=$2 shared=$3
[ -f "$shared/disney_cloud.data" ] || { echo "skipped: no $shared"; exit 77; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fails=0
check() { if ! eval "$1"; then echo "FAIL: $2"; fails=$((fails + 1)); fi; }
export NIMBUS_DATA_URL=file://$shared
"$get" "$work/d" >"$work/log" 2>&1
check '[ $? = 0 ]' "first fetch failed: $(cat "$work/log")"
for f in disney_cloud disney_cloud_ao bunny cloud; do
    check 'cmp -s "$shared/$f.data" "$work/d/$f.data"' "$f.data differs from the mirror"
done
"$get" "$work/d" >"$work/log" 2>&1
check 'grep -c "is there" "$work/log" | grep -qx 4' "a second run fetched again: $(cat "$work/log")"
printf 'x' | dd of="$work/d/bunny.data" bs=1 seek=100 conv=notrunc 2>/dev/null
"$get" "$work/d" >"$work/log" 2>&1
check 'cmp -s "$shared/bunny.data" "$work/d/bunny.data"' "a damaged bunny.data was kept"
# a mirror with a wrong file: refused, the good copy stays, nothing half-written
mkdir -p "$work/bad" "$work/e"
cp "$shared"/*.data "$work/bad/"
printf 'x' | dd of="$work/bad/cloud.data" bs=1 seek=7 conv=notrunc 2>/dev/null
NIMBUS_DATA_URL=file://$work/bad "$get" "$work/e" >"$work/log" 2>&1
check '[ $? != 0 ]' "a wrong cloud.data was accepted"
check '[ ! -e "$work/e/cloud.data" ]' "a wrong cloud.data was written"
check '[ -z "$(ls -A "$work/e" | grep "^\.")" ]' "partial files left: $(ls -A "$work/e")"
check 'grep -q "SHA-256" "$work/log"' "no checksum message: $(cat "$work/log")"
# a wrong file already there and the mirror unreachable: it is not left
# where nimbus reads it (moved to NAME.bad), and get-data fails
mkdir -p "$work/g"
cp "$shared/bunny.data" "$work/g/bunny.data"
printf 'x' | dd of="$work/g/bunny.data" bs=1 seek=100 conv=notrunc 2>/dev/null
NIMBUS_DATA_URL=file://$work/nowhere "$get" "$work/g" >"$work/log" 2>&1
rc=$?
check '[ $rc != 0 ] && [ ! -e "$work/g/bunny.data" ] && [ -e "$work/g/bunny.data.bad" ]' \
    "a wrong bunny.data stayed: $(ls -A "$work/g"), $(cat "$work/log")"
check '[ -z "$(ls -A "$work/g" | grep "^\.")" ]' "failed downloads left $(ls -A "$work/g")"
# a mirror that lacks a file
rm "$work/bad/bunny.data"
NIMBUS_DATA_URL=file://$work/bad "$get" "$work/f" >"$work/log" 2>&1
check '[ $? != 0 ] && grep -q "cannot download" "$work/log"' "a missing file went unsaid"
# the default directory is one nimbus searches
XDG_DATA_HOME=$work/xdg "$get" >"$work/log" 2>&1
check '[ -f "$work/xdg/nimbus/volumes/bunny.data" ]' "no default directory: $(cat "$work/log")"
# (a name found nowhere else: the build's data directory has the practice's files too)
cp "$work/xdg/nimbus/volumes/bunny.data" "$work/xdg/nimbus/volumes/only_here.data"
mkdir -p "$work/h"
printf 'NRRD0004\ntype: uint8\ndimension: 3\nsizes: 64 64 64\nencoding: raw\nspacings: 0.03125 0.03125 0.03125\ndata file: only_here.data\n' >"$work/h/b.nhdr"
(cd "$work" && XDG_DATA_HOME=$work/xdg NIMBUS_DATA_PATH= "$nimbus" render -q --volume h/b.nhdr \
    --width 8 --height 6 -o b.png) >"$work/log" 2>&1
check '[ -s "$work/b.png" ]' "nimbus did not find what get-data fetched: $(cat "$work/log")"
(cd "$work" && XDG_DATA_HOME=$work/nowhere HOME=$work NIMBUS_DATA_PATH= "$nimbus" render -q \
    --volume h/b.nhdr --width 8 --height 6 -o c.png) >"$work/log" 2>&1
check '[ ! -e "$work/c.png" ] && grep -q "scripts/get-data" "$work/log"' \
    "a missing data file does not point to scripts/get-data: $(cat "$work/log")"
echo "get-data: $fails failures"
[ "$fails" = 0 ]
