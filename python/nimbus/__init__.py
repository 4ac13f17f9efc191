"""nimbus from Python: NumPy volumes in, images and measurements out.

    import numpy, nimbus
    cloud = nimbus.Volume(numpy.random.rand(64, 48, 80).astype(numpy.float32))
    r = nimbus.Renderer()
    image, stats = r.render(cloud, mode=6, width=640, height=480)

A volume's array is indexed [z, y, x]: its last axis is x, as in nimbus's
raw files (a Fortran-ordered array is read the same way, by index).
Scene options are `nimbus render`'s, with _ for - (steps=64, light="deep",
light_dir=(1, 1, 0)); their defaults, ranges and messages are render's
own, from the same parser (`nimbus render --help` lists them).  The
module calls the C library through ctypes (libnimbus_py.so beside this
file); the library's calls release the GIL, and Ctrl-C stops a render.
"""

import csv
import ctypes
import os
import signal
import tempfile
import threading

import numpy

__all__ = ["Error", "Volume", "Renderer", "sweep", "read_image", "write_image"]

_here = os.path.dirname(os.path.abspath(__file__))
_lib = ctypes.CDLL(os.path.join(_here, "libnimbus_py.so"))
_MSG = 10240  # nb_err's size
_U8, _F32 = 1, 2  # nb_voxel_type
_CANCELLED = 7  # NB_CANCELLED
_STATS = ("ms", "rays", "hits", "view_samples", "light_samples", "skipped_samples",
          "light_ms", "ao_ms", "passes")
# render's options that the module takes elsewhere or not at all
_NOT_SCENE = {
    "volume": "give the volume as render's first argument",
    "threads": "give it to nimbus.Renderer(threads=...)",
    "tile": "give it to nimbus.Renderer(tile=...)",
    "kernel": "give it to nimbus.Renderer(kernel=...)",
    "output": "render returns the image (nimbus.write_image writes one)",
    "o": "render returns the image (nimbus.write_image writes one)",
    "trace": "not in the module (nimbus render --trace)",
    "cost_map": "not in the module (nimbus render --cost-map)",
    "max_seconds": "not in the module: Ctrl-C stops a render",
    "quiet": "the module prints nothing",
    "q": "the module prints nothing",
    "help": "see nimbus render --help",
    "h": "see nimbus render --help",
    "grid": "give it to nimbus.Volume.open",
    "downsample": "give it to nimbus.Volume.open",
    "max_memory": "give it to nimbus.Volume.open",
    "storage": "give it to nimbus.Volume.open",
    "negative": "give it to nimbus.Volume.open",
    "level_set": "give it to nimbus.Volume.open",
}

_vp = ctypes.c_void_p
_lib.nbpy_scene_parse.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p),
                                  ctypes.POINTER(_vp), ctypes.c_char_p, ctypes.c_size_t]
_lib.nbpy_framing_size.restype = ctypes.c_size_t
_lib.nbpy_framing.argtypes = [_vp, _vp]
_lib.nbpy_scene_density.argtypes = [_vp, _vp]
_lib.nbpy_scene_density.restype = ctypes.c_double
_lib.nbpy_scene_frame.argtypes = [_vp, _vp, _vp, ctypes.POINTER(ctypes.c_int),
                                  ctypes.POINTER(ctypes.c_int), ctypes.c_char_p, ctypes.c_size_t]
_lib.nbpy_scene_free.argtypes = [_vp]
_lib.nbpy_renderer.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.POINTER(_vp),
                               ctypes.c_char_p, ctypes.c_size_t]
_lib.nbpy_render.argtypes = [_vp, _vp, _vp, _vp, ctypes.c_char_p, ctypes.c_size_t]
_lib.nbpy_volume_open.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p),
                                  ctypes.POINTER(_vp), ctypes.c_char_p, ctypes.c_size_t]
_lib.nbpy_sweep.argtypes = [ctypes.c_int, ctypes.POINTER(ctypes.c_char_p)]
_lib.nbpy_grid_check.argtypes = [ctypes.c_longlong] * 3 + [ctypes.c_char_p, ctypes.c_size_t]
_lib.nb_volume_create.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int, _vp,
                                  ctypes.POINTER(ctypes.c_double), ctypes.POINTER(ctypes.c_double),
                                  ctypes.c_char_p, ctypes.POINTER(_vp), ctypes.c_char_p]
_lib.nb_volume_destroy.argtypes = [_vp]
_lib.nb_volume_scale_densities.argtypes = [_vp, ctypes.c_double, ctypes.c_char_p]
_lib.nb_volume_save.argtypes = [_vp, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
_lib.nb_renderer_destroy.argtypes = [_vp]
_lib.nb_renderer_cancel.argtypes = [_vp, ctypes.c_int]
_lib.nb_renderer_kernel_name.argtypes = [_vp]
_lib.nb_renderer_kernel_name.restype = ctypes.c_char_p
_lib.nb_renderer_threads.argtypes = [_vp]
_lib.nb_image_read.argtypes = [ctypes.c_char_p, ctypes.POINTER(ctypes.c_int),
                               ctypes.POINTER(ctypes.c_int), ctypes.POINTER(_vp), ctypes.c_char_p]
_lib.nb_image_write.argtypes = [ctypes.c_char_p, ctypes.c_int, ctypes.c_int, _vp, ctypes.c_char_p]
_libc = ctypes.CDLL(None)
_libc.free.argtypes = [_vp]
# getopt keeps its state in globals: one parse at a time
_parse_lock = threading.Lock()


class Error(Exception):
    """What nimbus refused or failed at; the message is nimbus's own."""


def _text(buf):
    return buf.value.decode("utf-8", "replace")


def _argv(words):
    arr = (ctypes.c_char_p * (len(words) + 1))()
    for i, w in enumerate(words):
        arr[i] = w.encode()
    arr[len(words)] = None
    return arr


def _value(v):
    """An option's value as render's command line spells it."""
    if isinstance(v, bool):
        raise TypeError("a scene value cannot be True or False")
    if isinstance(v, (tuple, list, numpy.ndarray)):
        return ",".join(_value(x) for x in v)
    if isinstance(v, (int, numpy.integer)):
        return str(int(v))
    if isinstance(v, (float, numpy.floating)):
        return repr(float(v))
    return str(v)


def _options(scene, refuse):
    words = ["nimbus"]
    for key, v in scene.items():
        if key in refuse:
            raise Error(f"{key}: {refuse[key]}")
        words += ["--" + key.replace("_", "-"), _value(v)]
    return words


def _framing(raw):
    """How nimbus render frames a volume (its box; a float grid's densest)."""
    f = ctypes.create_string_buffer(_lib.nbpy_framing_size())
    _lib.nbpy_framing(raw, f)
    return f


class Volume:
    """A density grid nimbus renders.

    Volume(array, box=None, spacing=None, name="array"): a 3D uint8 array
    (densities texel / 255) or float32 array (densities as they are, >= 0,
    finite), indexed [z, y, x].  box is ((x0, y0, z0), (x1, y1, z1)) in
    world units; else spacing (one number, or (sx, sy, sz)) gives a box of
    n * spacing centred on the origin, as a NRRD's 'spacings' does; else the
    longest side is 2.  nimbus copies the texels once into its own grid.
    """

    def __init__(self, array, box=None, spacing=None, name="array"):
        a = numpy.asarray(array)
        if a.ndim != 3:
            raise Error(f"{name}: a volume is a 3D array, not {a.ndim}D (shape {a.shape})")
        if a.dtype not in (numpy.uint8, numpy.float32):
            raise Error(f"{name}: the array's type is {a.dtype}: nimbus takes uint8 (densities "
                        "texel / 255) or float32 (convert with .astype(numpy.float32))")
        if a.size == 0:
            raise Error(f"{name}: the array is empty (shape {a.shape})")
        nz, ny, nx = (int(s) for s in a.shape)
        msg = ctypes.create_string_buffer(_MSG)
        if _lib.nbpy_grid_check(nx, ny, nz, msg, _MSG):  # (before any copy)
            raise Error(f"{name}: {_text(msg)}")
        if box is not None and spacing is not None:
            raise Error(f"{name}: give box or spacing, not both")
        if box is not None:
            try:
                lo, hi = ([float(x) for x in c] for c in box)
            except (TypeError, ValueError):
                raise Error(f"{name}: box is ((x0, y0, z0), (x1, y1, z1)), not {box!r}") from None
            if len(lo) != 3 or len(hi) != 3:
                raise Error(f"{name}: box is ((x0, y0, z0), (x1, y1, z1)), not {box!r}")
        else:
            if spacing is None:
                spacing = 2.0 / max(nx, ny, nz)
            sp = [float(spacing)] * 3 if numpy.ndim(spacing) == 0 else [float(s) for s in spacing]
            if len(sp) != 3:
                raise Error(f"{name}: spacing is one number or three, not {spacing!r}")
            hi = [0.5 * n * s for n, s in zip((nx, ny, nz), sp)]
            lo = [-h for h in hi]
        c = numpy.ascontiguousarray(a)  # (a copy only if a is not C-ordered)
        self._array, self._path, self._open = c, None, None
        self._lo, self._hi, self._name = lo, hi, name
        self.shape = (nz, ny, nx)
        self._raw = self._make(1.0)
        self._scaled = {}
        self._framing = _framing(self._raw)

    @classmethod
    def open(cls, path, **request):
        """A volume file (NRRD .nhdr, OpenVDB .vdb) or a name `nimbus render
        --volume` takes (procedural, procedural:SIZE, a practice volume's
        name), with the reading options of render (grid, downsample,
        max_memory, storage, negative, level_set)."""
        v = cls.__new__(cls)
        v._array, v._path, v._name = None, str(path), str(path)
        allowed = {"grid", "downsample", "max_memory", "storage", "negative", "level_set"}
        for k in request:
            if k not in allowed:
                raise Error(f"{k}: Volume.open takes {', '.join(sorted(allowed))}")
        v._open = ["nimbus", "--volume", str(path)] + _options(request, {})[1:]
        v._scaled = {}
        v._raw = v._make(1.0)
        v._framing = _framing(v._raw)
        v.shape = None
        return v

    def _make(self, factor):
        """A new nimbus volume, its densities times factor."""
        msg = ctypes.create_string_buffer(_MSG)
        out = _vp()
        if self._array is not None:
            nz, ny, nx = self._array.shape
            lo = (ctypes.c_double * 3)(*self._lo)
            hi = (ctypes.c_double * 3)(*self._hi)
            t = _U8 if self._array.dtype == numpy.uint8 else _F32
            if _lib.nb_volume_create(nx, ny, nz, t, self._array.ctypes.data, lo, hi,
                                     self._name.encode(), ctypes.byref(out), msg):
                raise Error(_text(msg))
        else:
            argv = _argv(self._open)
            with _parse_lock:
                if _lib.nbpy_volume_open(len(self._open), argv, ctypes.byref(out), msg,
                                         _MSG):
                    raise Error(_text(msg))
        if factor != 1.0 and _lib.nb_volume_scale_densities(out, factor, msg):
            _lib.nb_volume_destroy(out)
            raise Error(_text(msg))
        return out

    def _times(self, factor):
        """This volume with its densities times factor (kept: the last)."""
        if factor == 1.0:
            return self._raw
        if factor not in self._scaled:
            for v in self._scaled.values():
                _lib.nb_volume_destroy(v)
            self._scaled = {factor: self._make(factor)}
        return self._scaled[factor]

    def save(self, path, type="float32"):
        """Writes the volume (.nhdr and its .raw, or .vdb), as nimbus convert."""
        msg = ctypes.create_string_buffer(_MSG)
        t = {"uint8": _U8, "float32": _F32}.get(type)
        if t is None:
            raise Error(f"type: uint8 or float32, not {type!r}")
        if _lib.nb_volume_save(self._raw, str(path).encode(), t, msg):
            raise Error(_text(msg))

    def __del__(self):
        for v in getattr(self, "_scaled", {}).values():
            _lib.nb_volume_destroy(v)
        if getattr(self, "_raw", None):
            _lib.nb_volume_destroy(self._raw)
            self._raw = None


class Renderer:
    """Renderer(threads=None, kernel="auto", tile=None): a worker pool
    (threads None: one per core) that keeps its cache (light volumes, deep
    maps, bricks' work) across calls, as the viewer's does."""

    def __init__(self, threads=None, kernel="auto", tile=None):
        msg = ctypes.create_string_buffer(_MSG)
        self._r = _vp()
        if _lib.nbpy_renderer(-1 if threads is None else int(threads),
                              0 if tile is None else int(tile), str(kernel).encode(),
                              ctypes.byref(self._r), msg, _MSG):
            self._r = None
            raise Error(_text(msg))
        self._lock = threading.Lock()
        self.kernel = _lib.nb_renderer_kernel_name(self._r).decode()
        self.threads = _lib.nb_renderer_threads(self._r)

    def render(self, volume, **scene):
        """The volume in the scene the options give, as `nimbus render` with
        the same options renders it: (image, stats), image H x W x 4
        float32 (linear RGB over the background, alpha), stats a dict
        (ms, rays, hits, view_samples, light_samples, skipped_samples,
        light_ms, ao_ms, passes)."""
        if not isinstance(volume, Volume):
            raise Error("render's first argument is a nimbus.Volume")
        msg = ctypes.create_string_buffer(_MSG)
        words = _options(scene, _NOT_SCENE)
        argv = _argv(words)
        p = _vp()
        with _parse_lock:
            if _lib.nbpy_scene_parse(len(words), argv, ctypes.byref(p), msg, _MSG):
                raise Error(_text(msg))
        try:
            f = volume._framing
            vol = volume._times(_lib.nbpy_scene_density(p, f))
            w, h = ctypes.c_int(), ctypes.c_int()
            with _parse_lock:  # (--ambient-occlusion's volume is opened by its name)
                if _lib.nbpy_scene_frame(p, f, vol, ctypes.byref(w), ctypes.byref(h), msg,
                                         _MSG):
                    raise Error(_text(msg))
            image = numpy.empty((h.value, w.value, 4), numpy.float32)
            stats = (ctypes.c_double * len(_STATS))()
            st = self._run(p, image, stats, msg)
        finally:
            _lib.nbpy_scene_free(p)
        if st:
            raise Error(_text(msg))
        return image, {k: x if k.endswith("ms") else int(x) for k, x in zip(_STATS, stats)}

    def _run(self, p, image, stats, msg):
        """nbpy_render, one at a time (a renderer renders one frame at a
        time).  On the main thread Ctrl-C cancels it (the library's own
        cancel, from _watch) and is raised once the frame stopped."""
        with self._lock:
            _lib.nb_renderer_cancel(self._r, 0)
            if threading.current_thread() is not threading.main_thread():
                return _lib.nbpy_render(self._r, p, image.ctypes.data, stats, msg, _MSG)
            old = _watch(self._r)
            try:
                return _lib.nbpy_render(self._r, p, image.ctypes.data, stats, msg, _MSG)
            finally:
                _unwatch(old)
                _lib.nb_renderer_cancel(self._r, 0)

    def __del__(self):
        if getattr(self, "_r", None):
            _lib.nb_renderer_destroy(self._r)
            self._r = None


# Ctrl-C during a render on the main thread.  Python runs its signal
# handlers only between bytecodes, not inside a foreign call, but its C
# handler writes the signal's number to the wakeup fd at once: a watcher
# thread reads it and cancels the renderer that is rendering (whose call
# then returns, and Python raises KeyboardInterrupt).  A wakeup fd set by
# someone else (asyncio) is restored after, and hears of the signal too.
_watched = {"r": None, "old": -1}
_pipe = None


def _watcher():
    while True:
        sig = os.read(_pipe[0], 1)
        if sig and sig[0] == signal.SIGINT and _watched["r"]:
            _lib.nb_renderer_cancel(_watched["r"], 1)
        if sig and _watched["old"] >= 0:
            try:
                os.write(_watched["old"], sig)
            except OSError:
                pass


def _watch(r):
    global _pipe
    if _pipe is None:
        _pipe = os.pipe()
        os.set_blocking(_pipe[1], False)
        threading.Thread(target=_watcher, name="nimbus-ctrl-c", daemon=True).start()
    _watched["r"] = r
    try:
        old = signal.set_wakeup_fd(_pipe[1], warn_on_full_buffer=False)
    except ValueError:  # (not the main interpreter's main thread)
        old = None
    _watched["old"] = old if old is not None else -1
    return old


def _unwatch(old):
    _watched["r"] = None
    if old is not None:
        signal.set_wakeup_fd(old)
    _watched["old"] = -1


def sweep(volume="procedural", out=None, **options):
    """nimbus-sweep: each setting's time and error against the converged
    image; a list of dicts, one a row of its CSV (numbers as floats).
    volume: a nimbus.Volume (an array's is written to a temporary NRRD) or
    what --volume takes; out: the directory for its CSV and plots (None: a
    temporary one).  Options as nimbus-sweep's, with _ for -."""
    with tempfile.TemporaryDirectory(prefix="nimbus-sweep-") as tmp:
        if isinstance(volume, Volume) and volume._path is None:
            spec = os.path.join(tmp, "volume.nhdr")
            volume.save(spec, "uint8" if volume._array.dtype == numpy.uint8 else "float32")
            opened = ["--volume", spec]
        elif isinstance(volume, Volume):
            opened = volume._open[1:]  # (--volume and the options it was opened with)
        else:
            opened = ["--volume", str(volume)]
        outdir = str(out) if out is not None else os.path.join(tmp, "out")
        words = ["nimbus-sweep"] + opened + ["--out", outdir]
        words += _options(options, {"out": "give it as out=", "volume": "give it as volume="})[1:]
        with _parse_lock, tempfile.TemporaryFile() as err:
            fd = os.dup(2)
            os.dup2(err.fileno(), 2)
            try:
                rc = _lib.nbpy_sweep(len(words), _argv(words))
            finally:
                os.dup2(fd, 2)
                os.close(fd)
            err.seek(0)
            said = err.read().decode("utf-8", "replace").strip()
        if rc:
            raise Error(said or f"nimbus-sweep exited {rc}")
        rows = []
        with open(os.path.join(outdir, "sweep.csv"), newline="") as f:
            for row in csv.DictReader(f):
                rows.append({k: _number(v) for k, v in row.items()})
        return rows


def _number(s):
    try:
        return float(s)
    except ValueError:
        return s


def read_image(path):
    """An image file as H x W x 4 float32 (alpha 1 where it has none)."""
    msg = ctypes.create_string_buffer(_MSG)
    w, h, px = ctypes.c_int(), ctypes.c_int(), _vp()
    if _lib.nb_image_read(str(path).encode(), ctypes.byref(w), ctypes.byref(h),
                          ctypes.byref(px), msg):
        raise Error(_text(msg))
    try:
        n = w.value * h.value * 4
        a = numpy.ctypeslib.as_array(ctypes.cast(px, ctypes.POINTER(ctypes.c_float)), (n,))
        return a.reshape(h.value, w.value, 4).copy()
    finally:
        _libc.free(px)


def write_image(path, image):
    """An H x W x 4 float32 image (render's) to a file, its format by the
    extension, as nimbus render -o writes it."""
    a = numpy.ascontiguousarray(image, numpy.float32)
    if a.ndim != 3 or a.shape[2] != 4:
        raise Error(f"an image is H x W x 4, not {a.shape}")
    msg = ctypes.create_string_buffer(_MSG)
    if _lib.nb_image_write(str(path).encode(), a.shape[1], a.shape[0], a.ctypes.data, msg):
        raise Error(_text(msg))
