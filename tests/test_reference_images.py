"""The reference images are guarded: every figure re-renders to exactly the stored PNG.

If this fails after a deliberate change to a pixel rule, regenerate them with
``softraster refimages --write`` and say so in the commit message.
"""

import numpy as np
import pytest

from softraster.figures import FIGURES
from softraster.compare import load_image as read_png
from softraster.refimages import DEFAULT_DIR, render_view, view_path


@pytest.mark.parametrize("name", list(FIGURES))
def test_figure_matches_reference_image(name):
    stored = read_png(view_path(DEFAULT_DIR, name))
    fresh = render_view(name)
    assert fresh.shape == stored.shape == (720, 1280, 3)
    differing = int(np.any(fresh != stored, axis=2).sum())
    assert differing == 0, f"{name}: {differing} pixels differ from reference_images/{name}.png"


def test_figures_show_what_the_exercise_describes():
    """Coarse, independent facts about the pictures (the exercise's captions)."""
    top = read_png(view_path(DEFAULT_DIR, "fig1-top"))
    # figure 1: the top cap (normal +y) reads green: find pure-green pixels in the upper half
    green = (top[..., 1] > 200) & (top[..., 0] < 30) & (top[..., 2] < 30)
    assert green[:360].sum() > 1000
    # figure 2: from the top the top cap is lit, from the bottom the bottom cap is dark
    lit_top = read_png(view_path(DEFAULT_DIR, "fig2-top"))
    dark_bottom = read_png(view_path(DEFAULT_DIR, "fig2-bottom"))
    cap_top = lit_top[green]  # the same pixels are the top cap in both views (same camera)
    # flat cap, normal +y: (ambient + max(0, n.l) diffuse) * 0.4, worked out independently
    light = np.array([-1.0, 1.0, 0.5]) / 1.5
    linear = (0.05 + light[1] * np.array([0.9, 0.9, 0.6])) * 0.4
    srgb = np.round(255 * (1.055 * linear ** (1 / 2.4) - 0.055))
    assert np.abs(np.median(cap_top, axis=0) - srgb).max() <= 1
    clear = np.array([124, 124, 124])
    cylinder = np.any(dark_bottom != clear, axis=2)
    ys, xs = np.nonzero(cylinder)
    # the bottom cap is nearest the camera, at the bottom of the silhouette: dark (ambient only)
    low = dark_bottom[ys.max() - 5, xs[ys == ys.max()].mean().astype(int)]
    ambient_only = np.round(255 * (1.055 * (0.05 * 0.4) ** (1 / 2.4) - 0.055))  # n.l < 0: no diffuse
    assert np.abs(low.astype(int) - ambient_only).max() <= 1
