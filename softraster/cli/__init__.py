"""``softraster``: the command line. One module per subcommand in this package.

Each subcommand module defines ``HELP`` (one line), ``DESCRIPTION`` (the --help text),
``add_arguments(parser)`` and ``run(args) -> int``. Bad input of any kind (a
``ValueError``, a missing file) is reported in one line on stderr with exit code 2;
no traceback reaches the user. The output rule and the exit statuses every subcommand
shares are in :mod:`softraster.cli._output`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from . import _output

# subcommand name -> module in softraster.cli
COMMANDS = {
    "render": "render",
    "scenes": "scenes",
    "convert": "convert",
    "compare": "compare",
    "crosscheck": "crosscheck",
    "explain": "explain",
    "bench": "bench",
    "refimages": "refimages",
    "batch": "batch",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="softraster",
        description="A CPU ground truth for OpenGL 4.3 rendering: the exercise G.5 pipeline "
        "(normal matrix, ambient + diffuse light, z-buffered rasterization, sRGB) in NumPy.",
        epilog="Run 'softraster COMMAND --help' for a command's options, its outputs and its exit statuses.",
    )
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"softraster {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(f"softraster.cli.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"softraster.cli.{module_name}":
                raise
            continue  # a command not built yet
        p = sub.add_parser(
            name, help=module.HELP, description=module.DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = int(args._run(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, inside the handler, not at exit
        return status
    except BrokenPipeError:
        # the reader went away (``softraster scenes | head -1``): stop quietly; point stdout at
        # devnull so the interpreter's own flush at exit does not complain again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return _output.CLOSED_PIPE
    except KeyboardInterrupt:
        print("softraster: interrupted", file=sys.stderr)
        return _output.INTERRUPTED
    except FileExistsError as exc:  # an output exists and --force was not given: not bad input
        print(f"softraster {args.command}: not written: {exc}", file=sys.stderr)
        return _output.OUTPUT_EXISTS
    except (ValueError, TypeError, OSError) as exc:
        print(f"softraster {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
