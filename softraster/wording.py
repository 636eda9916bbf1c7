"""How counts are written in what softraster prints, for the library and the CLI alike."""

from __future__ import annotations


def plural(n: int, word: str, words: str | None = None) -> str:
    """``"1 triangle"``, ``"1,024 triangles"``: the count with thousands separators and the right form.

    ``words`` is the plural where it is not ``word + "s"`` (``plural(n, "entry", "entries")``).
    """
    return f"{n:,} {word if n == 1 else (words or word + 's')}"
