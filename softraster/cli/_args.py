"""Argument types shared by the subcommands."""

from __future__ import annotations

import argparse


def whole_number(minimum: int):
    """An argparse ``type``: a whole number >= ``minimum``, with a readable error otherwise."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if n < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {n}")
        return n

    return parse


#: a positive whole number: image sides, repeat counts
positive = whole_number(1)
