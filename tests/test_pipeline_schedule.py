"""The NumPy reference's scheduling changes no bit: a soup draw cut into pieces
(``render.SOUP_PIECE``), set-up blocks (``setup.SETUP_BLOCK``) and the worker threads give
the same frame, every array, as the draw set up whole."""

from __future__ import annotations

import numpy as np
import pytest

from softraster import figures
from softraster.pipeline import render, setup
from softraster.scene import OrbitCamera


@pytest.mark.parametrize("camera", [None, OrbitCamera(phi=0.3, theta=0.2, radius=0.45)], ids=["fig3", "clipped"])
def test_pieces_and_blocks_give_the_frame_of_the_whole_draw(monkeypatch, camera):
    scene = figures.sized_figure("fig3-lit-front", width=160, height=90, mode="soup")
    if camera is not None:  # close enough that the near plane cuts triangles
        scene = scene.replace(camera=camera)
    monkeypatch.setattr(render, "SOUP_PIECE", 1 << 30)
    monkeypatch.setattr(setup, "SETUP_BLOCK", 1 << 30)
    whole = render.render_numpy(scene)
    monkeypatch.setattr(render, "SET_UP_THREADS", 2)  # (a one-draw scene is cut with two threads or more)
    monkeypatch.setattr(render, "SOUP_PIECE", 10_007)  # 18 pieces, the last one short
    monkeypatch.setattr(setup, "SETUP_BLOCK", 97)
    calls = []
    cut = render.render_numpy(scene, progress=lambda i, n: calls.append((i, n)))
    assert len(render.draw_pieces(scene, render.draw_offsets(scene))) == 18
    assert calls == [(1, 1)]  # progress counts draws, not pieces
    assert (whole.primitive >= 0).sum() > 1000
    for name in ("color", "linear", "depth", "primitive"):
        np.testing.assert_array_equal(getattr(cut, name), getattr(whole, name), err_msg=name)
