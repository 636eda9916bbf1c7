"""``Frame``: what a backend returns for one rendered ``Scene``.

Every image here is ``arr[y, x]`` with row 0 at the **top** of the picture.

A backend may hand ``linear``, ``depth`` and ``primitive`` over as :class:`Deferred`: the
array is then made when it is first read (the Numba backend keeps only the pixels that
triangles wrote, and most callers read only ``color``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .wording import plural


class NoPrimitiveIdsError(RuntimeError):
    """The frame has no primitive ids (``Frame.primitive is None``), so no coverage either."""


class Deferred:
    """An array a :class:`Frame` makes when it is first read: ``make()`` returns it."""

    __slots__ = ("make",)

    def __init__(self, make: Callable[[], np.ndarray]):
        self.make = make


class _MadeWhenRead:
    """A Frame attribute that may be given as a :class:`Deferred`; reading it makes the
    array once and keeps it."""

    def __set_name__(self, owner, name):
        self.slot = "_stored_" + name

    def __get__(self, frame, owner=None):
        if frame is None:
            return self
        value = frame.__dict__[self.slot]
        if isinstance(value, Deferred):
            value = frame.__dict__[self.slot] = value.make()
        return value

    def __set__(self, frame, value):
        frame.__dict__[self.slot] = value


@dataclass(eq=False)
class Frame:
    """One rendered frame.

    Attributes
    ----------
    color : (H, W, 3) uint8
        The framebuffer: sRGB-encoded when the scene asks for it (``GL_FRAMEBUFFER_SRGB``).
    linear : (H, W, 3) float32
        The colour the output stage encodes: fragment-shader output clamped to [0, 1], or
        the clear colour.
    depth : (H, W) float32
        Window depth as the 24-bit depth buffer holds it (``d24 / (2**24 - 1)``); 1.0 where
        cleared.
    primitive : (H, W) int64 or None
        Submission index of the triangle that wrote the pixel (triangles of all draws
        counted in order), -1 where none did. :meth:`draw_index` and
        :meth:`triangle_index` split it. ``None`` where the backend did not find out (the
        GL backend without ``primitive_ids=True``); :attr:`covered` and the two methods
        then raise :class:`NoPrimitiveIdsError`.
    draw_offsets : (D + 1,) int64
        ``draw_offsets[d]`` is the submission index of draw ``d``'s first triangle.
    renderer : str
        Who rendered it (``"softraster numpy"``, or the GL renderer string).
    tolerance : softraster.tolerance.Tolerance or None
        What a correct implementation could put in each pixel (``lower``/``upper`` (H, W, 3)
        uint8 and a reason per pixel), when asked for with ``render(..., tolerance=True)``.
    """

    color: np.ndarray
    linear: np.ndarray
    depth: np.ndarray
    primitive: np.ndarray
    draw_offsets: np.ndarray
    renderer: str = "softraster"
    extras: dict = field(default_factory=dict)
    #: per-pixel admissible colour bounds (``render(..., tolerance=True)``), else None
    tolerance: object = None

    @property
    def height(self) -> int:
        return self.color.shape[0]

    @property
    def width(self) -> int:
        return self.color.shape[1]

    @property
    def covered(self) -> np.ndarray:
        """``(H, W) bool``: pixels some triangle wrote."""
        return self._primitive() >= 0

    def _primitive(self) -> np.ndarray:
        if self.primitive is None:
            raise NoPrimitiveIdsError(
                f"this frame ({self.renderer}) does not say which triangle wrote each pixel, so neither "
                "covered, draw_index() nor triangle_index() is known; with the GL backend render with "
                "primitive_ids=True (a second pass)"
            )
        return self.primitive

    def save(self, path, overwrite: bool = False):
        """Write :attr:`color` as a PNG at ``path``, atomically, and return the ``Path``; an
        existing file is replaced only with ``overwrite=True`` (else ``FileExistsError``)."""
        from .images import save_png

        return save_png(path, self.color, overwrite=overwrite)

    def __getstate__(self) -> dict:
        """Pickled with every array made (a :class:`Deferred`'s maker need not pickle: a batch's
        worker processes send their frames back)."""
        return {k: v.make() if isinstance(v, Deferred) else v for k, v in self.__dict__.items()}

    def __repr__(self) -> str:
        """Size, renderer and counts, never the arrays."""
        draws = len(self.draw_offsets) - 1
        bounds = f", tolerance for {self.tolerance.subpixel_bits} sub-pixel bits" if self.tolerance is not None else ""
        covered = "coverage unknown" if self.primitive is None else f"{int(self.covered.sum()):,} covered pixels"
        return (f"Frame({self.width}x{self.height}, renderer={self.renderer!r}, {plural(draws, 'draw')}, "
                f"{covered}{bounds})")

    def draw_index(self) -> np.ndarray:
        """``(H, W) int64``: which draw wrote each pixel, -1 for none."""
        d = np.searchsorted(self.draw_offsets, self._primitive(), side="right") - 1
        return np.where(self.covered, d, -1)

    def triangle_index(self) -> np.ndarray:
        """``(H, W) int64``: the triangle's index within its draw, -1 for none."""
        d = self.draw_index()  # -1 exactly where no triangle wrote the pixel
        return np.where(d >= 0, self.primitive - self.draw_offsets[np.maximum(d, 0)], -1)


# (set after @dataclass, which keeps the fields, their order and the generated __init__, whose
# assignments then go through the descriptors)
for _name in ("linear", "depth", "primitive"):
    _attribute = _MadeWhenRead()
    _attribute.__set_name__(Frame, _name)
    setattr(Frame, _name, _attribute)
del _name, _attribute
