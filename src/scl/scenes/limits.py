"""What the structure generator can build, for the parsers that take ``--objects`` and
``--levels`` (kept apart from :mod:`scl.scenes.generator` so that building a parser imports
no simulator).

Measured on seeds 0–2 with the default 200 attempts per seed (docs/bad-input.md): 30 objects on
3 levels and 25 on 5 levels need at most 65 attempts; 7 levels need up to 70; 8 levels failed
within 30 attempts, and so did 40 or more objects. Beyond these the generator would try for
minutes and then fail, so the command lines refuse such ranges up front.
"""

from __future__ import annotations

import argparse

from scl.core.arguments import bounded_range

MAX_OBJECTS = 30
MAX_LEVELS = 7


def range_problem(objects: tuple[int, int], levels: tuple[int, int]) -> str | None:
    """Why the generator cannot build scenes with these ranges, or ``None`` when it can.

    Every scene has at least as many objects as levels, so the smallest object count must reach
    the smallest level count (the generator draws the object count first)."""
    lo, hi = objects
    klo, khi = levels
    if not (1 <= lo <= hi <= MAX_OBJECTS):
        return f"objects range {lo}-{hi} must satisfy 1 <= A <= B <= {MAX_OBJECTS}"
    if not (1 <= klo <= khi <= MAX_LEVELS):
        return f"levels range {klo}-{khi} must satisfy 1 <= A <= B <= {MAX_LEVELS}"
    if klo > lo:
        return (
            f"{klo} levels need at least {klo} objects, but --objects {lo}-{hi} allows {lo}; "
            f"raise the smallest object count to {klo} or lower the levels"
        )
    return None


def add_range_arguments(parser: argparse.ArgumentParser) -> None:
    """``--objects A-B`` and ``--levels A-B``, refused above what the generator can build
    (:func:`range_problem` checks the pair once both are parsed)."""
    parser.add_argument(
        "--objects",
        type=bounded_range(MAX_OBJECTS, "objects"),
        default=(8, 10),
        help=f"A-B objects per scene (B <= {MAX_OBJECTS})",
    )
    parser.add_argument(
        "--levels",
        type=bounded_range(MAX_LEVELS, "levels"),
        default=(3, 3),
        help=f"A-B levels per scene (B <= {MAX_LEVELS})",
    )
