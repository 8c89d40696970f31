"""Argument types the command lines share (``scl`` and its sub-commands' parsers).

Every option is checked here, when argparse reads it, so that a bad value is a one-line usage
error (exit code 2) before any work starts: counts and seeds are integers in range, ranges are
``A-B`` within what the code can build, numbers are finite and within their bounds. Outputs are
checked right after parsing by :mod:`scl.core.outputs`.

They live here, below every module that builds a parser, so that ``scl.cli`` imports the
commands' modules and none of them imports ``scl.cli`` back.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def parse_range(text: str, maximum: int | None = None, noun: str = "values") -> tuple[int, int]:
    """``"8-10"`` → (8, 10); ``"3"`` → (3, 3), with ``1 <= A <= B`` (``<= maximum`` when
    given). Raises ``argparse.ArgumentTypeError``."""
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
    if maximum is not None and hi > maximum:
        raise argparse.ArgumentTypeError(
            f"range {text!r}: at most {maximum} {noun} can be built (B <= {maximum})"
        )
    return lo, hi


def bounded_range(maximum: int, noun: str) -> Callable[[str], tuple[int, int]]:
    """A ``parse_range`` type that refuses ranges above ``maximum`` (what can be built)."""

    def parse(text: str) -> tuple[int, int]:
        return parse_range(text, maximum, noun)

    return parse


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


def int_between(minimum: int, maximum: int) -> Callable[[str], int]:
    """An integer type bounded on both sides (``--resolution``: what the renderer can make)."""

    def parse(text: str) -> int:
        value = _int_at_least(text, minimum)
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum}, got {value}")
        return value

    return parse


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def float_between(
    minimum: float = -math.inf,
    maximum: float = math.inf,
    *,
    open_minimum: bool = False,
) -> Callable[[str], float]:
    """A finite number in ``[minimum, maximum]`` (``(minimum, maximum]`` with
    ``open_minimum``): learning rates, budgets, thresholds, metres."""

    def parse(text: str) -> float:
        value = _finite(text)
        if value < minimum or (open_minimum and value == minimum):
            raise argparse.ArgumentTypeError(
                f"must be {'>' if open_minimum else '>='} {minimum:g}, got {text}"
            )
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be <= {maximum:g}, got {text}")
        return value

    return parse


finite_float = float_between()
positive_float = float_between(0.0, open_minimum=True)
nonnegative_float = float_between(0.0)
probability = float_between(0.0, 1.0)
length_m = float_between(0.0, 10.0)  # a non-negative length within the 10 m workspace
