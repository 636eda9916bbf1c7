"""``softraster scenes``: the named scenes 'softraster render' knows."""

from __future__ import annotations

from pathlib import Path

from ..figures import FIGURES, SHEETS
from ._output import exit_status_help

HELP = "list the named scenes (the exercise's figures) and the figure sheets"

DESCRIPTION = f"""\
List the scenes 'softraster render SCENE' accepts by name: every view of the
exercise's figures 1-4 with what it shows, then the figure sheets (fig1..fig4),
which render all of a figure's views into one contact sheet. Any .toml scene
file is accepted as well; the example files of a source checkout are listed last.
--schema prints the scene-file format with a complete example.

outputs: none; scenes only prints (to stdout).

examples:
  softraster scenes
  softraster scenes --names            # one name per line, for scripts
  softraster scenes --schema           # how to write a scene.toml
  for s in $(softraster scenes --names); do softraster render $s -o $s.png; done

{exit_status_help(ok="printed", bad_input="an unknown option")}
"""

#: the example scene files of a source checkout (absent from an installed wheel)
EXAMPLES_DIR = Path(__file__).resolve().parents[2] / "scenes"


def add_arguments(parser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--names", action="store_true", help="print only the view names, one per line")
    group.add_argument("--schema", action="store_true", help="print the TOML scene-file format, with an example")


def run(args) -> int:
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
