"""``softraster crosscheck SCENE [--against gl | IMAGE.png]``: is another image of SCENE right?"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._output import RULE_REPORT, exit_status_help, report_folder
from .render import add_scene_options, render_with_gl, resolve_scene

HELP = "check a GPU's (or OpenGL's) image of a scene pixel by pixel against the reference"

DESCRIPTION = f"""\
Render SCENE with the reference, take the other image (render it with the GL backend,
or read IMAGE.png), and sort every pixel where the two differ:

  rounding     off by one code: shader arithmetic, float-to-8-bit, inexact sRGB encoders
  edge         the pixel centre lies within one sub-pixel step of an edge (another
               implementation's snapping may flip it); --subpixel-bits 4 for hardware
               that snaps to 1/16 pixel
  depth        surfaces lie within the depth buffer's resolution of each other
  interpolation  the colour changes if the attributes are set up on slightly different
               (e.g. unsnapped) corners: tiny triangles whose normals differ a lot
  unexplained  no correct implementation puts that value there: a real error

When pixels are unexplained, the known mistakes are tested one by one (rows flipped, BGR,
sRGB missing or doubled, a one-pixel shift, a JPEG, alpha, two of these at once; the normal
matrix, normals not renormalised, the light, untransposed matrices, culling, winding, depth
test, aspect ratio, the clear colour's encoding). Those that, assumed, leave at most 1 % of
the unexplained pixels unexplained are named, best first, with what to change.

Writes an HTML report (index.html: the reference, the other image, the difference, a map
of the classes and the diagnosis, with report.json) into --report DIR (default:
./crosscheck-SCENE); for a sheet, one subfolder per view. --no-report writes nothing and
only prints. The page holds the pixel history ('softraster explain') of the first
unexplained, then other differing, pixels: click a pixel of the class map to see it.

{RULE_REPORT}
So a second cross-check of the same SCENE in the same folder replaces the first's report.

The reference and its bounds are computed by the Numba backend (--backend numba, the
default: the same bits as the NumPy definition, compiled) or by the NumPy definition
itself (--backend numpy: seconds a figure, minutes for fig4-roll).

SCENE is a figure view (fig2-top), a figure sheet (fig3: every view of it) or a .toml
scene file, as for 'softraster render'. IMAGE must be the scene's size (checked before
anything renders; --width/--height set the scene's), row 0 at the top (flip glReadPixels
output), sRGB as the framebuffer stores it.

examples:
  softraster crosscheck fig2-top                       # against OpenGL on this machine
  softraster crosscheck fig3 --report out/fig3
  softraster crosscheck fig3-lit-front --against my-gpu.png --subpixel-bits 4
  softraster crosscheck fig2-top --backend numpy       # reference and bounds by the definition

{exit_status_help(
    ok="every difference explained",
    failed="unexplained pixels (in some view of a sheet)",
    bad_input="unreadable image, different size, unknown scene, no OpenGL for --against gl",
    exists="--report names a file, or a non-empty folder that is not a softraster report",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", metavar="SCENE", help="figure view, figure sheet (fig1..fig4) or scene.toml")
    parser.add_argument("--against", default="gl", metavar="gl|IMAGE",
                        help="'gl' (default): render with the GL backend; or a PNG / .npy image to check")
    parser.add_argument("--subpixel-bits", type=int, default=8, choices=range(1, 17), metavar="BITS",
                        help="sub-pixel precision of the implementation under test (default 8; 4 on some GPUs)")
    parser.add_argument("--backend", choices=("numba", "numpy"), default="numba",
                        help="computes the reference and its bounds: numba (default; the same bits, compiled) "
                        "or numpy (the definition)")  # fmt: skip
    parser.add_argument("--report", type=Path, metavar="DIR",
                        help="the report's folder (default: ./crosscheck-SCENE), replaced by the next run; "
                        "one subfolder per view of a sheet")  # fmt: skip
    parser.add_argument("--no-report", action="store_true", help="write no report, only print the verdict")
    add_scene_options(parser)


def _other_image(args, scene, view: str):
    if args.against == "gl":
        return render_with_gl(scene)
    return args.image, str(args.against)


def _load_against(args, views) -> None:
    """Read --against IMAGE (and what its file says) and check its size, before anything renders."""
    from ..diagnose import ImageFacts, load_image_with_facts, size_mismatch

    args.image, args.facts = None, ImageFacts()
    if args.against == "gl":
        return
    if len(views) > 1:
        raise ValueError("--against IMAGE checks one view: name a figure view, not a sheet")
    args.image, args.facts = load_image_with_facts(args.against)
    mismatch = size_mismatch(views[0][1], args.image.shape)
    if mismatch:
        raise ValueError(f"--against {args.against}: {mismatch}")


def run(args) -> int:
    job = resolve_scene(args)
    _load_against(args, job.views)
    if args.no_report:
        return _check_views(args, job, None)
    folder = args.report or Path(f"crosscheck-{Path(job.label).stem}")
    with report_folder(folder, "crosscheck report") as building:
        status = _check_views(args, job, building)
    for view, _ in job.views:
        print(f"report: {folder if len(job.views) == 1 else folder / view}/index.html")
    return status


def _check_views(args, job, building) -> int:
    """Check every view of ``job``, print each verdict; write reports into ``building``, if given."""
    from ..crosscheck import crosscheck, write_report
    from ..diagnose import diagnose

    failed = 0
    for view, scene in job.views:
        other, name = _other_image(args, scene, view)
        result = crosscheck(scene, other, other_name=name, subpixel_bits=args.subpixel_bits, scene_name=view,
                            backend=args.backend)
        result.diagnosis = diagnose(scene, result, args.facts, backend=args.backend)
        print(f"{view}: {result.summary()}" + "".join(f"\n  {s}" for s in result.diagnosis.lines()), flush=True)
        if building is not None:
            write_report(result, building if len(job.views) == 1 else building / view)
        failed += not result.ok
    if failed:
        print(f"{failed} of {len(job.views)} {'view has' if len(job.views) == 1 else 'views have'} unexplained pixels",
              file=sys.stderr)
    return 1 if failed else 0
