"""The cross-check report in a real browser: headless Chromium, clicked like a user clicks.

Skipped where no Chromium is installed, a failure under ``SOFTRASTER_REQUIRE_BROWSER=1``
(CI; see ``tests/conftest.py``).
"""

from __future__ import annotations

import shlex

import numpy as np
import pytest

import softraster as sr
from softraster.cli import main
from softraster.crosscheck import UNEXPLAINED, crosscheck, write_report
from softraster.explain import explain_pixels
from softraster.figures import figure_scene

pytestmark = pytest.mark.browser

SCENE = "fig3-lit-three-quarter"
W, H = 160, 90


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A report on an image with a planted error: a 3 x 2 patch of magenta on the Armadillo."""
    scene = figure_scene(SCENE, width=W, height=H)
    other = sr.render(scene).color.copy()
    other[40:42, 70:73] = (255, 0, 255)
    result = crosscheck(scene, other, other_name="planted.png", scene_name=SCENE)
    folder = tmp_path_factory.mktemp("report")
    write_report(result, folder)
    return scene, result, folder


def _history(scene, result, x, y) -> str:
    return explain_pixels(scene, [(x, y)], against=result.other, against_name="other.png",
                          tolerance=result.tolerance)[0].format_text()


def _click_pixel(browser, x: int, y: int, scale: float) -> str:
    """Show the class map ``scale`` (>= 3) times its size, click pixel ``(x, y)``, read the panel.

    Chromium reports whole CSS pixels as the mouse position, and the image may sit at a
    fractional offset: clicking a pixel's centre is then exact to within a pixel's width
    only from a scale of about 3 up (as a user clicks a magnified map)."""
    browser.evaluate("(() => { const m = document.querySelector(\"img[src='classes.png']\"); "
                     f"m.style.maxWidth = 'none'; m.style.width = '{W * scale}px'; }})()")
    # scroll the pixel near the top of the window, clear of the history panel at the bottom
    box = browser.evaluate("(() => { const m = document.querySelector(\"img[src='classes.png']\"); "
                           f"window.scrollBy(0, m.getBoundingClientRect().top + {(y + 0.5) * scale} - 40); "
                           "const r = m.getBoundingClientRect(); "
                           "return [r.left + m.clientLeft, r.top + m.clientTop]; })()")
    browser.click(box[0] + (x + 0.5) * scale, box[1] + (y + 0.5) * scale)
    return browser.evaluate("document.getElementById('pixel-history').textContent")


def test_the_page_shows_the_first_unexplained_pixels(browser, report):
    scene, result, folder = report
    browser.open(folder / "index.html")
    ys, xs = np.nonzero(result.classes == UNEXPLAINED)
    assert len(xs) == 6  # the planted patch, every pixel of it
    shown = browser.evaluate("Array.from(document.querySelectorAll('h3 ~ pre.history')).map(e => e.textContent)")
    assert shown == [_history(scene, result, int(x), int(y)) for y, x in list(zip(ys, xs))[:3]]
    assert "NOT admissible (unexplained)" in shown[0]


@pytest.mark.parametrize("scale", [3, 5.5])
def test_clicking_a_pixel_of_the_class_map_shows_its_history(browser, report, scale):
    scene, result, folder = report
    browser.open(folder / "index.html")
    assert _click_pixel(browser, 71, 41, scale) == _history(scene, result, 71, 41)
    assert browser.evaluate("location.hash") == "#71,41"


@pytest.mark.parametrize("x, y", [(20, 10), (159, 89)])
def test_a_pixel_without_a_history_names_the_command_that_gives_it(browser, report, monkeypatch, capsys, x, y):
    scene, result, folder = report
    browser.open(folder / "index.html")
    text = _click_pixel(browser, x, y, 4)
    assert text.startswith(f"pixel ({x}, {y}): this page holds no history for it")
    command = text.splitlines()[-1].strip()
    assert command == f"softraster explain {SCENE} {x} {y} --width {W} --height {H} --against other.png"
    monkeypatch.chdir(folder)  # the command names the report's own other.png
    assert main(shlex.split(command)[1:]) == 0
    assert capsys.readouterr().out.strip() == _history(scene, result, x, y)


def test_a_link_to_a_pixel_opens_its_history(browser, report):
    scene, result, folder = report
    browser.open(folder / "index.html", fragment="72,40")
    assert browser.evaluate("document.getElementById('pixel-history').textContent") == _history(scene, result, 72, 40)
