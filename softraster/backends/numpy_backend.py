"""The reference backend: the NumPy pipeline in ``softraster.pipeline``."""

from ..pipeline.render import render_numpy as render  # noqa: F401
