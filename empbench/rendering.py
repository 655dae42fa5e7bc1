"""Headless OpenGL for MuJoCo: pick a backend before mujoco is imported, and render frames that are never blank.

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, so :func:`choose_gl_backend` runs from
``empbench/__init__.py`` before anything imports mujoco. An explicit ``MUJOCO_GL`` always wins.
"""

from __future__ import annotations

import ctypes
import os
import sys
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


def missing_packages_message() -> str:
    """A human-readable account of which GL libraries failed to load and which packages provide them."""
    lines = []
    for backend, (libs, packages) in _BACKENDS.items():
        missing = [lib for lib in libs if not _loadable((lib,))]
        state = "ok" if not missing else f"missing {', '.join(missing)} (Debian: {packages})"
        lines.append(f"  {backend}: {state}")
    return "\n".join(lines)


class FrameRenderer:
    """An offscreen renderer for one model and camera; use as a context manager or call :meth:`close`."""

    def __init__(self, model: Any, *, size: int = 64, camera: str | int | None = None) -> None:
        import mujoco

        if model.vis.global_.offwidth < size or model.vis.global_.offheight < size:
            model.vis.global_.offwidth = max(size, model.vis.global_.offwidth)
            model.vis.global_.offheight = max(size, model.vis.global_.offheight)
        try:
            self._renderer = mujoco.Renderer(model, height=size, width=size)
        except Exception as exc:  # mujoco raises several types depending on the backend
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
        self.camera = -1 if camera is None else camera
        self.size = size

    def render(self, data: Any, *, out: np.ndarray | None = None) -> np.ndarray:
        """Render the current state of ``data`` (positions must be up to date: call mj_forward/mj_kinematics),
        into ``out`` (a C-contiguous (size, size, 3) uint8 array, reused) if given."""
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render(out=out)

    def close(self) -> None:
        renderer = getattr(self, "_renderer", None)
        if renderer is not None:
            renderer.close()
            self._renderer = None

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
