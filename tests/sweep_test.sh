#!/usr/bin/env bash
# sweep_test.sh NIMBUS NIMBUS-SWEEP: the speed/accuracy instrument on a small
# image: the sweep's CSV holds real, consistent numbers; the convergence
# search picks step counts; the trace holds every tile exactly once; the
# cost map's scale is what stage 4 costs (N samples a pixel).
set -u
nimbus=$1 sweep=$2
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }

"$sweep" --size 24x18 --n 4,8,16 --m 2,4 --lod 1 --runs 1 --ref-n 256 --ref-m 32 \
    --out "$work/s" >"$work/sweep.txt" 2>&1 || fail "nimbus-sweep exited $?: $(tail -3 "$work/sweep.txt")"
# An output folder any user could name: a quote, a semicolon, a command.
odd="$work/x'; touch PWNED; echo '"
(cd "$work" && "$sweep" --size 24x18 --n 4,8 --m 2 --lod 0 --runs 1 --ref-n 64 --ref-m 8 \
    --out "$odd" >"$work/odd.txt" 2>&1) || fail "nimbus-sweep --out with a quote exited $?"
[ -e "$work/PWNED" ] && fail "the output folder's name ran as a command"
if command -v gnuplot >/dev/null 2>&1; then
    [ -s "$odd/sweep.png" ] || fail "no plot in a folder named with a quote: $(tail -2 "$work/odd.txt")"
fi
python3 - "$work/s/sweep.csv" <<'PY' || fails=$((fails + 1))
import csv, math, sys
rows = list(csv.DictReader(open(sys.argv[1])))
assert len(rows) == 7, f"{len(rows)} rows, want 6 N x M points and 1 LOD point"
for r in rows:
    for k in ("ms_median", "gsamples_per_s", "max_abs_error", "rms_error", "psnr_db"):
        v = float(r[k]); assert math.isfinite(v) and v >= 0, f"{k} = {v}"
    assert float(r["ms_min"]) <= float(r["ms_median"]) <= float(r["ms_max"])
    assert float(r["rms_error"]) <= float(r["max_abs_error"])
err = {(int(r["N"]), int(r["M"])): float(r["rms_error"]) for r in rows if float(r["lod"]) == 0}
assert err[(16, 4)] < err[(8, 4)] < err[(4, 4)], f"error does not fall with N: {err}"
assert err[(16, 4)] < err[(16, 2)], f"error does not fall with M: {err}"
assert any(r["pareto"] == "1" for r in rows), "no Pareto front"
print("sweep.csv: 7 points, errors fall with N and M")
PY
[ -s "$work/s/heatmap.png" ] || fail "no heatmap.png"
if command -v gnuplot >/dev/null; then [ -s "$work/s/sweep.png" ] || fail "no sweep.png"; fi

"$sweep" --size 16x12 --n 4 --m 2 --lod 0 --runs 1 --tol 0.05 --out "$work/c" >"$work/conv.txt" 2>&1 \
    || fail "convergence search exited $?"
grep -q "^reference: N=[0-9]* M=[0-9]*" "$work/conv.txt" || fail "the search named no step counts"

"$nimbus" render --width 70 --height 45 --tile 16 --threads 2 --mode 4 --trace "$work/t.json" \
    --cost-map "$work/cost.png" -o "$work/x.png" >"$work/render.txt" || fail "render with --trace"
python3 - "$work/t.json" <<'PY' || fails=$((fails + 1))
import json, sys
d = json.load(open(sys.argv[1]))
ev = [e for e in d["traceEvents"] if e["ph"] == "X"]
tiles = sorted(e["name"] for e in ev)
want = sorted(f"tile {i}" for i in range(5 * 3))   # ceil(70/16) x ceil(45/16)
assert tiles == want, f"tiles {tiles}"
assert all(e["tid"] in (0, 1) and e["ts"] >= 0 and e["dur"] >= 0 for e in ev)
names = [e for e in d["traceEvents"] if e["ph"] == "M" and e["name"] == "thread_name"]
assert len(names) == 2
print("trace: 15 tiles, each once, on 2 workers")
PY
grep -q "cost map: 0 \.\. 64 samples per pixel" "$work/render.txt" \
    || fail "stage 4 cost map scale: $(grep cost "$work/render.txt")"
[ -s "$work/cost.png" ] || fail "no cost map"
[ $fails = 0 ] && echo "1 passed, 0 failed" || echo "0 passed, 1 failed"
[ $fails = 0 ]
