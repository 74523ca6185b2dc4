"""The argument parsing of ``emdfx sweep`` (the sweep itself: tests/test_studies_sweep.py)."""

import pytest

from emdfx.commands.sweep import parse_int_list, parse_size, parse_vary
from emdfx_base.errors import ParameterError


def test_lists_and_ranges():
    assert parse_int_list("8,10,12") == [8, 10, 12]
    assert parse_int_list("8:16:4") == [8, 12, 16]
    assert parse_int_list("-8,-4:4:4") == [-8, -4, 0, 4]
    assert parse_vary("y=6, 8") == ("y", [6, 8])
    assert parse_size("16x12") == (16, 12)


@pytest.mark.parametrize("bad", ["a", "4:2", "1,,2", "1:2:0", "1:2:3:4"])
def test_bad_lists(bad):
    with pytest.raises(ParameterError, match="--frac-bits"):
        parse_int_list(bad, "--frac-bits")


def test_bad_vary_and_size():
    with pytest.raises(ParameterError, match="STAGE=LIST"):
        parse_vary("y")
    with pytest.raises(ParameterError, match="--vary y"):
        parse_vary("y=a")
    with pytest.raises(ParameterError, match="WxH"):
        parse_size("16x1")
