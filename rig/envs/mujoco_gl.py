"""Pick a headless OpenGL backend for MuJoCo before `mujoco` is imported.

MuJoCo reads `MUJOCO_GL` once, when `mujoco` is first imported, and its default (GLFW) needs a
display. When the user has not set it, `select()` probes EGL, then OSMesa, with plain ctypes calls
(the probe must not import PyOpenGL, which also fixes its platform at first import) and sets the
first that works. `require()` raises one line naming the Debian package that is missing.
`select()` also keeps Mesa's software rasteriser single-threaded (LP_NUM_THREADS=0) unless it is set.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

BACKENDS = ("egl", "osmesa")
EGL_PLATFORM_DEVICE_EXT = 0x313F
INSTALL_HINT = "run scripts/install-system-deps.sh (as root), or set MUJOCO_GL yourself"

_failure: str | None = None
_late = False  # mujoco was imported before select() with MUJOCO_GL unset


def _probe_egl() -> str | None:
    """None when an EGL display can be initialised, else what is missing (a Debian package)."""
    try:
        lib = ctypes.CDLL("libEGL.so.1")
    except OSError:
        return "libEGL.so.1 not found (Debian package libegl1)"
    # PyOpenGL's EGL platform takes its GL entry points from libOpenGL or libGL.
    if ctypes.util.find_library("OpenGL") is None and ctypes.util.find_library("GL") is None:
        return "libGL not found (Debian package libgl1)"
    lib.eglGetProcAddress.restype = ctypes.c_void_p
    lib.eglGetProcAddress.argtypes = [ctypes.c_char_p]
    query_address = lib.eglGetProcAddress(b"eglQueryDevicesEXT")
    display_address = lib.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
    if not query_address or not display_address:
        return "EGL has no device extension (Debian package libegl-mesa0)"
    query_devices = ctypes.CFUNCTYPE(
        ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int)
    )(query_address)
    platform_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(
        display_address
    )
    devices = (ctypes.c_void_p * 16)()
    count = ctypes.c_int(0)
    # glvnd answers this itself: no device means no vendor library (Mesa's, or NVIDIA's driver).
    if not query_devices(16, devices, ctypes.byref(count)) or count.value == 0:
        return "EGL lists no device (Debian package libegl-mesa0)"
    lib.eglInitialize.restype = ctypes.c_uint
    lib.eglInitialize.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.eglTerminate.argtypes = [ctypes.c_void_p]
    # The same path as mujoco.egl: a display straight on a device, no window system.
    for i in range(count.value):
        display = platform_display(EGL_PLATFORM_DEVICE_EXT, devices[i], None)
        if display and lib.eglInitialize(display, None, None):
            lib.eglTerminate(display)
            return None
    return "no EGL device initialises (Mesa's software driver: Debian package libgl1-mesa-dri)"


def _probe_osmesa() -> str | None:
    # PyOpenGL finds the library the same way (ctypes.util.find_library("OSMesa")).
    name = ctypes.util.find_library("OSMesa")
    try:
        if name is None:
            raise OSError
        lib = ctypes.CDLL(name)
    except OSError:
        return "libOSMesa not found (Debian package libosmesa6)"
    if not hasattr(lib, "OSMesaCreateContextExt"):
        return f"{name} lacks OSMesaCreateContextExt (Debian package libosmesa6)"
    return None


_PROBES = {"egl": _probe_egl, "osmesa": _probe_osmesa}


def _mujoco_imported() -> bool:
    return "mujoco" in sys.modules


def select() -> str | None:
    """Set MUJOCO_GL to the first backend that works unless the user chose one; return it (None: none works)."""
    global _failure, _late
    # Mesa's llvmpipe renders in the calling thread: as fast at 48x48 as its thread pool (one core,
    # not all), and a process that has rendered can still fork (forked pool threads hang the child).
    os.environ.setdefault("LP_NUM_THREADS", "0")
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        return chosen
    # Too late to choose once mujoco is imported: it took GLFW, which may still work (a display).
    _late = _mujoco_imported()
    # PyOpenGL's own platform variable, when set, leaves only that backend usable.
    platform = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    candidates = [platform] if platform in BACKENDS else list(BACKENDS)
    reasons = []
    for backend in candidates:
        reason = _PROBES[backend]()
        if reason is None:
            if _late:
                return None
            os.environ["MUJOCO_GL"] = backend
            _failure = None
            return backend
        reasons.append(f"{backend}: {reason}")
    _failure = "MuJoCo cannot render offscreen (" + "; ".join(reasons) + f"); {INSTALL_HINT}"
    return None


def require() -> None:
    """Raise RuntimeError (one line, naming the missing package) when `select()` found no backend."""
    if _failure is not None:
        raise RuntimeError(_failure)


def render_error(error: Exception) -> RuntimeError:
    """A one-line error for a renderer that failed to start anyway."""
    backend = os.environ.get("MUJOCO_GL", "unset")
    if _late:
        return RuntimeError(
            "MuJoCo was imported before rig.envs.robot could choose its OpenGL backend: "
            "set MUJOCO_GL=egl (or osmesa) before starting Python, or import rig.envs.robot first"
        )
    return RuntimeError(
        f"MuJoCo could not create an offscreen renderer with MUJOCO_GL={backend} "
        f"({type(error).__name__}: {str(error).splitlines()[0] if str(error) else ''}); "
        f"EGL needs libegl1 libegl-mesa0 libgl1-mesa-dri, OSMesa needs libosmesa6; {INSTALL_HINT}"
    )
