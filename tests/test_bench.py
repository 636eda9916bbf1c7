"""``softraster.bench``'s pieces that decide what a run reports: the order of the frames, a
backend that fails, the ratios' wording. (Timings themselves are never asserted.)"""

from __future__ import annotations

import pytest

from softraster import bench as B


class FakeRunner:
    def __init__(self, name, calls, may_fail=False, fail_at=None):
        self.m = B.Measurement("s", "indexed", name, 1)
        self.calls, self.may_fail, self.fail_at = calls, may_fail, fail_at
        self.closed = False

    def _call(self, what):
        self.calls.append((self.m.backend, what))
        if what == self.fail_at:
            raise RuntimeError(f"{self.m.backend} broke\nsecond line")

    def warm_up(self):
        self._call("warm")

    def frame(self):
        self._call("frame")
        self.m.frames.append(1.0)

    def close(self):
        self.closed = True


def test_backends_take_turns_in_an_alternating_order():
    calls, logged = [], []
    runners = [FakeRunner("numba", calls), FakeRunner("gl", calls)]
    B.measure_interleaved(runners, 3, log=logged.append)
    assert calls == [("numba", "warm"), ("gl", "warm"), ("numba", "frame"), ("gl", "frame"), ("gl", "frame"),
                     ("numba", "frame"), ("numba", "frame"), ("gl", "frame")]
    assert logged == [1, 2, 3] and all(r.closed and len(r.m.frames) == 3 for r in runners)


def test_a_runner_that_may_fail_is_dropped_and_the_others_go_on():
    calls = []
    numba, gl = FakeRunner("numba", calls), FakeRunner("gl", calls, may_fail=True, fail_at="frame")
    B.measure_interleaved([numba, gl], 2)
    assert gl.m.error == "RuntimeError: gl broke" and gl.m.frames == []
    assert len(numba.m.frames) == 2 and numba.closed and gl.closed


def test_a_runner_that_may_not_fail_stops_the_run():
    calls = []
    numba, gl = FakeRunner("numba", calls, fail_at="warm"), FakeRunner("gl", calls)
    with pytest.raises(RuntimeError, match="numba broke"):
        B.measure_interleaved([numba, gl], 2)
    assert numba.closed and gl.closed


def test_ratios_are_said_the_way_round_that_is_at_least_one():
    assert B.faster("numpy", 2.7, "gl", 0.1) == "gl is 27.00x faster than numpy"
    assert B.faster("numba", 0.1, "gl", 0.25) == "numba is 2.50x faster than gl"
    assert B.faster("indexed", 1.0, "soup", 1.0) == "indexed is 1.00x faster than soup"


def test_ratio_lines_use_the_minimum_and_name_the_medians():
    numba, gl = B.Measurement("s", "indexed", "numba", 1), B.Measurement("s", "indexed", "gl", 1)
    numba.frames, gl.frames = [0.4, 0.1, 0.2], [0.3, 0.5, 0.6]
    (line,) = B.ratio_lines([numba, gl])
    assert line == "- s indexed: numba is 3.00x faster than gl (medians: numba is 2.50x faster than gl)"


@pytest.mark.gl
def test_a_gl_frame_is_timed_to_the_image_in_memory(gl_ctx):
    from types import SimpleNamespace

    from softraster.backends import gl_backend
    from softraster.figures import figure_scene

    scene = figure_scene("fig2-default", width=40, height=30)
    m = B.Measurement("fig2-default", "indexed", "gl", 512)
    runner = B.GLRunner(SimpleNamespace(ctx=gl_ctx, timing="wall"), scene, m)
    B.measure_interleaved([runner], 2)
    assert len(m.frames) == 2 and m.first_call > 0 and "readback" in m.note
    assert (runner.loop.image == gl_backend.render(scene, ctx=gl_ctx).color).all()
