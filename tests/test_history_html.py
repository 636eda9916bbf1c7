"""The report's pixel-history section without a browser (``tests/test_report_browser.py``
clicks it in one): which pixels it holds, and that the data in the page is the history."""

from __future__ import annotations

import json
import re

import numpy as np

import softraster as sr
from softraster.crosscheck import CLASSES, crosscheck, write_report
from softraster.figures import figure_scene
from softraster.history_html import chosen_pixels, history_section


def test_chosen_pixels_unexplained_first_then_edge_depth_interpolation_rounding_row_by_row():
    c = {name: CLASSES.index(name) for name in CLASSES}
    classes = np.array([[c["rounding"], c["unexplained"], c["equal"]],
                        [c["edge"], c["interpolation"], c["unexplained"]],
                        [c["depth"], c["equal"], c["edge"]]], np.uint8)
    assert chosen_pixels(classes) == [(1, 0), (2, 1), (0, 1), (2, 2), (0, 2), (1, 1), (0, 0)]
    assert chosen_pixels(classes, cap=3) == [(1, 0), (2, 1), (0, 1)]


def test_the_page_holds_each_chosen_pixels_history(tmp_path):
    scene = figure_scene("fig2-top", width=96, height=54)
    other = sr.render(scene).color.copy()
    other[27, 40:44] = (255, 0, 255)
    result = crosscheck(scene, other, "mine.png", scene_name="fig2-top")
    page = write_report(result, tmp_path / "r").read_text()
    payload = re.search(r"<script type=application/json id=history-data>(.*?)</script>", page, re.S).group(1)
    data = json.loads(payload)
    assert data["command"] == "softraster explain fig2-top X Y --width 96 --height 54 --against other.png"
    pixels = chosen_pixels(result.classes)
    assert list(data["pixels"]) == [f"{x},{y}" for x, y in pixels] and data["held"] == len(pixels)
    for x, y in pixels[:5]:
        want = sr.explain(scene, x, y, against=other, against_name="other.png")
        assert data["pixels"][f"{x},{y}"] == {"class": CLASSES[result.classes[y, x]], "text": want.format_text()}


def test_a_result_without_its_scene_has_no_history_section():
    scene = figure_scene("fig2-top", width=48, height=27)
    result = crosscheck(scene, sr.render(scene).color)
    result.scene = None
    assert history_section(result) == ""
