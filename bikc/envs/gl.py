"""Headless OpenGL selection for MuJoCo rendering.

MuJoCo reads ``MUJOCO_GL`` when its rendering module is first imported, so ``ensure_gl()`` must run
before ``dm_control.mujoco`` is imported. When the variable is unset we pick EGL, then OSMesa, and log
which; with neither library present the error names the Debian packages to install.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import os

from bikc.errors import BikcError

log = logging.getLogger(__name__)

_LIBS = {
    "egl": ("libEGL.so.1", "libEGL.so"),
    "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"),
}
_DEBIAN = {
    "egl": "libegl1 libegl-mesa0 libgl1-mesa-dri",
    "osmesa": "libosmesa6",
}


class GLError(BikcError):
    """No usable OpenGL backend for headless rendering."""


def _loadable(names: tuple[str, ...]) -> bool:
    for name in names:
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return False


def ensure_gl() -> str:
    """Make sure ``MUJOCO_GL`` names a backend that loads here; return it."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        backend = chosen.lower()
        if backend in _LIBS and not _loadable(_LIBS[backend]):
            raise GLError(
                f"MUJOCO_GL={chosen} but its library ({_LIBS[backend][0]}) cannot be loaded; install it with "
                f"`apt-get install {_DEBIAN[backend]}`, or unset MUJOCO_GL to let bikc pick"
            )
        return backend
    for backend in ("egl", "osmesa"):
        if _loadable(_LIBS[backend]):
            os.environ["MUJOCO_GL"] = backend
            if backend == "egl":
                # Mesa's EGL picks its software device itself; no X display is needed.
                os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
            else:
                os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
            log.info("MUJOCO_GL was unset: using %s for headless rendering", backend)
            return backend
    raise GLError(
        "no headless OpenGL backend found for MuJoCo rendering (tried EGL and OSMesa). Install one with "
        f"`apt-get install {_DEBIAN['egl']}` (EGL, preferred) or `apt-get install {_DEBIAN['osmesa']}` (OSMesa)"
    )
