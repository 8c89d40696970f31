"""Property tests of the command lines' option types (scl.core.arguments) and of the parser as
a whole: any text either parses to a value within the option's bounds or is refused with a
one-line usage error; nothing else happens."""

from __future__ import annotations

import argparse
import contextlib
import io
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scl.cli import build_parser
from scl.core.arguments import (
    base_seed,
    bounded_range,
    float_between,
    int_between,
    length_m,
    parse_range,
    positive_float,
    positive_int,
    probability,
)

#: numbers as users type them, and the texts that break naive parsers
NUMBER_TEXT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
    st.sampled_from(["nan", "NaN", "-inf", "inf", "1e309", "-0", "0x10", "1_000", " 3 ", "", "--"]),
    st.text(max_size=8),
)
FLOAT_TYPES = {
    "positive": (positive_float, 0.0, math.inf, True),
    "probability": (probability, 0.0, 1.0, False),
    "length_m": (length_m, 0.0, 10.0, False),
    "centre": (float_between(-10.0, 10.0), -10.0, 10.0, False),
}


@pytest.mark.parametrize("name", sorted(FLOAT_TYPES))
@settings(max_examples=150, deadline=None)
@given(text=NUMBER_TEXT)
def test_float_options_are_finite_and_in_bounds_or_refused(name, text):
    parse, lo, hi, open_lo = FLOAT_TYPES[name]
    try:
        value = parse(text)
    except argparse.ArgumentTypeError as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    assert math.isfinite(value) and lo <= value <= hi
    assert not (open_lo and value == lo)


@settings(max_examples=150, deadline=None)
@given(text=NUMBER_TEXT)
def test_integer_options_are_in_bounds_or_refused(text):
    for parse, lo, hi in (
        (positive_int, 1, math.inf),
        (base_seed, 0, math.inf),
        (int_between(16, 2048), 16, 2048),
    ):
        try:
            value = parse(text)
        except argparse.ArgumentTypeError as exc:
            assert "\n" not in str(exc)
            continue
        assert isinstance(value, int) and lo <= value <= hi


@settings(max_examples=200, deadline=None)
@given(
    text=st.one_of(
        st.tuples(st.integers(-5, 40), st.integers(-5, 40)).map(lambda p: f"{p[0]}-{p[1]}"),
        st.integers(-5, 40).map(str),
        st.text(alphabet="0123456789-x ", max_size=7),
    )
)
def test_ranges_are_ordered_and_buildable_or_refused(text):
    parse = bounded_range(30, "objects")
    try:
        lo, hi = parse(text)
    except argparse.ArgumentTypeError as exc:
        assert "\n" not in str(exc)
        return
    assert 1 <= lo <= hi <= 30


def test_range_messages():
    assert parse_range("8-10") == (8, 10) and parse_range("3") == (3, 3)
    with pytest.raises(argparse.ArgumentTypeError, match="at most 7 levels can be built"):
        bounded_range(7, "levels")("10-12")


#: (command line before the option, option) for numeric options of every command
NUMERIC_OPTIONS = [
    (["evaluate", "--num-scenes", "1", "--seed", "0"], "--wall-budget"),
    (["evaluate", "--seed", "0"], "--num-scenes"),
    (["generate", "--num-scenes", "1", "--out", "g"], "--seed"),
    (["generate", "--num-scenes", "1", "--seed", "0", "--out", "g"], "--workers"),
    (["generate", "--num-scenes", "1", "--seed", "0", "--out", "g"], "--resolution"),
    (["render", "--scene", "s.json", "--out", "c"], "--resolution"),
    (["evaluate-graph", "--data", "d"], "--threshold"),
    (["evaluate-graph", "--data", "d"], "--limit"),
    (["train", "segmenter", "--data", "d", "--out", "w.safetensors"], "--lr"),
    (["train", "dependency", "--data", "d", "--out", "w.safetensors"], "--pos-weight"),
    (["train", "dependency", "--data", "d", "--out", "w.safetensors"], "--centroid-noise"),
    (["evaluate-perception", "--data", "d"], "--noise-seed"),
]


@pytest.fixture(scope="module")
def parser():
    return build_parser()


@settings(max_examples=300, deadline=None)
@given(case=st.sampled_from(NUMERIC_OPTIONS), text=NUMBER_TEXT)
def test_the_parser_accepts_a_number_or_exits_2_in_one_line(parser, case, text):
    prefix, option = case
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = parser.parse_args([*prefix, f"{option}={text}"])
        except SystemExit as exit_:
            assert exit_.code == 2
            lines = err.getvalue().splitlines()
            assert len(lines) == 1 and lines[0].startswith("scl "), lines
            return
    value = getattr(args, option.lstrip("-").replace("-", "_"))
    assert isinstance(value, int | float) and math.isfinite(value)
