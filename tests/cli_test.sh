#!/usr/bin/env bash
# cli_test.sh NIMBUS: the command line's contract.  Every bad value exits 2
# with one line on stderr and writes no file; load and write failures exit
# 1 and leave no file; --help tells the truth about the options.
set -u
nimbus=$1
readme=$(cd "$(dirname "$0")/.." && pwd)/README.md
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
cd "$work" || exit 1
fails=0 checked=0

expect() { # expect CODE ARGS...: exit code CODE, one stderr line on error, no out.png
    local want=$1; shift
    rm -f out.png
    "$nimbus" render --width 8 --height 6 -q -o out.png "$@" >stdout 2>stderr
    local rc=$? lines
    lines=$(wc -l <stderr)
    checked=$((checked + 1))
    if [ "$rc" != "$want" ]; then
        echo "FAIL: render $* exited $rc, want $want: $(head -c 300 stderr)"; fails=$((fails + 1))
    elif [ "$want" != 0 ] && [ -e out.png ]; then
        echo "FAIL: render $* wrote out.png"; fails=$((fails + 1))
    elif [ "$want" != 0 ] && [ "$lines" != 1 ]; then
        echo "FAIL: render $* printed $lines lines on stderr, want 1"; fails=$((fails + 1))
    elif [ "$want" = 0 ] && [ ! -s out.png ]; then
        echo "FAIL: render $* wrote no image"; fails=$((fails + 1))
    fi
}

# Every numeric option with the values that must be refused.
for opt in --mode --steps --light-steps --width --height --threads --tile; do
    for v in abc "" 1.5 -1 0x 99999999999999999999 nan inf 1e3x; do
        expect 2 "$opt" "$v"
    done
done
for opt in --absorption --scattering --light-color --ambient --shadow-lod --distance \
           --pitch --yaw --fov --light-time; do
    for v in abc "" nan NaN inf -inf 1e999 1e300 -1e300 1,2 ,, 1,,2 0x1p3q; do
        expect 2 "$opt" "$v"
    done
done
for opt in --absorption --scattering --light-color --ambient --shadow-lod --distance --fov; do
    expect 2 "$opt" -1
done
# A missing value, for every option that takes one.
for opt in --mode --steps --light-steps --absorption --scattering --light-color --ambient \
           --background --shadow-lod --composite --width --height --distance --pitch --yaw --fov \
           --light-time --light-dir --volume --kernel --threads --tile -o --light \
           --min-transmittance --ambient-occlusion; do
    expect 2 "$opt"
done
expect 2 --steps 0
expect 2 --light-steps 0
expect 2 --width 0
expect 2 --height 0
expect 2 --mode 0
expect 2 --mode 8
expect 2 --fov 0
expect 2 --fov 180
expect 2 --tile 0
expect 2 --threads 100000
expect 2 --steps 1000001
expect 2 --light-dir 0,0,0
expect 2 --light-dir 1,2
expect 2 --background 1,2,3,4
expect 2 --composite nice
expect 2 --light deep-fried
expect 2 --light ""
expect 2 --min-transmittance -0.1
expect 2 --min-transmittance 1.5
expect 2 --min-transmittance nan
expect 2 --max-seconds abc
expect 2 --max-seconds -1
expect 2 --max-seconds inf
expect 2 --ambient-occlusion ""
expect 2 --kernel avx9
expect 2 --volume ""
expect 2 --scattering 1,2,3            # per-channel needs mode 7
expect 2 --mode 4 --absorption 1,2,3
expect 2 --frobnicate
expect 2 --steps                        # missing value
expect 2 extra-argument
expect 2 -o out.xyz
expect 2 --cost-map cost.xyz
expect 2 --trace ''
# Load and write failures: exit 1, no file.
expect 1 --volume no_such_volume
expect 1 --mode 6 --ambient-occlusion no_such_volume
expect 1 --volume /nonexistent/x.nhdr
rm -f out.png
"$nimbus" render --width 4 --height 4 -q -o "$work/no/such/dir/x.png" 2>stderr
rc=$?; checked=$((checked + 1))
if [ $rc != 1 ] || [ -e "$work/no/such/dir/x.png" ]; then echo "FAIL: unwritable output exited $rc"; fails=$((fails + 1)); fi
# Good runs, including values that look odd but mean something.
expect 0 --threads 0 --pitch -30 --yaw 0 --light-time -2 --distance 0 --absorption 0
expect 0 --mode 4 --absorption 0 --shadow-lod 0 --light-dir -1,0,0 --ambient 0
expect 0
expect 0 --mode 7 --scattering 1,2,3 --composite physical --light-dir 0,1,0 --kernel reference
expect 0 --mode 5 --shadow-lod 1.5 --threads 0 --tile 3 --fov 60 --pitch -10 --yaw 45 --distance 0.5
expect 0 --mode 6 --light volume --min-transmittance 0.01 --width 8 --height 6
expect 0 --mode 7 --light volume --scattering 1,2,3 --min-transmittance 1 --width 8 --height 6
expect 0 --mode 6 --ambient-occlusion compute --light deep --width 8 --height 6
expect 0 --mode 5 --ambient-occlusion procedural --width 8 --height 6
expect 0 --mode 1 -o out.png
[ -s out.png ] || { echo "FAIL: no image"; fails=$((fails + 1)); }
# --help: exit 0, and it names every long option the parser takes.
checked=$((checked + 1))
if ! "$nimbus" render --help >help.txt; then echo "FAIL: --help exit code"; fails=$((fails + 1)); fi
for opt in mode steps light-steps absorption scattering light-color ambient background shadow-lod \
           composite width height distance pitch yaw fov light-time light-dir volume kernel \
           threads tile output quiet help trace cost-map light min-transmittance \
           ambient-occlusion max-seconds grid density-scale downsample max-memory; do
    grep -q -- "--$opt" help.txt || { echo "FAIL: --help does not mention --$opt"; fails=$((fails + 1)); }
done
grep -q -- "--timings" help.txt || { echo "FAIL: --help does not mention --timings"; fails=$((fails + 1)); }
# The README's copy of --help is the program's.
checked=$((checked + 1))
awk '/^<!-- nimbus render --help -->$/ { on = 1; next } on == 1 && /^```$/ { on = 2; next }
     on == 2 && /^```$/ { exit } on == 2' "$readme" >readme_help.txt
if ! cmp -s help.txt readme_help.txt; then
    echo "FAIL: the README's copy of render --help differs from the program's:"
    diff help.txt readme_help.txt | head -10; fails=$((fails + 1))
fi
# --version: the version, the kernels, the libraries.
checked=$((checked + 1))
"$nimbus" --version >version.txt 2>&1 && grep -q "^nimbus [0-9]" version.txt &&
    grep -q "kernels this CPU runs:.* scalar" version.txt && grep -q "Embree" version.txt ||
    { echo "FAIL: --version: $(cat version.txt)"; fails=$((fails + 1)); }
# Sequences: bad ranges exit 2 and write nothing; each frame is its single render.
seq_expect() { # seq_expect CODE ARGS...: like expect, for -o f_%02d.png
    local want=$1; shift
    rm -f f_*.png
    "$nimbus" render --width 8 --height 6 -q -o f_%02d.png "$@" >stdout 2>stderr
    local rc=$?
    checked=$((checked + 1))
    if [ "$rc" != "$want" ]; then
        echo "FAIL: render -o f_%02d.png $* exited $rc, want $want: $(head -c 300 stderr)"; fails=$((fails + 1))
    elif [ "$want" != 0 ] && { ls f_*.png >/dev/null 2>&1 || [ "$(wc -l <stderr)" != 1 ]; }; then
        echo "FAIL: render -o f_%02d.png $*: files written or not one line"; fails=$((fails + 1))
    fi
}
for v in 0:1 0:1:0 0:1:x a:1:3 0:b:3 0:1:3:4 0:1:100001 ::; do seq_expect 2 --yaw "$v"; done
seq_expect 2 --steps 0:64:4             # frame 0 has 0 steps
seq_expect 2 --mode 1:9:4               # past the last stage
seq_expect 2 --yaw 0:90:3 --pitch 0:9:4 # two counts
seq_expect 2 --yaw 0:90:3 --trace t.json
expect 2 --yaw 0:90:3                   # -o without %d
seq_expect 0 --yaw 0:90:3 --steps 8:40:3 --light-time 0:1:3
checked=$((checked + 1))
[ -s f_00.png ] && [ -s f_01.png ] && [ -s f_02.png ] && [ ! -e f_03.png ] ||
    { echo "FAIL: a 3-frame sequence wrote $(ls f_*.png 2>/dev/null | wc -l) files"; fails=$((fails + 1)); }
for f in 0 2; do # frame i has yaw 30 i, steps 8 + 32 i / 2 (a whole number: 8 to 40), light time i / 3
    checked=$((checked + 1))
    yaw=$((30 * f)); steps=$(python3 -c "print(round(8 + 32 * $f / 2))")
    lt=$(python3 -c "print(repr($f / 3))")
    "$nimbus" render --width 8 --height 6 -q -o one.png --yaw "$yaw" --steps "$steps" --light-time "$lt"
    cmp -s one.png "f_0$f.png" || { echo "FAIL: frame $f differs from its single render"; fails=$((fails + 1)); }
done
"$nimbus" >/dev/null 2>&1; [ $? = 2 ] || { echo "FAIL: no command should exit 2"; fails=$((fails + 1)); }
"$nimbus" paint >/dev/null 2>&1; [ $? = 2 ] || { echo "FAIL: unknown command should exit 2"; fails=$((fails + 1)); }
echo "$checked command lines checked, $fails failures"
[ $fails = 0 ]
