"""A typed number reads as Python's float() reads it, or says why not; a shown value reads
back as exactly the server's."""

import math

from hypothesis import given
from hypothesis import strategies as st

from stribeck.web.numbers import fmt_number, read_number


@given(st.floats(allow_nan=False, allow_infinity=False))
def test_a_shown_value_reads_back_exactly(v):
    assert read_number(fmt_number(v)).value == v


@given(st.integers(-(10**6), 10**6), st.integers(0, 9999), st.sampled_from(["", "e-3", "E+2", "e5"]))
def test_decimals_and_exponents_read_as_float_reads_them(whole, frac, exp):
    text = f"{whole}.{frac}{exp}"
    assert read_number(text).value == float(text)


def test_prefixes_wait_and_garbage_is_refused():
    for text in ("", "-", "+", ".", "1e", "1e-", "-.", "2.5E"):
        r = read_number(text)
        assert r.value is None and r.incomplete, text
    for text in ("abc", "1.2.3", "--1", "4.5x", "inf", "nan", "1_000", "0x10"):
        r = read_number(text)
        assert r.value is None and not r.incomplete and "not a number" in r.why, text
    assert "decimal separator" in read_number("37,5").why
    assert read_number("1e999").value is None
    assert read_number(" 37.5 ").value == 37.5
    assert read_number("5.").value == 5.0 and read_number(".5").value == 0.5
    assert math.copysign(1, read_number("-0").value) == -1
