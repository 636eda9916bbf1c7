"""``render(scene, backend="numpy") -> Frame``: the seam between scenes and backends."""

from __future__ import annotations

from .backends import get_backend
from .frame import Frame
from .scene import Scene


def render(scene: Scene, backend: str = "numpy", progress=None, **options) -> Frame:
    """Render ``scene`` with ``backend`` (``"numpy"``, ``"numba"`` or ``"gl"``).

    ``progress(done, total)``, if given, is called after each draw. ``options`` go to the
    backend (e.g. the GL backend's ``ctx``).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"render: expected a Scene, got {type(scene).__name__}")
    return get_backend(backend).render(scene, progress=progress, **options)
