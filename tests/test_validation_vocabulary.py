"""The shared checks of crident.errors (integers, choices, flags, fractions) and their use by the modules that
had copies of their own: one rule, one wording."""

from __future__ import annotations

import numpy as np
import pytest

from crident import errors
from crident.errors import InputError, require_bool, require_choice, require_fraction, require_int


@pytest.mark.parametrize("value", [True, np.bool_(False), 1.5, "3", None, float("nan"), float("inf"), [1], 2.0])
def test_require_int_refuses_bools_and_non_integers(value) -> None:
    with pytest.raises(InputError, match=r"^n must be an integer >= 1, got "):
        require_int("n", value, 1)


def test_require_int_ranges_and_wordings() -> None:
    assert require_int("n", 3) == 3 and type(require_int("n", np.int64(3))) is int
    assert require_int("n", 4.0, integral_float=True) == 4
    with pytest.raises(InputError, match=r"^n must be an integer >= 1, got 0$"):
        require_int("n", 0, 1)
    with pytest.raises(InputError, match=r"^n must be an integer in 1\.\.5, got 6$"):
        require_int("n", 6, 1, 5)
    with pytest.raises(InputError, match=r"^n must be an integer <= 5, got 6$"):
        require_int("n", 6, high=5)
    with pytest.raises(InputError, match=r"^n \(lags\) must be an integer >= 0, got -1$"):
        require_int("n", -1, 0, what="lags")
    assert require_int("p", None, 1, optional=True) is None
    with pytest.raises(InputError, match=r"^p must be None or an integer >= 1, got 0$"):
        require_int("p", 0, 1, optional=True)
    # the signal layer's wording: a type failure and a range failure said apart
    with pytest.raises(InputError, match=r"^ns must be an integer, got 1\.5$"):
        require_int("ns", 1.5, 1, integral_float=True, short_range=True)
    with pytest.raises(InputError, match=r"^ns must be >= 1, got 0$"):
        require_int("ns", 0, 1, 9, short_range=True)
    with pytest.raises(InputError, match=r"^ns must be <= 9, got 10$"):
        require_int("ns", 10, 1, 9, short_range=True)


def test_require_choice_bool_and_fraction() -> None:
    assert require_choice("mode", "a", ("a", "b")) == "a"
    with pytest.raises(InputError, match=r"^mode must be one of \('a', 'b'\), got 'c'$"):
        require_choice("mode", "c", ("a", "b"))
    with pytest.raises(InputError, match=r"^kind must be one of a, b, got \['a'\]$"):
        require_choice("kind", ["a"], ("a", "b"), joined=True)  # unhashable: refused, not a TypeError
    with pytest.raises(InputError, match=r"must be one of \(0, 1\), got True"):
        require_choice("level", True, (0, 1))  # True is not the choice 1
    with pytest.raises(InputError, match="must be one of"):
        require_choice("x", np.array([1, 2]), (1, 2))
    assert require_bool("flag", np.bool_(True)) is True
    for bad in (1, 0, "yes", None):
        with pytest.raises(InputError, match=r"^flag must be True or False, got "):
            require_bool("flag", bad)
    assert require_fraction("alpha", 0.95) == 0.95
    for bad in (0.0, 1.0, -0.1, 2):
        with pytest.raises(InputError, match=r"^alpha must be in \(0, 1\), got "):
            require_fraction("alpha", bad)
    assert require_fraction("p", 0.0, low_open=False) == 0.0 and require_fraction("p", 1, high_open=False) == 1.0
    with pytest.raises(InputError, match=r"^p must be in \[0, 1\], got 1\.5$"):
        require_fraction("p", 1.5, low_open=False, high_open=False)
    with pytest.raises(InputError, match=r"^p must be a number, got True$"):
        require_fraction("p", True)


def test_modules_use_the_shared_checks() -> None:
    """The copies are gone: the signal layer's require_int is the shared one in its wording, and the solvers,
    commands and interrupt refuse with the shared messages."""
    from crident.solvers import polya

    from crident import interrupt
    from crident.commands import check_count
    from crident.signals import limits

    with pytest.raises(InputError, match=r"^channels must be >= 1, got 0$"):
        limits.require_int("channels", 0, 1)
    with pytest.raises(InputError, match=r"^--seeds: must be an integer >= 1, got 0$"):
        check_count(0, "--seeds", 1)
    with pytest.raises(InputError, match=r"^max_workers must be an integer >= 1, got True$"):
        with interrupt.process_pool(True):  # type: ignore[arg-type]
            pass
    with pytest.raises(InputError, match=r"^solve must be one of"):
        polya.polya_min_cf(None, solve="nope")  # type: ignore[arg-type]
    assert errors.require_int is not limits.require_int  # the signal layer keeps its wording, not its own rule
