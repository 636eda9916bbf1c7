"""Where the package's data lives: ``assets/`` beside the source, or inside the wheel."""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def assets_dir() -> Path:
    """The ``assets`` folder: ``softraster/assets`` in a wheel, ``<repo>/assets`` in a checkout."""
    for candidate in (_HERE / "assets", _HERE.parent / "assets"):
        if (candidate / "shaders").is_dir():
            return candidate
    raise FileNotFoundError(f"softraster's assets folder is missing (looked in {_HERE / 'assets'} and {_HERE.parent / 'assets'})")


def asset(name: str) -> Path:
    """Path of one asset, e.g. ``asset("Armadillo.comp3811bin")`` or ``asset("shaders/default.vert")``."""
    path = assets_dir() / name
    if not path.exists():
        raise FileNotFoundError(f"softraster asset {name!r} not found at {path}")
    return path
