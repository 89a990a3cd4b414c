"""A standalone (window-less) OpenGL 3.3 context for off-screen rendering: EGL by
default (no display needed: headless machines and CI, with Mesa's llvmpipe where there
is no GPU), or moderngl's default (GLX/WGL). Shared by the off-screen projector and the
mesh preview."""

from __future__ import annotations

import moderngl

from scanner.errors import DeviceError


def standalone_context(backend: str = "egl", who: str = "projector") -> moderngl.Context:
    """A new context; DeviceError in one line naming ``who`` when none can be made."""
    kwargs = {"backend": "egl"} if backend == "egl" else {}
    try:
        return moderngl.create_standalone_context(require=330, **kwargs)
    except Exception as exc:  # noqa: BLE001 - glcontext raises plain Exceptions
        raise DeviceError(f"{who}: no off-screen OpenGL 3.3 context ({exc}); on Linux "
                          "install Mesa's EGL and drivers (libegl1 libegl-mesa0 "
                          "libgl1-mesa-dri), or set backend: default") from None
