"""``softraster.digest.scene_sha256``: the same for equal inputs, in any process; different for any change."""

import subprocess
import sys

import numpy as np
import pytest

import softraster as sr
from softraster import vmlib
from softraster.figures import figure_scene
from softraster.digest import scene_sha256 as scene_hash

SMALL = dict(width=160, height=90)


def _mesh_copy(m, **change):
    fields = dict(positions=m.positions.copy(), colors=m.colors.copy(), normals=m.normals.copy(),
                  indices=None if m.indices is None else m.indices.copy())
    fields.update(change)
    return sr.SimpleMeshData(**fields)


def test_equal_inputs_hash_alike_whatever_their_objects():
    a = figure_scene("fig2-top", **SMALL)
    d = a.draws[0]
    copy = sr.Scene([sr.Draw(_mesh_copy(d.mesh), d.model2world.copy(), d.shading)],
                    camera=sr.OrbitCamera(a.camera.phi, a.camera.theta, a.camera.radius), **SMALL)
    assert scene_hash(copy) == scene_hash(a)
    memo = {}
    assert scene_hash(copy, memo) == scene_hash(a, memo) == scene_hash(a)  # the memo only saves work


def test_the_hash_is_stable_across_processes():
    code = "from softraster.figures import figure_scene; from softraster.digest import scene_sha256 as scene_hash; " \
           "print(scene_hash(figure_scene('fig3-lit-front', width=160, height=90)))"
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.strip()
    assert out == scene_hash(figure_scene("fig3-lit-front", **SMALL))


def _changes(base):
    d = base.draws[0]
    m = d.mesh
    bumped = m.positions.copy()
    bumped[5, 1] = np.nextafter(bumped[5, 1], np.float32(1))  # one ulp of one coordinate
    colors = m.colors.copy()
    colors[0, 0] = 0.5
    return {
        "a position": base.replace(draws=[sr.Draw(_mesh_copy(m, positions=bumped), d.model2world, d.shading)]),
        "a colour": base.replace(draws=[sr.Draw(_mesh_copy(m, colors=colors), d.model2world, d.shading)]),
        "soup instead of indexed": base.replace(draws=[sr.Draw(sr.to_soup(m), d.model2world, d.shading)]),
        "the shading": base.replace(draws=[sr.Draw(m, d.model2world, "normals")]),
        "the transform": base.replace(draws=[sr.Draw(m, vmlib.make_translation((0, 0, 1e-3)) @ d.model2world)]),
        "a second draw": base.replace(draws=[d, d]),
        "no renormalize": base.replace(draws=[sr.Draw(m, d.model2world, d.shading, renormalize=False)]),
        "an output gamma": base.replace(draws=[sr.Draw(m, d.model2world, d.shading, output_gamma=2.2)]),
        "the normal matrix": base.replace(draws=[sr.Draw(m, d.model2world, d.shading,
                                                         normal_matrix_override=np.eye(3, dtype=np.float32))]),
        "the camera": base.replace(camera=sr.OrbitCamera(0.0, 1.0, 20.0)),
        "the projection": base.replace(projection=vmlib.make_perspective_projection(1.0, 16 / 9, 0.1, 100)),
        "the size": base.replace(width=161),
        "the light": base.replace(light=sr.DirectionalLight((-1, 1, 0.5), (0.9, 0.9, 0.6), (0.06, 0.05, 0.05))),
        "the clear colour": base.replace(clear_color=(0.2, 0.2, 0.21)),
        "the depth test": base.replace(depth_test=False),
        "culling": base.replace(cull_back_faces=False),
        "sRGB": base.replace(srgb=False),
    }


@pytest.mark.parametrize("what", list(_changes(figure_scene("fig2-top", **SMALL))))
def test_any_change_changes_the_hash(what):
    base = figure_scene("fig2-top", **SMALL)
    assert scene_hash(_changes(base)[what]) != scene_hash(base)


def test_draw_order_counts():
    base = figure_scene("fig2-top", **SMALL)
    d = base.draws[0]
    other = sr.Draw(d.mesh, vmlib.make_translation((1, 0, 0)), "normals")
    assert scene_hash(base.replace(draws=[d, other])) != scene_hash(base.replace(draws=[other, d]))
