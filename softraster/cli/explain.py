"""``softraster explain SCENE X Y [--against IMAGE] [--json]``: the history of one pixel."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._args import whole_number
from ._output import exit_status_help
from .render import add_scene_options, render_with_gl, resolve_scene

HELP = "the history of one pixel: every triangle that reached it, the depth test, the bounds"

DESCRIPTION = f"""\
Follow pixel (X, Y) of SCENE through the reference pipeline, as a GPU debugger's pixel
history does (X counts columns from the left, Y rows from the top, both from 0):

  clear        the value the colour buffer was cleared to
  fragments    every triangle whose coverage reached the pixel centre, in submission
               order: draw and triangle index, snapped window corners, barycentrics,
               depth (float and 24-bit), interpolated colour and normal, the shader's
               output (linear and 8-bit), and whether it passed the depth test against
               what the buffer held at that moment
  skipped      triangles culled (back faces), clipped away (in front of the near plane,
               beyond the far plane) or missing the centre by a sub-pixel margin
  final        the value the frame holds, and which triangle wrote it
  admissible   the bounds a correct implementation must stay within, with the reasons
               (edges within a snapping step, depth near-ties, attribute set-up)
  --against    another image's value at the pixel, and whether and why it is admissible
               (--against gl renders that image with OpenGL here, as crosscheck does)

Only the triangles that can reach the pixel are rasterized: one pixel of the Armadillo
(172,972 triangles) takes a fraction of a second.

SCENE is a figure view (fig3-lit-front) or a .toml scene file, as for 'softraster render'
(a sheet such as fig3 holds several views: name one). IMAGE is a PNG or .npy of the same
size, row 0 at the top.

outputs: none; explain only prints (to stdout), text or --json.

examples:
  softraster explain fig3-lit-front 640 360
  softraster explain fig3-lit-front 640 360 --against my-gpu.png
  softraster explain fig3-lit-front 744 554 --against gl
  softraster explain scenes/cylinder-and-armadillo.toml 10 20 --json > pixel.json

{exit_status_help(
    ok="explained (whatever the verdict on IMAGE)",
    bad_input="unknown scene, a sheet, X or Y outside the image, an unreadable IMAGE or one of another "
    "size, no OpenGL for --against gl",
)}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scene", metavar="SCENE", help="figure view or scene.toml")
    parser.add_argument("x", metavar="X", type=whole_number(0), help="column, 0 at the left")
    parser.add_argument("y", metavar="Y", type=whole_number(0), help="row, 0 at the top")
    parser.add_argument("--against", metavar="gl|IMAGE",
                        help="another image of SCENE to judge at the pixel: a PNG or .npy, or 'gl' to render it "
                        "with OpenGL here")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the history as JSON instead of text")
    parser.add_argument("--subpixel-bits", type=int, default=8, choices=range(1, 17), metavar="BITS",
                        help="sub-pixel precision assumed for the bounds (default 8; 4 on some GPUs)")
    add_scene_options(parser)


def run(args) -> int:
    from ..compare import load_image
    from ..explain import explain

    job = resolve_scene(args)
    if len(job.views) > 1:
        raise ValueError(f"{job.label} is a sheet of {len(job.views)} views; name one, e.g. {job.views[0][0]}")
    _, scene = job.views[0]
    if not (args.x < scene.width and args.y < scene.height):
        raise ValueError(f"pixel ({args.x}, {args.y}) is outside the {scene.width}x{scene.height} image "
                         f"(X in 0..{scene.width - 1}, Y in 0..{scene.height - 1})")
    other, name = None, args.against
    if args.against == "gl":
        other, name = render_with_gl(scene)
    elif args.against is not None:
        other = load_image(Path(args.against))
    history = explain(scene, args.x, args.y, against=other, against_name=name, subpixel_bits=args.subpixel_bits)
    print(history.to_json() if args.json else history.format_text())
    return 0
