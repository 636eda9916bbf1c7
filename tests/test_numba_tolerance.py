"""The Numba backend's bounds are the NumPy definition's, bit for bit.

Every test computes :func:`softraster.tolerance.compute_tolerance` and the Numba backend's
``tolerance`` of one scene and asserts ``lower``, ``upper`` and ``reason`` equal: the figures
at small sizes (figure 4 on a subset of its draws: the definition takes minutes for all 400),
several sub-pixel precisions, every GL state, triangles clipped at the near plane and
beyond the viewport, and Hypothesis-made scenes; and a cross-check computed with either
backend gives the same verdict.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from test_numba_backend import scenes as clipping_scenes  # (near plane, guard band, non-finite corners)

import softraster as sr
from softraster.backends import numba_backend
from softraster.crosscheck import crosscheck
from softraster.figures import figure_scene
from softraster.testing import strategies
from softraster.tolerance import compute_tolerance

SMALL = dict(width=160, height=90)


def assert_same_bounds(scene, subpixel_bits=8):
    expected = compute_tolerance(scene, subpixel_bits)
    actual = numba_backend.tolerance(scene, subpixel_bits)
    for name in ("lower", "upper", "reason"):
        want, got = getattr(expected, name), getattr(actual, name)
        assert got.dtype == want.dtype and got.shape == want.shape, name
        np.testing.assert_array_equal(got, want, err_msg=name)
    assert actual.subpixel_bits == expected.subpixel_bits == subpixel_bits
    return expected


@pytest.mark.parametrize("name", ["fig1-top", "fig2-default", "fig2-top", "fig2-bottom", "fig3-lit-front",
                                  "fig3-lit-three-quarter", "fig3-normals-back"])
def test_figures(name):
    tol = assert_same_bounds(figure_scene(name, **SMALL))
    assert tol.reason.any() and tol.loose().any()  # (the scenes exercise the margins)


@pytest.mark.parametrize("bits", [4, 6])
@pytest.mark.parametrize("name", ["fig2-top", "fig3-normals-three-quarter"])
def test_other_subpixel_precisions(name, bits):
    assert_same_bounds(figure_scene(name, **SMALL), bits)


def test_the_roll_on_a_subset_of_its_draws():
    """Tiny triangles (most hold no centre even with the margin) and many draws."""
    scene = figure_scene("fig4-roll", width=192, height=108)
    assert_same_bounds(scene.replace(draws=scene.draws[5::20]))


@pytest.mark.parametrize("state", [dict(depth_test=False), dict(cull_back_faces=False), dict(srgb=False),
                                   dict(depth_test=False, cull_back_faces=False, srgb=False)])
def test_gl_states(state):
    assert_same_bounds(figure_scene("fig2-default", **SMALL).replace(**state))
    assert_same_bounds(figure_scene("fig3-lit-back", **SMALL).replace(**state), 6)


def test_triangles_clipped_at_the_near_plane_and_beyond_the_viewport():
    """A floor reaching behind the camera (clipped at the near plane, corners far outside
    the viewport: the wider clipping margin), overlapping a cylinder seen close up."""
    corners = np.float32([[-5, -0.5, -5], [5, -0.5, -5], [5, -0.5, 5], [-5, -0.5, 5]])
    normals = np.float32([[0, 1, 0], [0.6, 0.8, 0], [0, 0.8, 0.6], [0, 1, 0]])
    floor = sr.SimpleMeshData(corners, np.float32([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]]), normals,
                              np.uint32([0, 2, 1, 0, 3, 2]))
    cylinder = figure_scene("fig2-default", **SMALL).draws[0]
    for cull in (True, False):
        scene = sr.Scene([sr.Draw(floor), cylinder], width=96, height=64, camera=sr.OrbitCamera(0.0, 0.1, 3.0),
                         cull_back_faces=cull)
        assert_same_bounds(scene)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(clipping_scenes())
def test_random_scenes_through_the_near_plane_and_the_guard_band(scene):
    assert_same_bounds(scene)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(strategies.scenes())
def test_random_scenes(scene):
    assert_same_bounds(scene, 4)


def test_crosscheck_with_either_backend_gives_the_same_result():
    scene = figure_scene("fig3-lit-three-quarter", **SMALL)
    other = sr.render(scene).color.copy()
    other[40:50, 70:90] = (other[40:50, 70:90].astype(np.int16) + 2).clip(0, 255).astype(np.uint8)
    by_numpy = crosscheck(scene, other, backend="numpy")
    by_numba = crosscheck(scene, other, backend="numba")
    assert by_numba.reference.renderer == "softraster numba" and by_numpy.reference.renderer == "softraster numpy"
    np.testing.assert_array_equal(by_numba.reference.color, by_numpy.reference.color)
    np.testing.assert_array_equal(by_numba.classes, by_numpy.classes)
    assert by_numba.counts == by_numpy.counts and by_numba.unexplained > 0
    with pytest.raises(ValueError, match="backend must be one of numba, numpy"):
        crosscheck(scene, other, backend="gl")


def test_render_with_tolerance_uses_the_backends_bounds(monkeypatch):
    scene = figure_scene("fig2-bottom", **SMALL)
    calls = []
    real = numba_backend.tolerance
    monkeypatch.setattr(numba_backend, "tolerance", lambda *a: calls.append(a) or real(*a))
    frame = sr.render(scene, "numba", tolerance=6)
    assert len(calls) == 1 and frame.tolerance.subpixel_bits == 6
    np.testing.assert_array_equal(frame.tolerance.lower, sr.render(scene, "numpy", tolerance=6).tolerance.lower)


def test_a_mistaken_programs_shaders_are_shaded_by_the_definition():
    """``softraster diagnose`` re-checks scenes whose shaders are not the seed's (normals not
    renormalised, a gamma on the output): their candidates take the NumPy shading, the same bits."""
    from dataclasses import replace

    scene = figure_scene("fig3-lit-front", **SMALL)
    for change in (dict(renormalize=False), dict(output_gamma=2.2)):
        mistaken = scene.replace(draws=[replace(d, **change) for d in scene.draws])
        assert not any(d.seed_shader for d in mistaken.draws)
        assert_same_bounds(mistaken)
