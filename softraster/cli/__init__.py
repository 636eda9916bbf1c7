"""``softraster``: the command line. One module per subcommand in this package.

Each subcommand module defines ``HELP`` (one line), ``DESCRIPTION`` (the --help text),
``add_arguments(parser)`` and ``run(args) -> int``. Bad input of any kind (a
``ValueError``, a missing file, no OpenGL, a ``MemoryError`` or ``RecursionError`` on a
hostile input) is reported in one line on stderr with exit code 2; no traceback and no
library warning reaches the user. SIGTERM is raised as an exception, like SIGINT, so the
cleanup of temporary files runs (exit 143; 130 for SIGINT). The output rule and the exit
statuses every subcommand shares are in :mod:`softraster.cli._output`.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
import warnings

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
        epilog="Run 'softraster COMMAND --help' for a command's options, its outputs and its exit statuses.\n\n"
        "outputs: a command writes a file only where you name it, and replaces one only with --force;\n"
        "a cross-check report goes into a folder of its own, which the next run replaces.\n"
        "exit status: 0 done; 1 a check ran and failed; 2 bad input; 3 not written (an output exists);\n"
        "130 interrupted; 141 the reader of stdout went away; 143 terminated (SIGTERM).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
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


class _Terminated(BaseException):
    """SIGTERM, raised where the program is (like KeyboardInterrupt for SIGINT), so that every
    ``finally`` and the temporary-file cleanup run before the exit. Not an ``Exception``: no
    ``except Exception`` may swallow it."""


def _raise_terminated(signum, frame):
    raise _Terminated()


def _gl_line(exc) -> str:
    """A GLUnavailableError's message in one line: what failed, what is missing, what to install."""
    lines = [line.strip() for line in str(exc).splitlines() if line.strip()]
    missing = next((line.rstrip(".") for line in lines if line.startswith("Libraries missing")), None)
    return (f"{lines[0] if lines else 'no OpenGL 4.3 context'}{'; ' + missing if missing else ''}; "
            "the GL backend needs moderngl (pip install 'softraster[gl]') and an OpenGL 4.3 driver "
            "such as Mesa (apt-get install libegl1 libgl1-mesa-dri libopengl0 libgl1)")  # fmt: skip


def main(argv=None) -> int:
    from ..errors import GLUnavailableError
    from ..scene import AngleWarning

    parser = build_parser()
    args = parser.parse_args(argv)
    where = f"softraster {args.command}: error:"
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main_thread else None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # NumPy's, Pillow's, plyfile's: never around the one-line error
            warnings.simplefilter("default", AngleWarning)  # softraster's own advice still shows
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
    except _Terminated:
        print("softraster: terminated", file=sys.stderr)
        return _output.TERMINATED
    except FileExistsError as exc:  # an output exists and --force was not given: not bad input
        print(f"softraster {args.command}: not written: {exc}", file=sys.stderr)
        return _output.OUTPUT_EXISTS
    except GLUnavailableError as exc:
        print(f"{where} {_gl_line(exc)}", file=sys.stderr)
        return _output.BAD_INPUT
    except MemoryError:
        print(f"{where} out of memory; the input asks for more than this machine has", file=sys.stderr)
        return _output.BAD_INPUT
    except RecursionError:
        print(f"{where} the input is nested too deeply to read", file=sys.stderr)
        return _output.BAD_INPUT
    except (ValueError, TypeError, OSError) as exc:
        print(f"{where} {exc}", file=sys.stderr)
        return _output.BAD_INPUT
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
