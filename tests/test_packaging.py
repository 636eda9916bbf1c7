"""The project's two promises to a new user: the README's commands, and a wheel that carries its data."""

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import softraster
from softraster.assets import asset

ROOT = Path(__file__).resolve().parents[1]


def _readme_commands():
    return re.findall(r"```sh\n(.*?)\n```", (ROOT / "README.md").read_text(), flags=re.S)


def test_ci_runs_the_readmes_test_command():
    commands = _readme_commands()
    test_command = next(c for c in commands if "pytest" in c)
    assert test_command in (ROOT / ".ci" / "run").read_text()


def test_readme_render_command_installs_and_renders():
    render_command = _readme_commands()[0]
    assert "pip install ." in render_command and "softraster render" in render_command


def test_the_wheel_carries_the_assets(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path), str(ROOT)],
                   check=True, capture_output=True)
    wheel = next(tmp_path.glob("softraster-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("softraster/assets/Armadillo.comp3811bin", "softraster/assets/shaders/default.vert",
                 "softraster/assets/shaders/default.frag", "softraster/assets/shaders/normals.frag"):
        assert name in names


def test_import_compiles_nothing_and_finds_the_assets():
    out = subprocess.run([sys.executable, "-c", "import sys, softraster; print('numba' in sys.modules, 'moderngl' in sys.modules)"],
                         check=True, capture_output=True, text=True).stdout.split()
    assert out == ["False", "False"]
    assert asset("Armadillo.comp3811bin").stat().st_size > 0
    assert softraster.__version__


def test_readme_python_example_runs():
    block = re.findall(r"```python\n(.*?)\n```", (ROOT / "README.md").read_text(), flags=re.S)[0]
    names = {}
    exec(block, names)
    frame = names["frame"]
    assert frame.color.shape == (720, 1280, 3) and frame.color.dtype.name == "uint8"
    assert frame.covered.any() and frame.depth[~frame.covered].min() == 1.0


def test_readme_second_python_example_runs_in_a_checkout_layout(tmp_path, monkeypatch):
    """The figures / scene files / PLY block, run where its relative paths exist (a copy of the
    checkout's scenes/ and data/ beside it) and where its PNG may be written."""
    block = re.findall(r"```python\n(.*?)\n```", (ROOT / "README.md").read_text(), flags=re.S)[1]
    for folder in ("scenes", "data"):
        (tmp_path / folder).symlink_to(ROOT / folder)
    monkeypatch.chdir(tmp_path)
    names = {}
    exec(block.replace('"numba")', '"numpy")'), names)  # same bits; spares the test a Numba compile
    assert (tmp_path / "armadillo.png").is_file() and len(names["roll"].draws) == 400
    assert names["bunny"].triangle_count == 69_451 and names["report"].dropped_vertices == 1_113


def test_the_repository_names_nothing_outside_it():
    """A fresh clone has every file its README, docs, tests and help texts name: no path into
    a sibling folder of the checkout anywhere, and every relative link of the docs resolves."""
    texts = [p for d in ("softraster", "tests", "docs", "scenes", "benchmarks", "data", ".ci")
             for p in (ROOT / d).rglob("*") if p.suffix in (".py", ".md", ".toml", "") and p.is_file()]
    texts.append(ROOT / "README.md")
    outside = ["../" + "shared", "shared" + "/data", "spec" + "/"]  # spelled apart: this file is scanned too
    for path in texts:
        text = path.read_text(errors="replace")
        assert not [s for s in outside if s in text], path
    for doc in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        for link in re.findall(r"\]\(([^)#:]+)\)", doc.read_text()):
            assert (doc.parent / link).exists(), (doc, link)
