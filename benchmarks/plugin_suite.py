"""Time a pytest suite of the figures through the plugin: generating its stored references, then warm runs.

    python benchmarks/plugin_suite.py [--dir out/plugin-suite] [--repeat 3] [--with-roll] [--warm-only]

Writes, in DIR, one PNG per figure view as OpenGL renders it here (the GPU under test; the
NumPy reference where no OpenGL context can be had) and a test file with one
``softraster_check`` per view, at 1280 x 720. Then runs pytest on it in a fresh process once
with ``--softraster-generate`` (renders every reference and its bounds, stores them) and
``--repeat`` times without (loads them). Prints the wall and CPU time of each pytest process
and the time spent in the tests themselves; asserts nothing. fig4-roll is left out unless asked for:
its bounds take about two minutes to generate.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

TEST_FILE = '''import pytest
from pathlib import Path

IMAGES = Path(__file__).parent / "images"
VIEWS = {views!r}


@pytest.mark.parametrize("view", VIEWS)
def test_figure(softraster_check, view):
    softraster_check(IMAGES / (view + ".png"), view)
'''


def write_suite(folder: Path, views: list[str]) -> str:
    """The images under test and the test file; returns who rendered the images."""
    import softraster as sr
    from softraster.errors import GLUnavailableError
    from softraster.figures import figure_scene
    from softraster.images import save_png

    try:
        from softraster.gl_context import create_context

        ctx, backend = create_context(), "gl"
    except (GLUnavailableError, ImportError):
        ctx, backend = None, "numpy"
    (folder / "images").mkdir(parents=True, exist_ok=True)
    renderer = ""
    for view in views:
        frame = sr.render(figure_scene(view), backend, **({"ctx": ctx} if ctx else {}))
        renderer = frame.renderer
        save_png(folder / "images" / f"{view}.png", frame.color, overwrite=True)
    (folder / "test_figures.py").write_text(TEST_FILE.format(views=views))
    (folder / "pytest.ini").write_text("[pytest]\n")  # its own rootdir: results in DIR/.softraster-results
    return renderer


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_pytest(folder: Path, *args: str) -> tuple[float, float, float, str]:
    """``(wall seconds, CPU seconds, seconds in the tests, the softraster summary line)``: the CPU time
    (user + system of the pytest process) is what the run costs on a machine that others share; the
    tests' time (pytest's ``--durations``, the call phase of every test) is the checks' own."""
    t, cpu = time.perf_counter(), _children_cpu()
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=0", "-vv",
                          "test_figures.py", *args],
                         cwd=folder, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t, _children_cpu() - cpu
    if out.returncode != 0:
        sys.exit(f"pytest failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    tests = sum(float(t) for t in re.findall(r"^([\d.]+)s call +\S*test_figures.py::", out.stdout, flags=re.M))
    line = next((ln for ln in out.stdout.splitlines() if "image check" in ln), "")
    return wall, cpu, tests, line


def main() -> None:
    from softraster.figures import FIGURES

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dir", type=Path, default=Path("out/plugin-suite"), help="where to build the suite (default out/plugin-suite)")
    parser.add_argument("--repeat", type=int, default=3, help="warm runs (default 3)")
    parser.add_argument("--with-roll", action="store_true", help="include fig4-roll (about two minutes to generate)")
    parser.add_argument("--warm-only", action="store_true", help="reuse the suite and stored references of an earlier run in DIR")
    args = parser.parse_args()
    views = [v for v in FIGURES if args.with_roll or v != "fig4-roll"]
    if args.warm_only:
        renderer = "an earlier run"
    else:
        renderer = write_suite(args.dir, views)
    print(f"{len(views)} views at 1280x720, images by {renderer}, suite in {args.dir}")
    print("| run | pytest process, wall s | its CPU s (user + system) | in the tests s | checks |")
    print("|---|---|---|---|---|")
    if not args.warm_only:
        wall, cpu, tests, line = run_pytest(args.dir, "--softraster-generate")
        print(f"| generate | {wall:.2f} | {cpu:.2f} | {tests:.2f} | {line} |")
    for k in range(args.repeat):
        wall, cpu, tests, line = run_pytest(args.dir)
        print(f"| warm {k + 1} | {wall:.2f} | {cpu:.2f} | {tests:.2f} | {line} |")
    print(f"load average after the runs: {', '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
