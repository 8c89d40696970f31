"""Argument types the command lines share (``scl`` and its sub-commands' parsers).

They live here, below every module that builds a parser, so that ``scl.cli`` imports the
commands' modules and none of them imports ``scl.cli`` back.
"""

from __future__ import annotations

import argparse


def parse_range(text: str) -> tuple[int, int]:
    """``"8-10"`` → (8, 10); ``"3"`` → (3, 3). Raises ``argparse.ArgumentTypeError``."""
    parts = text.split("-")
    try:
        values = [int(p) for p in parts]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A-B with integers, got {text!r}") from None
    if len(values) == 1:
        values = values * 2
    if len(values) != 2:
        raise argparse.ArgumentTypeError(f"expected A-B, got {text!r}")
    lo, hi = values
    if lo < 1 or hi < lo:
        raise argparse.ArgumentTypeError(f"range {text!r} must satisfy 1 <= A <= B")
    return lo, hi


def _int_at_least(text: str, minimum: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
    return value


def positive_int(text: str) -> int:
    """An integer ``>= 1`` (counts, workers, sizes)."""
    return _int_at_least(text, 1)


def base_seed(text: str) -> int:
    """A base seed: an integer ``>= 0`` (numpy's seed sequences take no negative one)."""
    return _int_at_least(text, 0)
