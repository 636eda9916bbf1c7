"""``render(scene, backend="numpy") -> Frame``: the seam between scenes and backends."""

from __future__ import annotations

import difflib
import inspect

from .backends import get_backend
from .frame import Frame
from .scene import Scene


def render(scene: Scene, backend: str = "numpy", progress=None, tolerance=False, **options) -> Frame:
    """Render ``scene`` with ``backend`` (``"numpy"``, ``"numba"`` or ``"gl"``).

    ``progress(done, total)``, if given, is called after each draw. ``tolerance``: also
    compute :attr:`Frame.tolerance`, the values a correct implementation with 8 sub-pixel
    bits (or ``tolerance`` bits, if an int) could put in each pixel (:func:`bounds`: the
    numba backend computes its own, the same bits; the others the NumPy definition's). ``options`` go to the
    backend: ``timer`` (numpy, numba: seconds per stage), ``variant`` (numpy: another legal
    implementation's choices, a :class:`~softraster.variants.Variant`), ``ctx``, ``float_target``,
    ``primitive_ids``, ``gl_meshes`` (gl). An option the backend does not take is a
    ``TypeError`` naming it, never silently ignored.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"render: expected a Scene, got {type(scene).__name__}")
    module = get_backend(backend)
    _check_options(backend, module.render, options)
    frame = module.render(scene, progress=progress, **options)
    if tolerance is not False:
        frame.tolerance = bounds(scene, backend, 8 if tolerance is True else int(tolerance))
    return frame


#: the backends that compute a reference and its bounds (``crosscheck``'s ``backend``)
REFERENCE_BACKENDS = ("numba", "numpy")


def bounds(scene: Scene, backend: str = "numba", subpixel_bits: int = 8):
    """``scene``'s per-pixel bounds (:class:`~softraster.tolerance.Tolerance`) computed by
    ``backend``: its module's ``tolerance(scene, subpixel_bits)`` where it has one (numba:
    bit for bit the definition's), else :func:`~softraster.tolerance.compute_tolerance`,
    the NumPy definition."""
    own = getattr(get_backend(backend), "tolerance", None)
    if own is None:
        from .tolerance import compute_tolerance

        return compute_tolerance(scene, subpixel_bits)
    return own(scene, subpixel_bits)


def backend_options(function) -> list[str]:
    """The keyword options a backend's ``render`` names (its ``**rest``, if any, does not count)."""
    kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
    return [n for n, p in inspect.signature(function).parameters.items()
            if p.kind in kinds and n not in ("scene", "progress")]


def _check_options(backend: str, function, options: dict) -> None:
    if not options:  # (inspect.signature costs a small frame some 30 us)
        return
    known = backend_options(function)
    for name in options:
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            takes = f"it takes {', '.join(known)}" if known else "it takes none"
            raise TypeError(f"render: backend {backend!r} has no option {name!r}{hint}; {takes}")
