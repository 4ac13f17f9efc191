#!/usr/bin/env bash
# viewer_test.sh NIMBUS: `nimbus view` under Xvfb (one server, started
# here for the whole test).  Scripted runs take screenshots of the window (glReadPixels)
# that must equal `nimbus render`'s image of the same view byte for byte,
# and once refined, `nimbus render --spp K`'s;
# resizing to 1x1 and back does not crash; with no display it fails with a
# clear message.
set -u
nimbus=$1
work=$(mktemp -d)
xvfb=
trap '[ -n "$xvfb" ] && kill "$xvfb" 2>/dev/null && wait "$xvfb"; rm -rf "$work"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
command -v Xvfb >/dev/null || { echo "FAIL: no Xvfb (scripts/deps installs xvfb)"; exit 1; }
# One X server for every run (an xvfb-run per run once failed in its own
# clean-up, exit 5, under load): Xvfb writes its display number when ready.
# -noreset: by default the server resets when its last client leaves, and a
# viewer that connects during the reset fails to open the display (seen once).
Xvfb -displayfd 3 -screen 0 1024x768x24 -nolisten tcp -noreset 3>"$work/display" 2>"$work/xvfb.log" &
xvfb=$!
for _ in $(seq 200); do [ -s "$work/display" ] && break; sleep 0.05; done
[ -s "$work/display" ] || { echo "FAIL: Xvfb did not start: $(tail -3 "$work/xvfb.log")"; exit 1; }
display=:$(head -n 1 "$work/display")
view() { DISPLAY=$display timeout 120 "$nimbus" view "$@"; }

# The default view (the viewer's light path is the deep map unless --light
# says), then stage 7 by its key and a moved camera.
view --width 96 --height 72 --script "pause;overlay=off;wait;screenshot=$work/v1.png;quit" \
    >"$work/out1" 2>&1 || fail "view exited $?: $(tail -2 "$work/out1")"
"$nimbus" render --width 96 --height 72 --light deep -q -o "$work/r1.png"
cmp -s "$work/v1.png" "$work/r1.png" || fail "default view: the screenshot differs from nimbus render --light deep"
view --width 96 --height 72 --light march --script "pause;overlay=off;wait;screenshot=$work/v0.png;quit" \
    >"$work/out0" 2>&1 || fail "view --light march exited $?: $(tail -2 "$work/out0")"
"$nimbus" render --width 96 --height 72 -q -o "$work/r0.png"
cmp -s "$work/v0.png" "$work/r0.png" || fail "view --light march: the screenshot differs from nimbus render"
cmp -s "$work/r0.png" "$work/r1.png" && fail "the deep map gave the march's image"

view --width 96 --height 72 --script "pause;overlay=off;key=55;yaw=30;pitch=-10;distance=3;wait;screenshot=$work/v2.png;quit" \
    >"$work/out2" 2>&1 || fail "view exited $?: $(tail -2 "$work/out2")"
"$nimbus" render --width 96 --height 72 --mode 7 --yaw 30 --pitch -10 --distance 3 --light deep -q -o "$work/r2.png"
cmp -s "$work/v2.png" "$work/r2.png" || fail "stage 7, moved camera: the screenshot differs from nimbus render"

# The same through OpenGL (glDrawPixels), the path where X11 cannot take frames.
NIMBUS_VIEW_GL=1 DISPLAY=$display timeout 120 "$nimbus" view --width 96 --height 72 \
    --script "pause;overlay=off;wait;screenshot=$work/v1gl.png;quit" >"$work/out1gl" 2>&1 ||
    fail "view through OpenGL exited $?: $(tail -2 "$work/out1gl")"
cmp -s "$work/v1gl.png" "$work/r1.png" || fail "through OpenGL: the screenshot differs from nimbus render"

# Moving: temporal frames by default, previews with --temporal off; record=DIR
# writes each frame shown and, in cameras.txt, its nimbus render options.
mkdir "$work/rec"
view --width 96 --height 72 --script "pause;overlay=off;wait;record=$work/rec;orbit=0.4;quit" \
    >"$work/out7" 2>&1 || fail "view, record exited $?: $(tail -2 "$work/out7")"
grep -q "^moving: .* temporal K [0-9]" "$work/out7" || fail "no temporal frames: $(cat "$work/out7")"
n=$(ls "$work/rec" | grep -c '^frame-[0-9]*\.exr$')
[ "$n" -ge 2 ] && [ "$n" = "$(wc -l < "$work/rec/cameras.txt")" ] ||
    fail "record: $n frames, $(wc -l < "$work/rec/cameras.txt") cameras"
last=$(tail -n 1 "$work/rec/cameras.txt")
# shellcheck disable=SC2086
"$nimbus" render ${last#* } -q -o "$work/rec/ref.exr" || fail "render of a recorded camera: exit $?"
view --width 96 --height 72 --temporal off --script "pause;overlay=off;wait;orbit=0.3;quit" \
    >"$work/out8" 2>&1 || fail "view --temporal off exited $?: $(tail -2 "$work/out8")"
grep -q "^moving: .* preview 1/" "$work/out8" || fail "--temporal off: $(cat "$work/out8")"

# The light paths by their key (L = 76): from the deep map the march, then the
# light volume; each frame is render --light's.
view --width 96 --height 72 --passes 1 --script "pause;overlay=off;key=76;wait;screenshot=$work/v3.png;key=76;wait;screenshot=$work/v4.png;quit" \
    >"$work/out3" 2>&1 || fail "view, key L exited $?: $(tail -2 "$work/out3")"
"$nimbus" render --width 96 --height 72 --light march -q -o "$work/r3.png"
"$nimbus" render --width 96 --height 72 --light volume -q -o "$work/r4.png"
cmp -s "$work/v3.png" "$work/r3.png" || fail "key L once: the screenshot differs from render --light march"
cmp -s "$work/v4.png" "$work/r4.png" || fail "key L twice: the screenshot differs from render --light volume"
cmp -s "$work/r4.png" "$work/r3.png" && fail "the light volume gave the march's image"

# Still, the frame refines: after K passes it is render --spp K's (stage 6 by its key,
# a moved camera).
view --width 96 --height 72 --passes 4 --script "pause;overlay=off;key=54;yaw=20;wait-passes;screenshot=$work/v5.png;quit" \
    >"$work/out5" 2>&1 || fail "view --passes 4 exited $?: $(tail -2 "$work/out5")"
"$nimbus" render --width 96 --height 72 --mode 6 --yaw 20 --spp 4 --light deep -q -o "$work/r5.png"
cmp -s "$work/v5.png" "$work/r5.png" || fail "after 4 passes: the screenshot differs from render --spp 4"
cmp -s "$work/v5.png" "$work/r1.png" && fail "4 passes gave the one-pass image"
view --width 96 --height 72 --script "pause;overlay=off;key=54;yaw=20;passes=3;wait-passes;screenshot=$work/v6.png;quit" \
    >"$work/out6" 2>&1 || fail "passes=3 exited $?: $(tail -2 "$work/out6")"
"$nimbus" render --width 96 --height 72 --mode 6 --yaw 20 --spp 3 --light deep -q -o "$work/r6.png"
cmp -s "$work/v6.png" "$work/r6.png" || fail "after 3 passes: the screenshot differs from render --spp 3"

# Resize to 1x1 and back; the frame afterwards is still the render's.
view --width 96 --height 72 --script "pause;overlay=off;wait;resize=1x1;wait;resize=96x72;wait;screenshot=$work/v3.png;quit" \
    >"$work/out3" 2>&1 || fail "resize to 1x1 and back: exited $?: $(tail -2 "$work/out3")"
cmp -s "$work/v3.png" "$work/r1.png" || fail "after resizing back: the screenshot differs"

# Hostile scripts: every command works or exits 1 with a message; none hangs.
for script in "pause;resize=-5x-5" "pause;resize=0x0" "pause;resize=20000x10;wait" \
              "pause;distance=1e8;wait" "pause;frobnicate" "pause;yaw=abc" "pause;yaw=1e999" \
              "pause;wait;screenshot=$work/no/such/dir/s.png" "pause;passes=0" "pause;key=x"; do
    start=$(date +%s)
    view --width 32 --height 24 --script "$script;quit" >"$work/outh" 2>&1
    rc=$?
    [ $rc = 1 ] && grep -q "script" "$work/outh" ||
        fail "script '$script': exit $rc, $(tail -2 "$work/outh")"
    [ $(($(date +%s) - start)) -lt 60 ] || fail "script '$script' took over a minute"
done
view --width 32 --height 24 --script >"$work/outh" 2>&1
[ $? = 2 ] && grep -q "needs a value" "$work/outh" || fail "--script without a value: $(cat "$work/outh")"
# wait while the light moves: it holds still for the frame
view --width 32 --height 24 --script "overlay=off;wait;quit" >"$work/outh" 2>&1 ||
    fail "wait with the light moving: exit $?, $(tail -2 "$work/outh")"
# A frame of minutes (N = M = 4096 at 640 x 480): Esc (key 256) does not wait for it.
start=$(date +%s%N)
view --width 640 --height 480 --steps 4096 --light-steps 4096 --light march --script "pause;sleep=1;key=256" \
    >"$work/outh" 2>&1 || fail "a long frame, then quit: exit $?, $(tail -2 "$work/outh")"
ms=$(( ($(date +%s%N) - start) / 1000000 ))
[ "$ms" -lt 20000 ] || fail "quit during a long frame took $ms ms"
# Saves never overwrite an earlier run's.
(cd "$work" && echo keep >nimbus-view-000.png &&
    view --width 32 --height 24 --script "pause;wait;key=80;quit" >"$work/outh" 2>&1) ||
    fail "save: exit $?"
[ "$(cat "$work/nimbus-view-000.png")" = keep ] && [ -s "$work/nimbus-view-001.png" ] ||
    fail "P overwrote an earlier save: $(ls "$work" | grep nimbus-view)"

# No display: a clear failure.
env -u DISPLAY -u WAYLAND_DISPLAY "$nimbus" view --width 32 --height 24 >"$work/out4" 2>&1
rc=$?
[ $rc = 1 ] || fail "no display: exit $rc, want 1"
grep -q "cannot open a window" "$work/out4" || fail "no display: message '$(cat "$work/out4")'"

[ $fails = 0 ] && echo "1 passed, 0 failed" || echo "0 passed, 1 failed"
[ $fails = 0 ]
