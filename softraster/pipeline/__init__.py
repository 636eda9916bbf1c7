"""The reference pipeline, one module per stage, in data-flow order:

``vertex`` (the seed's vertex shader) -> ``clip`` (near/far, guard band) -> ``setup``
(divide, viewport, 8-bit snap, facing, edge functions) -> ``raster`` (coverage with the
llvmpipe's tie rule, barycentrics, depth) -> ``depth`` (24-bit ``GL_LESS``) -> ``shade``
(perspective-correct varyings, the seed's fragment shaders) -> ``output`` (clamp, sRGB8).
``render`` runs them for a whole ``Scene``. Everything is vectorised over vertices,
triangles and fragments; the only Python loops run over draws and fixed-size chunks.
"""
