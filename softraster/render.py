"""``render(scene, backend="numpy") -> Frame``: the seam between scenes and backends."""

from __future__ import annotations

from .backends import get_backend
from .frame import Frame
from .scene import Scene


def render(scene: Scene, backend: str = "numpy", progress=None, tolerance=False, **options) -> Frame:
    """Render ``scene`` with ``backend`` (``"numpy"``, ``"numba"`` or ``"gl"``).

    ``progress(done, total)``, if given, is called after each draw. ``tolerance``: also
    compute :attr:`Frame.tolerance`, the values a correct implementation with 8 sub-pixel
    bits (or ``tolerance`` bits, if an int) could put in each pixel. ``options`` go to the
    backend (e.g. the GL backend's ``ctx``; the NumPy backend's ``variant``, a
    :class:`~softraster.variants.Variant`: another legal implementation's choices).
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"render: expected a Scene, got {type(scene).__name__}")
    if options.get("variant") is not None and backend != "numpy":
        raise ValueError(f"render: legal variants are options of the NumPy reference only, not of backend {backend!r}")
    frame = get_backend(backend).render(scene, progress=progress, **options)
    if tolerance is not False:
        from .tolerance import compute_tolerance

        frame.tolerance = compute_tolerance(scene, 8 if tolerance is True else int(tolerance))
    return frame
