"""Helpers for testing softraster, and programs checked against it.

Nothing here needs Hypothesis; the strategies live in :mod:`softraster.testing.strategies`
(``pip install softraster[test]``), and ``assert_matches_reference`` (check a GPU's picture
against the reference) in :mod:`softraster.testing.reference`.

Placing triangles exactly in window space
-----------------------------------------
With ``projection`` and ``camera`` both the identity (:func:`flat_scene`), clip coordinates
are object coordinates with ``w = 1``, so NDC *are* the positions and
``x_win = (x + 1) W/2``, ``y_win = (y + 1) H/2`` (GL, y up). The helpers below speak **image
orientation** instead (row 0 at the top, ``y`` growing downwards), as :class:`~softraster.Frame`
does, in pixels or in the rasterizer's fixed point (:data:`ONE` = 256 steps per pixel).

:func:`fixed_to_ndc` turns integer fixed-point coordinates into float32 NDC that the pipeline
snaps back to *exactly* those integers: the float32 round-off of the divide and viewport
transform is below 0.01 fixed-point steps for images up to a few thousand pixels, far from
the 0.5 that would change the rounding. For power-of-two sizes the NDC values are exact
dyadic rationals, and so is every step of the viewport transform.

With :data:`PASS_THROUGH_LIGHT`, ``shading="lit"`` and normals ``(0, 0, 1)``, the fragment
shader returns the interpolated vertex colour exactly (``n.l = 1``, ambient 0, diffuse 1).
"""

from __future__ import annotations

import numpy as np

from ..mesh import SimpleMeshData
from ..scene import Draw, DirectionalLight, Scene
from .reference import assert_matches_reference

F32 = np.float32

#: Fixed-point steps per pixel (8 sub-pixel bits, ``docs/PIPELINE.md`` step 5).
ONE = 256

#: A light under which ``lit`` shading of a ``(0, 0, 1)`` normal returns the vertex colour exactly.
PASS_THROUGH_LIGHT = DirectionalLight(direction=(0.0, 0.0, 1.0), diffuse=(1.0, 1.0, 1.0), ambient=(0.0, 0.0, 0.0))

__all__ = [
    "ONE", "PASS_THROUGH_LIGHT", "fixed_to_ndc", "pixels_to_ndc", "triangle_soup", "flat_scene",
    "pixel_centres_fixed", "assert_matches_reference",
]


def fixed_to_ndc(x_fix, y_fix, width: int, height: int) -> np.ndarray:
    """Image-orientation fixed-point coordinates -> ``(N, 2) float32`` NDC ``(x, y)``.

    ``x_fix = 256 x_img``, ``y_fix = 256 y_img`` with ``y_img`` measured down from the top edge.
    The pipeline snaps the result back to exactly ``(x_fix, y_fix)`` (see the module docstring).
    """
    x = np.asarray(x_fix, dtype=np.float64)
    y = np.asarray(y_fix, dtype=np.float64)
    ndc_x = x / (ONE / 2 * width) - 1.0
    ndc_y = 1.0 - y / (ONE / 2 * height)
    return np.stack([ndc_x, ndc_y], axis=-1).astype(F32)


def pixels_to_ndc(x_img, y_img, width: int, height: int) -> np.ndarray:
    """Image-orientation pixel coordinates (row 0 at the top) -> ``(N, 2) float32`` NDC."""
    return fixed_to_ndc(np.asarray(x_img, np.float64) * ONE, np.asarray(y_img, np.float64) * ONE, width, height)


def pixel_centres_fixed(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """``(H, W) int64`` fixed-point x and y of every pixel centre, image orientation."""
    j, i = np.mgrid[0:height, 0:width]
    return (i * ONE + ONE // 2).astype(np.int64), (j * ONE + ONE // 2).astype(np.int64)


def triangle_soup(positions, colors=None, normals=None) -> SimpleMeshData:
    """A soup from ``(3T, 2)`` or ``(3T, 3)`` positions (``z = 0`` when 2 columns are given).

    Colours default to white, normals to ``(0, 0, 1)``; either may be one row (broadcast).
    """
    p = np.asarray(positions, dtype=F32)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"triangle_soup: positions must be (N, 2) or (N, 3), got {p.shape}")
    if p.shape[1] == 2:
        p = np.concatenate([p, np.zeros((p.shape[0], 1), F32)], axis=1)
    n = p.shape[0]
    c = np.broadcast_to(np.asarray((1.0, 1.0, 1.0) if colors is None else colors, F32), (n, 3))
    nn = np.broadcast_to(np.asarray((0.0, 0.0, 1.0) if normals is None else normals, F32), (n, 3))
    return SimpleMeshData(p, np.array(c), np.array(nn))


def flat_scene(draws, width: int, height: int, **state) -> Scene:
    """A scene whose object coordinates are NDC: identity camera and projection.

    ``draws`` may hold :class:`~softraster.Draw` objects or meshes (drawn ``lit`` under
    :data:`PASS_THROUGH_LIGHT` unless ``light`` is given, so vertex colours pass through).
    ``state`` sets the other :class:`~softraster.Scene` fields (``depth_test``, ...).
    """
    if isinstance(draws, (Draw, SimpleMeshData)):
        draws = [draws]
    items = [d if isinstance(d, Draw) else Draw(d, shading="lit") for d in draws]
    state.setdefault("light", PASS_THROUGH_LIGHT)
    eye = np.eye(4, dtype=F32)
    return Scene(items, width=width, height=height, camera=eye, projection=eye, **state)
