"""One interface, several implementations: ``render(scene) -> Frame``.

* ``numpy``: the reference pipeline (``softraster.pipeline``), the definition;
* ``numba``: the same pipeline compiled, bit-identical frames;
* ``gl``: a real OpenGL 4.3 context (moderngl, EGL) running the seed's GLSL shaders.

Backends are imported on first use, so ``import softraster`` loads neither Numba nor GL.
"""

from __future__ import annotations

import importlib

BACKENDS = {
    "numpy": "softraster.backends.numpy_backend",
    "numba": "softraster.backends.numba_backend",
    "gl": "softraster.backends.gl_backend",
}


def get_backend(name: str):
    """The module implementing backend ``name`` (it defines ``render(scene, progress=None)``)."""
    if name not in BACKENDS:
        raise ValueError(f"unknown backend {name!r}; choose one of {', '.join(BACKENDS)}")
    return importlib.import_module(BACKENDS[name])
