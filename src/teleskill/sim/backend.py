"""Choose MuJoCo's OpenGL backend for headless rendering before ``mujoco`` is imported.

``MUJOCO_GL`` set by the user always wins. Otherwise: ``egl`` when libEGL is installed (Mesa llvmpipe
renders on the CPU), else ``osmesa`` (``apt-get install libosmesa6``), else ``glfw`` when a display exists.
"""

from __future__ import annotations

import ctypes.util
import os


def choose_gl_backend() -> str:
    """The backend to use on this machine (does not change the environment)."""
    if os.environ.get("MUJOCO_GL"):
        return os.environ["MUJOCO_GL"]
    if ctypes.util.find_library("EGL"):
        return "egl"
    if ctypes.util.find_library("OSMesa"):
        return "osmesa"
    return "glfw" if os.environ.get("DISPLAY") else "egl"


def ensure_gl_backend() -> str:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM`` to match) if unset; returns the backend in use."""
    backend = choose_gl_backend()
    os.environ.setdefault("MUJOCO_GL", backend)
    if backend in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend
