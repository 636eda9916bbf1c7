"""``softraster render SCENE -o OUT.png``: render a named figure, a figure sheet or a scene file."""

from __future__ import annotations

import argparse
import difflib
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..backends import BACKENDS
from ..figures import FIGURES, MODES, SHEETS, sized_figure
from ..scene import SHADINGS, Draw, Scene
from ..wording import plural
from ._args import side
from ._output import RULE_FILES, check_new_files, exit_status_help


HELP = "render a figure (fig2-top), a figure sheet (fig3) or a TOML scene file to PNG"

DESCRIPTION = f"""\
Render SCENE and write the framebuffer (sRGB, 8 bits per channel) as a PNG.

SCENE is one of:
  a figure view    fig1-top, fig2-default, fig3-lit-front, fig4-roll, ...
                   ('softraster scenes' lists them all with what they show)
  a figure sheet   fig1, fig2, fig3 or fig4: renders every view of that figure and
                   writes them as one contact sheet, laid out as the exercise's figure,
                   each view under its name
  a scene file     a .toml file ('softraster scenes --schema' shows how to write one,
                   scenes/ has examples); mesh paths in it are relative to its folder

Figures use the exercise's program setup (1280 x 720, 60 degree perspective, planes
0.1 and 100, the seed's light, depth test, back-face culling, sRGB). --width and
--height change the size (the aspect ratio of the projection follows).

--depth D.npy writes the window-depth buffer, (H, W) float32 (1.0 where cleared), and
beside it D.png, a picture of it: near is bright, normalised over the covered pixels,
uncovered pixels black. --linear L.npy writes the linear colour before encoding,
(H, W, 3) float32. Both need a single view, not a sheet.

{RULE_FILES}
They are written only once the render has succeeded; so a second run with the same -o
stops with exit 3 unless --force is given.

Prints one line: scene, size, draws, triangles, covered pixels, render time, backend.

examples:
  softraster render fig2-top -o fig2-top.png
  softraster render fig3 -o fig3.png --width 640 --height 360
  softraster render fig4-roll -o roll.png --mode soup --backend numba
  softraster render scenes/cylinder-and-armadillo.toml -o out.png --shading normals
  softraster render fig3-lit-front -o a.png --depth a-depth.npy --linear a-linear.npy

{exit_status_help(
    ok="rendered and written",
    bad_input="unknown scene, invalid scene file, an unwritable output, a backend that is not available",
    exists="an output file exists and --force was not given",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", metavar="SCENE", help="figure view, figure sheet (fig1..fig4) or scene.toml")
    parser.add_argument("-o", "--output", metavar="OUT.png", type=Path, required=True, help="the PNG to write")
    add_scene_options(parser)
    parser.add_argument("--backend", choices=list(BACKENDS), default="numpy",
                        help="numpy: the reference (default); numba: the same pipeline compiled, bit-identical; "
                        "gl: a real OpenGL 4.3 context running the seed's shaders")  # fmt: skip
    parser.add_argument("--depth", metavar="D.npy", type=Path, help="also write the depth buffer as .npy, and D.png to look at")
    parser.add_argument("--linear", metavar="L.npy", type=Path, help="also write the linear colour as .npy, (H, W, 3) float32")
    parser.add_argument("--force", "-f", action="store_true", help="replace output files that exist")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="show a progress bar on stderr (default: when stderr is a terminal and the scene has several draws)")  # fmt: skip


# ---- what to render ----------------------------------------------------------------------


@dataclass
class Job:
    """What SCENE names: one or more views (a sheet has several), and how to lay them out."""

    label: str
    views: list  # [(name, Scene)]
    rows: int = 1


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """The options :func:`resolve_scene` reads beside SCENE: --width, --height, --shading, --mode."""
    parser.add_argument("--width", type=side, metavar="W", help="image width in pixels (default: the scene's, 1280 for figures)")
    parser.add_argument("--height", type=side, metavar="H", help="image height in pixels (default: the scene's, 720 for figures)")
    parser.add_argument("--shading", choices=SHADINGS, help="draw every object lit or with normals as colours (default: as the scene says)")
    parser.add_argument("--mode", choices=MODES,
                        help="draw meshes indexed (glDrawElements) or as the course loader's triangle soup "
                        "(glDrawArrays); same image. Default: indexed for figures, each mesh's 'indexed' in a scene file")  # fmt: skip


def resolve_scene(args) -> Job:
    """Build the scene(s) SCENE names, with the size, mode and shading overrides applied."""
    name = args.scene
    if name in FIGURES:
        job = Job(name, [(name, sized_figure(name, args.width, args.height, args.mode))])
    elif name in SHEETS:
        rows = SHEETS[name]
        views = [v for row in rows for v in row]
        job = Job(name, [(v, sized_figure(v, args.width, args.height, args.mode)) for v in views], rows=len(rows))
    elif name.lower().endswith(".toml") or Path(name).is_file():
        from ..scenefile import load_scene_file

        job = Job(name, [(name, load_scene_file(name, width=args.width, height=args.height, mode=args.mode))])
    else:
        known = list(FIGURES) + list(SHEETS)
        close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(
            f"unknown scene {name!r}{hint}: not a figure view, a figure sheet ({', '.join(SHEETS)}) or a .toml file; "
            "'softraster scenes' lists them"
        )
    if args.shading:
        job.views = [(v, _with_shading(s, args.shading)) for v, s in job.views]
    return job


def render_with_gl(scene: Scene) -> tuple[np.ndarray, str]:
    """What ``--against gl`` checks (crosscheck, explain): ``scene`` rendered by the GL backend
    here, as its ``(H, W, 3) uint8`` colour and the GL renderer string that made it."""
    from ..render import render

    frame = render(scene, "gl")
    return frame.color, frame.renderer


def _with_shading(scene: Scene, shading: str) -> Scene:
    return scene.replace(draws=[Draw(d.mesh, d.model2world, shading) for d in scene.draws])


# ---- outputs -----------------------------------------------------------------------------


#: what each kind of output is called in messages
OUTPUT_WORDS = {"color": "image (-o)", "depth": "depth array (--depth)", "depth_png": "depth picture (beside --depth)",
                "linear": "linear colour array (--linear)"}


def planned_outputs(args, job: Job) -> list[tuple[Path, str]]:
    """``[(path, kind)]`` of every file this run will write; checked before any rendering."""
    if args.output.suffix.lower() != ".png":
        raise ValueError(f"-o {args.output}: the output is a PNG; give it a .png name")
    outputs = [(args.output, "color")]
    for opt, kind in (("depth", "depth"), ("linear", "linear")):
        p = getattr(args, opt)
        if p is None:
            continue
        if len(job.views) > 1:
            raise ValueError(f"--{opt} needs a single view; {job.label} is a sheet of {len(job.views)} (name one view, e.g. {job.views[0][0]})")
        if p.suffix.lower() != ".npy":
            raise ValueError(f"--{opt} {p}: expected a .npy name (the array is written with numpy.save)")
        outputs.append((p, kind))
        if kind == "depth":
            outputs.append((p.with_suffix(".png"), "depth_png"))
    check_new_files([(p, OUTPUT_WORDS[k]) for p, k in outputs], args.force)
    return outputs


def covered_pixels(frame, scene: Scene):
    """``(H, W) bool`` pixels some triangle wrote, or ``None`` where the frame cannot say.

    A backend that does not report primitives (the GL backend without its primitive-id pass
    leaves ``Frame.primitive`` at ``None``) is judged by depth: with the depth test on, a
    written pixel has depth < 1 (one exactly at the far plane is missed).
    """
    if frame.primitive is not None:
        return frame.covered
    if scene.depth_test:
        return frame.depth < 1.0
    return None


def write_outputs(outputs, image: np.ndarray, frame, covered, force: bool) -> None:
    """Write every output to a temporary file first; rename them all only if all succeeded."""
    from ..images import depth_to_png
    from ..fileio import atomic_outputs
    from PIL import Image

    with atomic_outputs([path for path, _ in outputs], overwrite=force) as temps:
        for tmp, (path, kind) in zip(temps, outputs):
            if kind == "color":
                Image.fromarray(image).save(tmp, format="PNG")
            elif kind == "depth_png":
                cov = covered if covered is not None else np.ones(frame.depth.shape, bool)
                Image.fromarray(depth_to_png(frame.depth, cov)).save(tmp, format="PNG")
            else:
                with open(tmp, "wb") as f:
                    np.save(f, np.ascontiguousarray(frame.depth if kind == "depth" else frame.linear, dtype=np.float32))


# ---- progress ----------------------------------------------------------------------------


class ProgressBar:
    """``\\r[#####     ] 200/400 draws 3.1 s`` on a stream, redrawn at most every 0.1 s."""

    def __init__(self, stream, total_draws: int, width: int = 30, prefix: str = ""):
        self.stream, self.total, self.width, self.prefix = stream, total_draws, width, prefix
        self.start = time.perf_counter()
        self.last = -1.0
        self.done = 0

    def __call__(self, done: int, total: int) -> None:
        self.done = done
        now = time.perf_counter()
        if done < total and now - self.last < 0.1:
            return
        self.last = now
        filled = int(self.width * done / max(total, 1))
        bar = "#" * filled + " " * (self.width - filled)
        self.stream.write(f"\r{self.prefix}[{bar}] {done}/{total} draws {now - self.start:.1f} s")
        self.stream.flush()

    def close(self) -> None:
        if self.last >= 0:
            self.stream.write("\n")
            self.stream.flush()


# ---- the command -------------------------------------------------------------------------


def _render_one(scene: Scene, backend: str, show_progress: bool, prefix: str):
    from ..render import render

    bar = ProgressBar(sys.stderr, len(scene.draws), prefix=prefix) if show_progress else None
    try:
        return render(scene, backend=backend, progress=bar)
    finally:
        if bar is not None:
            bar.close()


def _check_backend(name: str) -> None:
    from ..backends import get_backend

    try:
        get_backend(name)
    except ImportError as exc:
        raise ValueError(f"backend {name!r} is not available here: {exc}") from None


def run(args) -> int:
    job = resolve_scene(args)
    outputs = planned_outputs(args, job)  # refuse before any work
    _check_backend(args.backend)

    many = len(job.views) > 1
    frames = []
    t0 = time.perf_counter()
    for k, (view, scene) in enumerate(job.views):
        show = args.progress if args.progress is not None else (sys.stderr.isatty() and len(scene.draws) > 1)
        prefix = f"{view} ({k + 1}/{len(job.views)}) " if many else ""
        frames.append(_render_one(scene, args.backend, show, prefix))  # no GL: main() says so in one line
    seconds = time.perf_counter() - t0

    if many:
        from ..images import contact_sheet

        image = contact_sheet([f.color for f in frames], rows=job.rows, labels=[v for v, _ in job.views])
    else:
        image = frames[0].color
    scenes = [s for _, s in job.views]
    masks = [covered_pixels(f, s) for f, s in zip(frames, scenes)]
    write_outputs(outputs, image, frames[0], masks[0], args.force)

    draws = sum(len(s.draws) for s in scenes)
    triangles = sum(s.triangle_count for s in scenes)
    pixels = sum(s.width * s.height for s in scenes)
    if any(m is None for m in masks):
        coverage = "covered pixels unknown (no primitive ids, no depth test)"
    else:
        covered = sum(int(m.sum()) for m in masks)
        coverage = f"{plural(covered, 'covered pixel')} ({100.0 * covered / pixels:.1f} %)"
    size = f"{scenes[0].width}x{scenes[0].height}" + (f" x {len(scenes)} views -> sheet {image.shape[1]}x{image.shape[0]}" if many else "")
    print(
        f"{job.label}: {size}, {plural(draws, 'draw')}, {plural(triangles, 'triangle')}, {coverage}, "
        f"{seconds:.2f} s, backend {args.backend} -> {', '.join(str(p) for p, _ in outputs)}"
    )
    return 0
