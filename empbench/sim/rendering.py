"""Headless OpenGL for MuJoCo: pick a backend before mujoco is imported, and render frames that are never blank.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so :func:`choose_gl_backend` runs from
``empbench/__init__.py`` before anything imports mujoco. An explicit ``MUJOCO_GL`` always wins. The same import
asks Mesa's software rasteriser to draw in the calling thread (:func:`draw_in_calling_thread`), unless told
otherwise.
"""

from __future__ import annotations

import ctypes
import itertools
import os
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

# backend -> (shared libraries that must load, Debian packages that provide them)
_BACKENDS: dict[str, tuple[tuple[str, ...], str]] = {
    "egl": (("libEGL.so.1", "libOpenGL.so.0"), "libegl1 libgl1-mesa-dri libopengl0"),
    "osmesa": (("libOSMesa.so.8",), "libosmesa6"),
}
INSTALL_HINT = (
    "Install a headless GL stack, e.g. as root on Debian/Ubuntu: "
    "`apt-get install -y libegl1 libgl1-mesa-dri libopengl0` (EGL) or `apt-get install -y libosmesa6` (OSMesa), "
    "or set MUJOCO_GL to a backend that works on this machine."
)


MUJOCO_IMPORTED_FIRST = False  # mujoco was imported before empbench could set MUJOCO_GL


class RenderingUnavailable(RuntimeError):
    """No offscreen OpenGL backend could be started; the message names the Debian packages to install."""


def _loadable(libs: tuple[str, ...]) -> bool:
    for lib in libs:
        try:
            ctypes.CDLL(lib)
        except OSError:
            return False
    return True


def choose_gl_backend() -> str | None:
    """Set ``MUJOCO_GL`` to the first backend whose libraries load (EGL, then OSMesa) unless already set.

    Returns the backend in force, or None when none is available (rendering will then raise
    :class:`RenderingUnavailable`; state-only work still runs).
    """
    global MUJOCO_IMPORTED_FIRST
    current = os.environ.get("MUJOCO_GL")
    if current:
        return current
    MUJOCO_IMPORTED_FIRST = "mujoco" in sys.modules
    for backend, (libs, _) in _BACKENDS.items():
        if _loadable(libs):
            os.environ["MUJOCO_GL"] = backend
            if backend == "osmesa":
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            return backend
    return None


# Mesa's software rasteriser (llvmpipe, what EGL and OSMesa run without a GPU) spreads every frame over worker
# threads. A 64 x 64 frame is a handful of tiles, and handing them to the workers and waiting for them costs more
# than drawing them: drawing in the calling thread made a frame about 3x faster on the 2-core development machine
# (docs/performance.md), with the same pixels to the bit (tests/test_envs.py). A GPU driver ignores the variable.
RASTERISER_THREADS_VARIABLE = "LP_NUM_THREADS"


def draw_in_calling_thread() -> str:
    """Set ``LP_NUM_THREADS=0`` (llvmpipe draws in the thread that asks) unless already set; returns the value in
    force. Mesa reads it when the first GL context starts, so this runs on ``import empbench``, like
    :func:`choose_gl_backend`; an explicit value (e.g. ``LP_NUM_THREADS=4`` for large frames) always wins."""
    return os.environ.setdefault(RASTERISER_THREADS_VARIABLE, "0")


def missing_packages_message() -> str:
    """A human-readable account of which GL libraries failed to load and which packages provide them."""
    lines = []
    for backend, (libs, packages) in _BACKENDS.items():
        missing = [lib for lib in libs if not _loadable((lib,))]
        state = "ok" if not missing else f"missing {', '.join(missing)} (Debian: {packages})"
        lines.append(f"  {backend}: {state}")
    return "\n".join(lines)


_OWNED_GL: dict[type, type] = {}


def _owned(gl_class: Any) -> Any:
    """``gl_class`` without its finaliser: a FrameRenderer frees its GL context in close(), after the MjrContext
    that lives in it; the context's own finaliser could run first under cyclic garbage collection."""
    if not isinstance(gl_class, type):
        return gl_class
    if gl_class not in _OWNED_GL:
        _OWNED_GL[gl_class] = type(f"_Owned{gl_class.__name__}", (gl_class,), {"__del__": lambda self: None})
    return _OWNED_GL[gl_class]


def _current_check(gl_class: Any, gl: Any) -> Callable[[], bool] | None:
    """A cheap test of whether ``gl`` is the GL context current in this thread, for MuJoCo's EGL and OSMesa
    contexts (which keep their handle as ``_context``), or None where there is none. Making a context current
    flushes the rasteriser's pipeline even when it already was, so a renderer asks first."""
    ours = getattr(getattr(gl, "_context", None), "address", None)
    if ours is None:
        return None
    try:
        if gl_class.__module__ == "mujoco.egl":
            from OpenGL import EGL

            query = EGL.eglGetCurrentContext
            library = getattr(query, "DLL", None)
            if library is not None:  # the same C function without PyOpenGL's wrapper (~5x cheaper per frame)
                bare = ctypes.CFUNCTYPE(ctypes.c_void_p)(("eglGetCurrentContext", library))

                def bare_is_current() -> bool:
                    return bare() == ours

                return bare_is_current
        elif gl_class.__module__ == "mujoco.osmesa":
            from OpenGL import osmesa

            query = osmesa.OSMesaGetCurrentContext
        else:
            return None
    except Exception:  # no PyOpenGL binding for it: make the context current every time
        return None

    def is_current() -> bool:
        current = query()
        return bool(current) and current.address == ours

    return is_current


class FrameRenderer:
    """An offscreen renderer for one model and camera; use as a context manager or call :meth:`close`.

    It drives MuJoCo's own rendering calls directly (one GL context, one ``MjrContext``, one ``MjvScene`` and
    one camera, all made once), so a frame costs ``mjv_updateScene`` + ``mjr_render`` + ``mjr_readPixels`` and
    nothing else: the frames are those of ``mujoco.Renderer`` (same scene size, font scale and offscreen
    buffer), without its per-frame Python (a camera object, a flag copy, making the context current, a
    vertical flip through a temporary). :meth:`render_states` draws many states in one call.
    """

    def __init__(self, model: Any, *, size: int = 64, camera: str | int | None = None) -> None:
        import mujoco

        self._gl: Any = None
        self._context: Any = None
        self._is_current: Callable[[], bool] | None = None
        self._camera = self._fixed_camera(model, camera)  # a bad camera name fails before any GL is made
        try:
            self._gl = _owned(mujoco.GLContext)(size, size)
            self._gl.make_current()
            self._is_current = _current_check(mujoco.GLContext, self._gl)
            self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            if self._context.offWidth < size or self._context.offHeight < size:
                mujoco.mjr_resizeOffscreen(max(size, self._context.offWidth), max(size, self._context.offHeight),
                                           self._context)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        except Exception as exc:  # mujoco raises several types depending on the backend
            self.close()
            if MUJOCO_IMPORTED_FIRST:
                raise RenderingUnavailable(
                    f"could not start offscreen rendering: {exc}\nmujoco was imported before empbench, so it chose "
                    "its GL backend before MUJOCO_GL was set. Import empbench before mujoco, or set MUJOCO_GL=egl "
                    "(or osmesa) in the environment."
                ) from exc
            raise RenderingUnavailable(
                f"could not start offscreen rendering with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}: {exc}\n"
                f"{missing_packages_message()}\n{INSTALL_HINT}"
            ) from exc
        self._model = model
        self._scene = mujoco.MjvScene(model, maxgeom=10000)  # mujoco.Renderer's default
        self._option = mujoco.MjvOption()
        self._rect = mujoco.MjrRect(0, 0, size, size)
        self._pixels = np.empty((size, size, 3), dtype=np.uint8)  # what GL reads, bottom row first
        self.camera = -1 if camera is None else camera
        self.size = size

    @staticmethod
    def _fixed_camera(model: Any, camera: str | int | None) -> Any:
        import mujoco

        cam = mujoco.MjvCamera()
        camera_id = -1 if camera is None else camera
        if isinstance(camera_id, str):
            camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_id)
            if camera_id == -1:
                raise ValueError(f"the camera {camera!r} does not exist in this model (cameras: "
                                 f"{[model.camera(i).name for i in range(model.ncam)]})")
        if not -1 <= camera_id < model.ncam:
            raise ValueError(f"camera id {camera_id} is out of range [-1, {model.ncam})")
        if camera_id == -1:  # MuJoCo's default free camera, as mujoco.Renderer uses for camera=-1
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(model, cam)
        else:
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = camera_id
        return cam

    def _live_context(self) -> Any:
        if self._context is None:
            raise RuntimeError("this FrameRenderer is closed")
        if self._is_current is None or not self._is_current():  # another renderer may have made its own current
            self._gl.make_current()
        return self._context

    def _draw_and_read(self, data: Any, out: np.ndarray, context: Any) -> None:
        import mujoco

        mujoco.mjv_updateScene(self._model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._rect, self._scene, context)
        mujoco.mjr_readPixels(self._pixels, None, self._rect, context)
        flipped = self._pixels[::-1]  # GL's rows run bottom-up
        if out.flags.c_contiguous:
            out[...] = flipped
        else:  # a frame's place in a stack of frames: numpy copies 3-byte pixels one by one, whole rows of a
            for c in range(3):  # channel several times faster
                out[..., c] = flipped[..., c]

    def render(self, data: Any, *, out: np.ndarray | None = None) -> np.ndarray:
        """Render the current state of ``data`` (positions must be up to date: call mj_forward/mj_kinematics),
        into ``out`` (any (size, size, 3) uint8 array or view, reused) if given, else into a new array."""
        if out is None:
            out = np.empty((self.size, self.size, 3), dtype=np.uint8)
        self._draw_and_read(data, out, self._live_context())
        return out

    def render_states(self, data: Any, physics_states: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Render full-physics MuJoCo state vectors ``(..., nstate)`` into ``out`` ``(..., size, size, 3)`` (any
        uint8 array or view with the same leading shape): each is set into ``data`` with ``mj_setState`` and
        ``mj_forward``, exactly as :meth:`empbench.contract.scene.Scene.write_state` does, then drawn."""
        import mujoco

        lead = physics_states.shape[:-1]
        if out.shape != lead + (self.size, self.size, 3):
            raise ValueError(f"out has shape {out.shape}, expected {lead + (self.size, self.size, 3)}")
        context = self._live_context()
        full = mujoco.mjtState.mjSTATE_FULLPHYSICS
        for index in itertools.product(*map(range, lead)):  # np.ndindex's order, without its setup cost
            mujoco.mj_setState(self._model, data, physics_states[index], full)
            mujoco.mj_forward(self._model, data)
            self._draw_and_read(data, out[index], context)
        return out

    def close(self) -> None:
        context, gl = getattr(self, "_context", None), getattr(self, "_gl", None)
        self._context = self._gl = None
        if context is not None:
            if gl is not None:
                gl.make_current()
            context.free()
        if gl is not None:
            gl.free()

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # a safety net; explicit close() is the contract
        try:
            self.close()
        except Exception:
            pass


def is_blank(frame: np.ndarray, *, min_std: float = 2.0) -> bool:
    """True when a frame carries no picture: (near) constant over all its pixels."""
    return float(np.asarray(frame, dtype=np.float32).std()) < min_std
