"""The project's two promises to a new user: the README's commands, and a wheel that carries its data."""

import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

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
    blocks = re.findall(r"```python\n(.*?)\n```", (ROOT / "README.md").read_text(), flags=re.S)
    block = next(b for b in blocks if "load_scene_file" in b)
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


# ---- the wheel, installed into a new environment, run from another folder -------------------

def _venv_with_the_wheel(tmp_path) -> Path:
    """A new virtual environment holding only the wheel of this checkout; its dependencies are
    this environment's (a ``.pth`` line names our site-packages, so nothing is downloaded, and
    the checkout itself is not on its path: the ``.pth`` files there are not run)."""
    import sysconfig

    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path / "dist"), str(ROOT)],
                   check=True, capture_output=True)
    wheel = next((tmp_path / "dist").glob("softraster-*.whl"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    python = venv / "bin" / "python"
    site = Path(subprocess.run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    ours = dict.fromkeys([sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]])
    (site / "zz_softraster_test_deps.pth").write_text("".join(f"{p}\n" for p in ours))
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)],
                   check=True, capture_output=True)
    return venv


@pytest.mark.slow
def test_a_wheel_installed_elsewhere_runs_every_documented_command(tmp_path):
    venv = _venv_with_the_wheel(tmp_path)
    work = tmp_path / "elsewhere"  # no checkout here: nothing but what the wheel carries
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}"

    def run(command: str, status: int = 0) -> str:
        done = subprocess.run(["bash", "-o", "pipefail", "-c", command], cwd=work, env=env, capture_output=True, text=True)
        assert done.returncode == status, f"{command}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
        assert "Traceback" not in done.stderr, f"{command}:\n{done.stderr}"
        return done.stdout + done.stderr

    where = run("python -c 'import softraster; print(softraster.__file__)'")
    assert where.startswith(str(venv)), where  # the wheel's copy, not the checkout
    assert run("softraster --version") == f"softraster {softraster.__version__}\n"
    refs, data = ROOT / "reference_images", ROOT / "data"
    # the README: render a sheet, and it is the README's own picture of it
    run("softraster render fig2 -o fig2.png")
    run(f"softraster compare fig2.png {refs / 'fig2-sheet.png'}")
    run(f"softraster compare fig2.png {refs / 'fig2-sheet.png'} --threshold 1 --deviation 1")
    # the figures, the Armadillo asset from the wheel, a scene file printed and rendered back
    run("softraster scenes && softraster scenes --names && softraster scenes --schema")
    run("softraster scenes --show fig3-lit-front > front.toml")
    run("softraster render front.toml -o file.png --width 320 --height 180")
    run("softraster render fig3-lit-front -o name.png --width 320 --height 180")
    run("softraster compare file.png name.png")
    run("softraster render fig2-top -o name.png --width 320 --height 180", status=3)  # exists: refused
    # the reference images: no default folder outside a checkout; a named one works
    assert "needs a folder here" in run("softraster refimages --check", status=2)
    run(f"softraster refimages --check {refs} fig2-top fig3-lit-back")
    run(f"python -m softraster.refimages --check {refs} fig1-top")
    run("softraster refimages --write mine fig1-top && softraster refimages --check mine fig1-top")
    # cross-check an image, twice in one folder (its own report folder is replaced)
    run("softraster render fig2-top -o top.png --width 320 --height 180")
    for _ in range(2):
        run("softraster crosscheck fig2-top --width 320 --height 180 --against top.png")
    assert (work / "crosscheck-fig2-top" / "index.html").is_file()
    # the converter: the README's recipe rebuilds the wheel's Armadillo byte for byte
    run(f"softraster convert {data / 'armadillo.ply'} Armadillo.comp3811bin --center --scale-to 2 --rotate-y 180 "
        "--normals area --color 0.8 0.8 0.8 --optimize --force")
    assert (work / "Armadillo.comp3811bin").read_bytes() == (ROOT / "assets" / "Armadillo.comp3811bin").read_bytes()
    run(f"softraster convert {data / 'bunny.ply'} bunny.comp3811bin --center --scale-to 2")
    run("softraster bench fig2-top --backend numpy --mode indexed --repeat 1 --width 32 --height 18 -o bench.md")
    assert run("softraster scenes | head -1; exit 0").count("\n") == 1  # a closed pipe: quiet (no traceback)
    # one pixel's history, and a small corpus rendered twice (the second run resumes)
    assert "pixel (80, 45) of 160x90" in run("softraster explain fig2-top 80 45 --width 160 --height 90")
    (work / "corpus.toml").write_text('[[sweep]]\nscenes = ["fig2-top"]\nsize = ["160x90"]\n')
    for _ in range(2):
        run("softraster batch corpus.toml -o corpus/ --backend numpy --workers 1")
    assert (work / "corpus" / "index.json").is_file()
    from softraster.cli import COMMANDS

    for name in COMMANDS:
        assert "exit status:" in run(f"softraster {name} --help"), name


def test_every_repository_path_the_readme_and_docs_name_exists():
    """`data/bunny.ply`, `docs/SCENES.md`, `softraster/tolerance.py`, ...: named, so there."""
    prefixes = "data|docs|scenes|assets|reference_images|benchmarks|tests|softraster"
    for doc in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        for path in re.findall(rf"`((?:{prefixes})/[\w./-]*)`", doc.read_text()):
            assert (ROOT / path).exists(), (doc.name, path)
