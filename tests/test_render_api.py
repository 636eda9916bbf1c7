"""The Python API's promises around ``render``: options are checked, ``Frame.save``, and a
frame that does not know its primitives says so instead of claiming nothing was covered."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_array_equal

import softraster as sr
from softraster.compare import load_image
from softraster.figures import figure_scene
from softraster.frame import Frame, NoPrimitiveIdsError


@pytest.fixture(scope="module")
def scene():
    return figure_scene("fig2-bottom", width=64, height=36)


@pytest.mark.parametrize("backend, takes", [("numpy", "timer, variant"), ("numba", "timer")])
def test_an_unknown_option_is_a_type_error_naming_it(scene, backend, takes):
    # the documented options of each backend (render's docstring): variants are NumPy's only
    with pytest.raises(TypeError, match=rf"^render: backend '{backend}' has no option 'primitve_ids'; it takes {takes}$"):
        sr.render(scene, backend, primitve_ids=True)
    with pytest.raises(TypeError, match=r"has no option 'timr' \(did you mean 'timer'\?\)"):
        sr.render(scene, backend, timr=None)


def test_the_gl_backends_options_are_named_with_a_hint():
    from softraster.backends import gl_backend
    from softraster.render import backend_options

    assert backend_options(gl_backend.render) == ["ctx", "float_target", "primitive_ids", "gl_meshes"]
    with pytest.raises(TypeError, match=r"has no option 'primitve_ids' \(did you mean 'primitive_ids'\?\); "
                                        r"it takes ctx, float_target, primitive_ids, gl_meshes"):
        sr.render(sr.Scene([]), "gl", primitve_ids=True)  # refused before any context is made


def test_frame_save_writes_the_colour_and_refuses_to_replace(tmp_path, scene):
    frame = sr.render(scene)
    path = frame.save(tmp_path / "f.png")
    assert path == tmp_path / "f.png"
    assert_array_equal(load_image(path), frame.color)
    with pytest.raises(FileExistsError):
        frame.save(path)
    sr.render(figure_scene("fig2-top", width=64, height=36)).save(path, overwrite=True)
    assert not np.array_equal(load_image(path), frame.color)


def test_a_frame_without_primitive_ids_says_so():
    h, w = 2, 3
    frame = Frame(np.zeros((h, w, 3), np.uint8), np.zeros((h, w, 3), np.float32), np.ones((h, w), np.float32),
                  None, np.zeros(1, np.int64), renderer="some GL")
    for ask in (lambda: frame.covered, frame.draw_index, frame.triangle_index):
        with pytest.raises(NoPrimitiveIdsError, match=r"^this frame \(some GL\) does not say which triangle"):
            ask()


@pytest.mark.gl
def test_gl_frames_fill_primitive_when_asked_and_equal_the_reference(gl_ctx, scene):
    ref = sr.render(scene)
    gl = sr.render(scene, "gl", ctx=gl_ctx, primitive_ids=True)
    assert_array_equal(gl.covered, ref.covered)
    assert sr.render(scene, "gl", ctx=gl_ctx).primitive is None


# ---- angles: radians, and a hint where a value reads as degrees ------------------------------

def test_an_orbit_angle_beyond_a_full_turn_warns_degrees_vs_radians():
    from softraster.scene import AngleWarning

    with pytest.warns(AngleWarning, match=r"^OrbitCamera: phi = 30 is in radians, and 30 rad is 1,718\.9 degrees, "
                                          r"more than a full turn; for 30 degrees pass np\.radians\(30\) = 0\.523599$"):
        sr.OrbitCamera(phi=30)
    with pytest.warns(AngleWarning, match="theta = -7"):
        sr.OrbitCamera(theta=-7)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sr.OrbitCamera(2 * np.pi, -2 * np.pi)  # a full turn is still plausible


def test_a_scene_file_angle_beyond_a_full_turn_is_an_error_saying_degrees(tmp_path):
    from softraster.errors import SceneError
    from softraster.scenefile import parse_scene

    with pytest.raises(SceneError) as info:
        parse_scene("[camera]\nradius = 5\ntheta = 45\n", name="s.toml")
    assert str(info.value) == ("s.toml:3: [camera]: theta = 45 is in radians, and 45 rad is 2,578.3 degrees, more than "
                               "a full turn; for 45 degrees write theta_degrees = 45")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # degrees are as written, whatever their size
        assert parse_scene("[camera]\nphi_degrees = 720\n").camera.phi == pytest.approx(4 * np.pi)


def test_a_deferred_frame_array_is_made_once_when_first_read():
    import dataclasses

    from softraster.frame import Deferred

    made = []
    depth = np.ones((2, 3), np.float32)
    frame = Frame(color=np.zeros((2, 3, 3), np.uint8), linear=np.zeros((2, 3, 3), np.float32),
                  depth=Deferred(lambda: made.append("depth") or depth), primitive=Deferred(lambda: None),
                  draw_offsets=np.zeros(1, np.int64))
    assert made == []
    assert frame.depth is depth and frame.depth is depth and made == ["depth"]
    with pytest.raises(NoPrimitiveIdsError):  # a deferred None is None
        frame.covered
    assert [f.name for f in dataclasses.fields(Frame)][:5] == ["color", "linear", "depth", "primitive", "draw_offsets"]


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_a_frame_pickles_with_the_arrays_it_makes_when_read(scene, backend):
    """Both backends hand ``linear`` and ``depth`` over as ``Deferred``; a pickled frame (a
    batch's worker process sends it back) carries them made, equal to the original's."""
    import pickle

    frame = sr.render(scene, backend)
    back = pickle.loads(pickle.dumps(frame))
    for name in ("color", "linear", "depth", "primitive"):
        assert_array_equal(getattr(back, name), getattr(frame, name), err_msg=name)
    assert back.draw_offsets.tolist() == frame.draw_offsets.tolist() and back.renderer == frame.renderer
