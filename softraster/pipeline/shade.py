"""Stage 6: perspective-correct varyings and the seed's fragment shaders (float32).

``f = (b0 f0/w0 + b1 f1/w1 + b2 f2/w2) / (b0/w0 + b1/w1 + b2/w2)`` with the screen-space
weights ``b``; then ``default.frag``::

    vec3 normal = normalize(v2fNormal);
    float nDotL = max(0.0, dot(normal, uLightDir));
    oColor = (uSceneAmbient + nDotL * uLightDiffuse) * v2fColor;

or the debug shader ``oColor = normalize(v2fNormal)``.
"""

from __future__ import annotations

import numpy as np

from .vertex import normalize_rows

F32 = np.float32


def perspective_weights(bary: np.ndarray, inv_w: np.ndarray, dtype=F32) -> np.ndarray:
    """``(F, 3)`` screen weights (any float), ``(F, 3) float32`` corner ``1/w`` ->
    ``(F, 3) float32`` perspective-correct weights (summing to 1).

    ``dtype=np.float64``: an implementation that computes with more precision (or fuses
    multiply-adds) than float32; feed :func:`interpolate` and the shaders float64 values
    too and they stay in float64 until the output stage's clamp rounds them.
    """
    q = bary.astype(dtype) * inv_w
    total = (q[:, 0] + q[:, 1]) + q[:, 2]
    return q / total[:, None]


def interpolate(weights: np.ndarray, corner_values: np.ndarray) -> np.ndarray:
    """``(F, 3) float32`` weights, ``(F, 3, K) float32`` corner values -> ``(F, K) float32``."""
    p = weights[:, :, None]
    return (p[:, 0] * corner_values[:, 0] + p[:, 1] * corner_values[:, 1]) + p[:, 2] * corner_values[:, 2]


def shade_lit(color: np.ndarray, normal: np.ndarray, light, renormalize: bool = True) -> np.ndarray:
    """``default.frag``: ``(F, 3) float32`` v2fColor and v2fNormal -> ``(F, 3) float32`` oColor.

    ``renormalize=False`` uses ``v2fNormal`` as interpolated (a program's mistake)."""
    n = normalize_rows(normal) if renormalize else normal
    ld = light.direction
    n_dot_l = np.maximum(F32(0.0), (n[:, 0] * ld[0] + n[:, 1] * ld[1]) + n[:, 2] * ld[2])
    return (light.ambient + n_dot_l[:, None] * light.diffuse) * color


def gamma_encode(color: np.ndarray, gamma: float) -> np.ndarray:
    """``pow(oColor, vec3(1 / gamma))`` at a fragment shader's end, ``(F, 3) float32`` (a mistake
    on an sRGB framebuffer, which encodes again); negative values (undefined in GLSL) give 0."""
    with np.errstate(invalid="ignore"):
        return np.power(np.maximum(color, F32(0.0)), F32(1.0 / gamma))


def shade_normals(normal: np.ndarray, renormalize: bool = True) -> np.ndarray:
    """The debug shader: ``oColor = normalize(v2fNormal)``, ``(F, 3) float32`` (``renormalize=False``:
    ``oColor = v2fNormal``)."""
    return normalize_rows(normal) if renormalize else normal
