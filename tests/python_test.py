"""python_test.py NIMBUS BUILD/python: the Python module against nimbus render.

A NumPy array rendered through the module equals, bit for bit, `nimbus
render` of the same grid written as a NRRD by this test (its own header,
not the module's writer), for every stage and kernel, 8-bit and float (a
float grid in its own units, so the framing scales its densities); a
second render through the same Renderer reuses its cache; bad arrays and
options raise nimbus.Error with nimbus's message; Ctrl-C stops a render
and the renderer goes on; the sweep returns its rows.
"""
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

nimbus_cmd, pypath = sys.argv[1], sys.argv[2]
sys.path.insert(0, pypath)
import numpy  # noqa: E402
import nimbus  # noqa: E402

fails = 0


def check(ok, what):
    global fails
    if not ok:
        fails += 1
        print("FAIL:", what)


def nrrd(path, a, spacing):
    """a ([z, y, x]) as a detached NRRD: the header by hand."""
    t = {numpy.dtype(numpy.uint8): "uint8", numpy.dtype(numpy.float32): "float"}[a.dtype]
    nz, ny, nx = a.shape
    with open(path, "w") as f:
        f.write(f"NRRD0004\ntype: {t}\ndimension: 3\nsizes: {nx} {ny} {nz}\n"
                f"spacings: {spacing!r} {spacing!r} {spacing!r}\nencoding: raw\n"
                f"endian: little\ndata file: {os.path.basename(path)[:-5]}.raw\n")
    numpy.ascontiguousarray(a).tofile(path[:-5] + ".raw")


def cloud(shape, rng):
    """A soft random blob, zero near the faces (so empty bricks are skipped)."""
    z, y, x = numpy.meshgrid(*(numpy.linspace(-1, 1, n) for n in shape), indexing="ij")
    blob = numpy.clip(1 - (x * x + y * y + z * z) * 1.3, 0, 1)
    return blob * (0.6 + 0.4 * rng.random(shape))


work = tempfile.mkdtemp(prefix="nimbus-py-")
rng = numpy.random.default_rng(7)
shape = (21, 17, 26)  # z, y, x: every side odd or unequal, so an axis swap shows
u8 = (cloud(shape, rng) * 255).astype(numpy.uint8)
f32 = (cloud(shape, rng) * 40).astype(numpy.float32)  # its own units: framed to 1
kernels = ["reference", "scalar"]
for k in ("avx2", "avx512"):
    try:
        nimbus.Renderer(threads=1, kernel=k)
        kernels.append(k)
    except nimbus.Error:
        print(f"({k}: not on this CPU)")

# -- bit for bit against nimbus render -------------------------------------
spacing = 0.07
scenes = [dict(mode=m) for m in range(1, 8)] + [
    dict(mode=5, light="volume"), dict(mode=6, light="deep", spp=2),
    dict(mode=6, yaw=30, pitch=-20, light_dir=(1, 0.5, 0.2))]
compared = 0
for name, a in (("u8", u8), ("f32", f32)):
    path = os.path.join(work, f"{name}.nhdr")
    nrrd(path, a, spacing)
    vol = nimbus.Volume(a, spacing=spacing)
    for kernel in kernels:
        r = nimbus.Renderer(threads=2, kernel=kernel)
        for sc in scenes:
            sc = dict(sc, width=40, height=30, steps=24, light_steps=6)
            img, st = r.render(vol, **sc)
            out = os.path.join(work, "cli.exr")
            args = [nimbus_cmd, "render", "--volume", path, "--kernel", kernel, "--threads", "2",
                    "-q", "-o", out]
            for key, v in sc.items():
                v = ",".join(map(str, v)) if isinstance(v, tuple) else str(v)
                args += ["--" + key.replace("_", "-"), v]
            p = subprocess.run(args, capture_output=True, text=True)
            if p.returncode:
                check(False, f"{' '.join(args)}: {p.stderr.strip()}")
                continue
            want = nimbus.read_image(out)
            same = want.shape == img.shape and numpy.array_equal(want.view(numpy.uint32),
                                                                 img.view(numpy.uint32))
            diff = float(abs(want - img).max()) if want.shape == img.shape else float("inf")
            check(same, f"{name} {kernel} {sc}: the module's image is not render's "
                        f"(largest difference {diff:g})")
            check(img[..., 3].max() > 0.05, f"{name} {kernel} {sc}: an empty image")
            compared += 1
print(f"bit for bit: {compared} images (2 grids x {len(kernels)} kernels x {len(scenes)} scenes)")

# the same grid given another way: Fortran order, an explicit box
vol = nimbus.Volume(u8, spacing=spacing)
r = nimbus.Renderer(threads=2)
a, _ = r.render(vol, mode=5, width=40, height=30)
b, _ = r.render(nimbus.Volume(numpy.asfortranarray(u8), spacing=spacing), mode=5, width=40,
                height=30)
check(numpy.array_equal(a, b), "a Fortran-ordered array renders otherwise")
half = [0.5 * n * spacing for n in (26, 17, 21)]
c, _ = r.render(nimbus.Volume(u8, box=([-h for h in half], half)), mode=5, width=40, height=30)
check(numpy.array_equal(a, c), "box= renders otherwise than the same spacing=")
t, _ = r.render(nimbus.Volume(u8.transpose(2, 1, 0).copy(), spacing=spacing), mode=5, width=40,
                height=30)
check(not numpy.array_equal(a, t), "the axes' order makes no difference (the test cannot see it)")

# -- the cache: a second render reuses the light volume ---------------------
r = nimbus.Renderer(threads=2)
d = nimbus.Volume.open("procedural")
_, s1 = r.render(d, mode=5, light="volume", width=160, height=120)
_, s2 = r.render(d, mode=5, light="volume", width=160, height=120)
check(s1["light_ms"] > 0 and s2["light_ms"] == 0,
      f"the light volume was not kept: built in {s1['light_ms']} then {s2['light_ms']} ms")
print(f"cache: first render {s1['ms']:.1f} ms (light volume {s1['light_ms']:.1f} ms), "
      f"second {s2['ms']:.1f} ms")

# -- bad input: nimbus.Error with nimbus's message, nothing crashes -----------
bad_arrays = [
    (numpy.zeros((4, 4), numpy.uint8), "3D array"),
    (numpy.zeros((4, 4, 4), numpy.float64), "float64"),
    (numpy.zeros((4, 4, 4), numpy.int32), "int32"),
    (numpy.full((4, 4, 4), numpy.nan, numpy.float32), "nan"),
    (numpy.full((4, 4, 4), numpy.inf, numpy.float32), "inf"),
    (-numpy.ones((4, 4, 4), numpy.float32), "-1"),
    (numpy.zeros((0, 4, 4), numpy.uint8), "empty"),
    (numpy.zeros((1, 1, 65537), numpy.uint8), "65536"),
    # 4 G texels as a view of one byte: refused before anything is copied
    (numpy.broadcast_to(numpy.uint8(1), (1024, 2048, 2048)), "2^31"),
]
for arr, said in bad_arrays:
    try:
        nimbus.Volume(arr)
        check(False, f"an array {arr.shape} {arr.dtype} was taken")
    except nimbus.Error as e:
        check(said in str(e), f"{arr.shape} {arr.dtype}: the message '{e}' does not say {said}")
for opts, said in [(dict(mode=9), "out of range"), (dict(steps="x"), "whole number"),
                   (dict(no_such_option=1), "unknown option"), (dict(yaw="0:90:3"), "frames"),
                   (dict(threads=3), "Renderer"), (dict(light="sideways"), "sideways"),
                   (dict(width=0), "out of range")]:
    try:
        r.render(d, **opts)
        check(False, f"{opts} were taken")
    except nimbus.Error as e:
        check(said in str(e), f"{opts}: the message '{e}' does not say {said}")
for call, said in [(lambda: nimbus.Volume.open(os.path.join(work, "none.nhdr")), "none.nhdr"),
                   (lambda: nimbus.Renderer(kernel="gpu"), "gpu"),
                   (lambda: nimbus.Renderer(threads=100000), "threads"),
                   (lambda: nimbus.Volume(u8, box=((0, 0, 0), (1, 1))), "box"),
                   (lambda: nimbus.Volume(u8, box=((0, 0, 0), (0, 1, 1))), "box")]:
    try:
        call()
        check(False, f"taken: {said}")
    except nimbus.Error as e:
        check(said in str(e), f"the message '{e}' does not say {said}")
a2, _ = r.render(vol, mode=5, width=40, height=30)  # the renderer still renders
check(numpy.array_equal(a, a2), "after the refusals, a render differs")

# -- Ctrl-C: the render stops, KeyboardInterrupt is raised, the renderer goes on
big = dict(mode=5, width=640, height=480, steps=4096, light_steps=512)
threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
t0 = time.perf_counter()
try:
    r.render(d, **big)
    check(False, "Ctrl-C did not stop the render")
except KeyboardInterrupt:
    print(f"Ctrl-C: the render stopped after {time.perf_counter() - t0:.2f} s")
a3, _ = r.render(vol, mode=5, width=40, height=30)
check(numpy.array_equal(a, a3), "after Ctrl-C, a render differs")

# -- the GIL is released while a frame renders: this thread runs meanwhile ----
# (its loops during the frame against its loops alone in the same time; with
# the GIL held through the call, it would run only around the call)
stop, alone = threading.Event(), 0
threading.Timer(0.1, stop.set).start()
t0 = time.perf_counter()
while not stop.is_set():
    alone += 1
rate = alone / (time.perf_counter() - t0)
done, spins, got = threading.Event(), 0, {}
worker = threading.Thread(target=lambda: (got.update(r.render(d, mode=5, width=320, height=240,
                                                              steps=1024, light_steps=128)[1]),
                                          done.set()))
worker.start()
while not done.is_set():
    spins += 1
worker.join()
share = spins / (rate * got["ms"] / 1e3)
check(share > 0.15,
      f"the main thread ran {share:.3f} of its loops during a render: the GIL was held")
print(f"GIL: during a {got['ms']:.0f} ms frame the main thread ran {share:.2f} of the loops it "
      "runs alone")

# -- the sweep's rows ---------------------------------------------------------
rows = nimbus.sweep(nimbus.Volume(u8, spacing=spacing), size="24x18", n="4,8", m=2, lod=0,
                    runs=1, ref_n=64, ref_m=8, mode=5)
check(len(rows) == 2 and all(r_["ms_median"] > 0 and r_["rms_error"] >= 0 for r_ in rows),
      f"the sweep's rows: {rows}")
check(len(rows) == 2 and rows[1]["rms_error"] < rows[0]["rms_error"],
      "the sweep's error does not fall with N")
# a volume opened with options is swept as opened (procedural:32 and its
# downsample: a 16 x 8 x 16 grid, whatever the default cloud's size)
rows2 = nimbus.sweep(nimbus.Volume.open("procedural:32", downsample=2), size="24x18", n="4,8",
                     m=2, lod=0, runs=1, ref_n=64, ref_m=8, mode=5)
check(len(rows2) == 2, f"the sweep of an opened volume: {rows2}")
try:
    nimbus.sweep("procedural", n="x")
    check(False, "the sweep took --n x")
except nimbus.Error as e:
    check("--n" in str(e), f"the sweep's message '{e}' does not name --n")

print(f"{'0 failed' if not fails else f'{fails} failed'}")
sys.exit(1 if fails else 0)
