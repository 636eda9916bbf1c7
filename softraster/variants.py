"""Legal variants: the choices OpenGL leaves to an implementation, as one set of options.

A :class:`Variant` names one correct implementation that is not llvmpipe: another sub-pixel
precision, tie rule, clipping strategy, depth format, set-up corners, snapping rounding,
viewport formula, encoder rounding or shader precision. Each field is a keyword of the
reference pipeline's own stage functions (``pipeline/setup``, ``raster``, ``clip``,
``depth``, ``shade``, ``output``), with the reference's choice as the default, so

    sr.render(scene, variant=Variant(subpixel_bits=4, setup_corners="float"))

renders through the same code as the reference, switched to that behaviour (NumPy only:
the Numba and GL backends have no such options). The tolerance model
(:mod:`softraster.tolerance`) must admit every pixel of every such render with the
matching ``subpixel_bits``; ``tests/test_legal_variants.py`` checks it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from .pipeline.clip import CLIP_STRATEGIES
from .pipeline.output import ENCODER_ROUNDINGS
from .pipeline.raster import DEPTH_FORMATS
from .pipeline.setup import SUBPIXEL_BITS, VIEWPORT_FORMULAS

#: every field's legal values (the first is the reference's)
CHOICES = {
    "subpixel_bits": (8, 6, 4),
    "tie_x": ("left", "right"),
    "tie_y": ("bottom", "top"),
    "clipping": CLIP_STRATEGIES,
    "depth_format": DEPTH_FORMATS,
    "setup_corners": ("snapped", "float"),
    "snap_rounding": ("half-even", "half-up"),
    "viewport": VIEWPORT_FORMULAS,
    "encoder_rounding": ENCODER_ROUNDINGS,
    "shader_precision": ("float32", "float64"),
}


@dataclass(frozen=True)
class Variant:
    """One legal implementation; the defaults are the reference (llvmpipe's rules).

    subpixel_bits : int -- snapping grid, 4, 6 or 8 bits (any of 1..8 works)
    tie_x, tie_y : str -- which edges own centres exactly on them: ``"left"`` or
        ``"right"`` (sloped and vertical), ``"bottom"`` or ``"top"`` (horizontal), in the
        picture (row 0 at the top)
    clipping : str -- ``"guard-band"`` (near/far only, x/y within a 16384 px band),
        ``"six-plane"``, or ``"homogeneous"`` (no geometric clipping; near/far per fragment)
    depth_format : str -- ``"unorm24"`` or ``"float32"``
    setup_corners : str -- attribute and depth planes set up on the ``"snapped"`` corners
        or on the unsnapped ``"float"`` ones
    snap_rounding : str -- ``"half-even"`` or ``"half-up"``
    viewport : str -- the float formula of the viewport transform (``setup.VIEWPORT_FORMULAS``)
    encoder_rounding : str -- float-to-8-bit: ``"nearest"``, ``"down"``, ``"up"``, ``"far"``
    shader_precision : str -- ``"float32"`` or ``"float64"`` varyings and shader arithmetic
    """

    subpixel_bits: int = SUBPIXEL_BITS
    tie_x: str = "left"
    tie_y: str = "bottom"
    clipping: str = "guard-band"
    depth_format: str = "unorm24"
    setup_corners: str = "snapped"
    snap_rounding: str = "half-even"
    viewport: str = "divide"
    encoder_rounding: str = "nearest"
    shader_precision: str = "float32"

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "subpixel_bits":
                if not (isinstance(value, int) and 1 <= value <= SUBPIXEL_BITS):
                    raise ValueError(f"Variant: subpixel_bits must be an int in 1..{SUBPIXEL_BITS}, got {value!r}")
            elif value not in CHOICES[f.name]:
                raise ValueError(f"Variant: {f.name} must be one of {CHOICES[f.name]}, got {value!r}")

    @property
    def is_reference(self) -> bool:
        return self == REFERENCE

    def describe(self) -> str:
        """``"subpixel_bits=4, setup_corners=float"``: the fields that differ from the reference."""
        diff = [f"{f.name}={getattr(self, f.name)}" for f in fields(self)
                if getattr(self, f.name) != getattr(REFERENCE, f.name)]
        return ", ".join(diff) or "reference"


REFERENCE = Variant()
