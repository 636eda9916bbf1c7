"""Argument types shared by the subcommands."""

from __future__ import annotations

import argparse

from ..scene import MAX_SIDE


def whole_number(minimum: int, maximum: int | None = None):
    """An argparse ``type``: a whole number in ``minimum..maximum``, with a readable error otherwise."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if maximum is not None and not minimum <= n <= maximum:
            raise argparse.ArgumentTypeError(f"must be in {minimum}..{maximum}, got {n}")
        if n < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {n}")
        return n

    return parse


#: a positive whole number: repeat counts
positive = whole_number(1)


#: an image side in pixels, 1..16384 (the scene's limit, checked where the option is read)
side = whole_number(1, MAX_SIDE)
