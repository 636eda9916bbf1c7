"""``softraster scenes``: the named scenes 'softraster render' knows."""

from __future__ import annotations

import sys
from pathlib import Path

from ..figures import FIGURES, SHEETS
from ._output import exit_status_help

HELP = "list the named scenes (the exercise's figures) and the figure sheets"

DESCRIPTION = f"""\
List the scenes 'softraster render SCENE' accepts by name: every view of the
exercise's figures 1-4 with what it shows, then the figure sheets (fig1..fig4),
which render all of a figure's views into one contact sheet. Any .toml scene
file is accepted as well; the example files of a source checkout are listed last.
--schema prints the scene-file format with a complete example. --show VIEW prints
one figure view as a scene file (size, camera, projection, light, meshes, draws): the
exact setup of that figure, which 'softraster render FILE.toml' renders to the same
pixels as 'softraster render VIEW'.

outputs: none; scenes only prints (to stdout).

examples:
  softraster scenes
  softraster scenes --names            # one name per line, for scripts
  softraster scenes --schema           # how to write a scene.toml
  softraster scenes --show fig2-top > top.toml && softraster render top.toml -o top.png
  for s in $(softraster scenes --names); do softraster render $s -o $s.png; done

{exit_status_help(ok="printed", bad_input="an unknown option, --show of a name that is not a figure view")}
"""

#: the example scene files of a source checkout (absent from an installed wheel)
EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "scenes"


def add_arguments(parser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--names", action="store_true", help="print only the view names, one per line")
    group.add_argument("--schema", action="store_true", help="print the TOML scene-file format, with an example")
    group.add_argument("--show", metavar="VIEW", help="print figure view VIEW as a scene file that 'render' accepts")


def run(args) -> int:
    if args.show:
        sys.stdout.write(figure_scene_file(args.show))
        return 0
    if args.schema:
        from .. import scenefile

        print(scenefile.__doc__.strip())
        return 0
    if args.names:
        print("\n".join(FIGURES))
        return 0
    examples = sorted(EXAMPLES_DIR.glob("*.toml")) if EXAMPLES_DIR.is_dir() else []
    width = max(len(n) for n in [*FIGURES, *(p.name for p in examples)])
    print("figure views (softraster render NAME -o OUT.png):")
    for name, description in FIGURES.items():
        print(f"  {name:<{width}}  {description}")
    print()
    print("figure sheets (every view of a figure on one contact sheet):")
    for name, rows in SHEETS.items():
        layout = " / ".join(", ".join(row) for row in rows)
        print(f"  {name:<{width}}  {len(rows)} row{'s' if len(rows) != 1 else ''}: {layout}")
    if examples:
        print()
        print(f"example scene files (in {EXAMPLES_DIR}):")
        for path in examples:
            print(f"  {path.name:<{width}}  {_first_comment(path)}")
    return 0


def _first_comment(path: Path) -> str:
    """The first comment line of a scene file: its description, by convention."""
    try:
        for line in path.read_text(encoding="utf-8").splitlines():
            if line.startswith("#"):
                return line.lstrip("# ").strip()
    except (OSError, UnicodeDecodeError):
        pass
    return ""


#: ``[[mesh]]`` sources of the figures' meshes (the round trip in scene_to_toml checks them)
FIGURE_CYLINDER = {"cylinder": {"capped": True, "subdivs": 128, "color": [0.4, 0.4, 0.4],
                                "pre_transform": [{"scale": [8, 2, 2]}, {"rotate_z": 90}]}}
FIGURE_ARMADILLO = {"asset": "Armadillo.comp3811bin"}


def figure_scene_file(view: str) -> str:
    """Figure view ``view`` as the text of a scene file (``softraster scenes --show``)."""
    from .. import figures
    from ..scenefile_write import scene_to_toml

    if view not in FIGURES:
        sheet = f" ({view} is a sheet of {', '.join(v for row in SHEETS[view] for v in row)}: show one view)" if view in SHEETS else ""
        raise ValueError(f"--show {view}: not a figure view{sheet}; 'softraster scenes --names' lists them")
    scene = figures.figure_scene(view)
    meshes = {}
    for d in scene.draws:
        is_armadillo = d.mesh is figures.armadillo("indexed")
        meshes[id(d.mesh)] = ("armadillo", FIGURE_ARMADILLO) if is_armadillo else ("cylinder", FIGURE_CYLINDER)
    comment = (f"{view}: {FIGURES[view]}\n"
               f"The exact setup of 'softraster render {view}', as a scene file (softraster scenes --show {view}):\n"
               f"  softraster scenes --show {view} > {view}.toml && softraster render {view}.toml -o {view}.png\n"
               "renders the same pixels. 'softraster scenes --schema' explains every key.")
    return scene_to_toml(scene, meshes, comment)
