"""The shared array validator of :mod:`crident.errors`: every rule refused with its message, and the callers
that were copies of it (ARX/NARX signals, the least-squares block, frequency records, controllers)."""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations.controllers import DiscretePI, LinearController, StaticGain
from crident.formulations.estimation import LeastSquares
from crident.plants import ARXModel, NARXModel, NARXOrders, narx_terms

from crident.errors import InputError, as_float_array, as_record, as_signal
from crident.frequency.data import check_record


def test_accepts_and_converts() -> None:
    a = as_float_array("x", [[1, 2], [3, 4]], ndim=2, shape=(2, 2), columns=2, min_rows=2, min_columns=2)
    assert a.dtype == np.float64 and a.shape == (2, 2)
    np.testing.assert_array_equal(a, [[1.0, 2.0], [3.0, 4.0]])
    x = np.arange(6.0).reshape(3, 2)
    assert as_float_array("x", x) is x  # no copy when none is needed
    assert as_float_array("x", [1 + 0j, 2]).dtype == np.float64  # complex with zero imaginary part is real
    assert as_float_array("A", [], shape=(0, 0)).shape == (0, 0)  # empty reshaped to an empty shape
    assert as_float_array("B", np.zeros((0, 3)), shape=(0, 2)).shape == (0, 2)  # no entries: nothing to mismatch
    assert as_float_array("x", [np.nan], finite=False).shape == (1,)
    assert as_float_array("x", [1.0, 2.0], column=True).shape == (2, 1)
    s = as_signal("u", [1.0, 2.0, 3.0])
    assert s.shape == (3, 1)
    assert as_signal("u", np.ones((4, 2)), 2).shape == (4, 2)


@pytest.mark.parametrize(("kwargs", "value", "message"), [
    ({}, [[1.0, 2.0], [3.0]], r"^x must be a numeric array, got list$"),
    ({}, "abc", r"^x must be a numeric array, got str$"),
    ({"shape": (2, 2)}, [["a", "b"]], r"^x must be a numeric array of shape \(2, 2\), got list$"),
    ({"layout": "(N, channels)"}, object(), r"^x must be a numeric array of shape \(N, channels\), got object$"),
    ({}, [1.0, 2.0 + 1e-3j], r"^x must be real, got complex values$"),
    ({"ndim": 2}, np.ones((2, 2, 2)), r"^x must be a 2-D array, got shape \(2, 2, 2\)$"),
    ({"ndim": 2, "layout": "(N, channels)"}, np.ones(3), r"^x must have shape \(N, channels\), got \(3,\)$"),
    ({"shape": (2, 2)}, np.ones((2, 3)), r"^x must have shape \(2, 2\), got \(2, 3\)$"),
    ({"shape": (None, 2)}, np.ones((4, 3)), r"^x must have shape \(any, 2\), got \(4, 3\)$"),
    ({"shape": (3,)}, np.ones((3, 1)), r"^x must have shape \(3,\), got \(3, 1\)$"),
    ({"shape": (0, 2)}, np.ones(3), r"^x must have shape \(0, 2\), got \(3,\)$"),
    ({"columns": 2}, np.ones((5, 3)), r"^x must have 2 columns, got shape \(5, 3\)$"),
    ({"columns": 1}, np.ones((5, 3)), r"^x must have 1 column, got shape \(5, 3\)$"),
    ({"columns": 2}, 1.0, r"^x must have 2 columns, got shape \(\)$"),
    ({"min_rows": 4}, np.ones((3, 2)), r"^x must have at least 4 rows, got shape \(3, 2\)$"),
    ({"min_rows": 1, "layout": "(nb >= 1, p, m)"}, np.ones((0, 2, 2)),
     r"^x must have at least 1 row \(shape \(nb >= 1, p, m\)\), got shape \(0, 2, 2\)$"),
    ({"min_columns": 1}, np.ones((3, 0)), r"^x must have at least 1 column, got shape \(3, 0\)$"),
    ({}, [[1.0, np.nan], [np.inf, 2.0]],
     r"^x must contain only finite values \(no NaN or inf\): x\[0, 1\] is nan \(2 of 4 not finite\)$"),
    ({}, -np.inf, r"^x must contain only finite values \(no NaN or inf\): x is -inf \(1 of 1 not finite\)$"),
    ({"axes": ("sample", "channel")}, [[1.0, 2.0], [3.0, np.inf], [np.nan, 0.0]],
     r"^x must hold finite samples: sample 1 of channel 2 is inf \(2 non-finite samples in all\)$"),
])
def test_each_rule_refused_with_its_message(kwargs: dict, value: object, message: str) -> None:
    with pytest.raises(InputError, match=message):
        as_float_array("x", value, **kwargs)


def test_rules_are_checked_in_order() -> None:
    # a 3-D array with NaN: the dimension rule speaks first, the finite rule only for a right-shaped array
    bad = np.full((2, 2, 2), np.nan)
    with pytest.raises(InputError, match="must be a 2-D array"):
        as_float_array("x", bad, ndim=2)
    with pytest.raises(InputError, match="must contain only finite"):
        as_float_array("x", bad[0], ndim=2)
    # column promotion comes before the dimension rule
    assert as_float_array("x", [1.0, 2.0], column=True, ndim=2).shape == (2, 1)


def test_as_signal_messages() -> None:
    with pytest.raises(InputError, match=r"^u must have shape \(N, channels\), got \(2, 2, 2\)$"):
        as_signal("u", np.ones((2, 2, 2)))
    with pytest.raises(InputError, match=r"^u must have 2 columns, got shape \(4, 3\)$"):
        as_signal("u", np.ones((4, 3)), 2)
    with pytest.raises(InputError, match=r"^u must have at least 3 rows"):
        as_signal("u", np.ones((2, 2)), min_rows=3)


def test_as_record_messages() -> None:
    u, y = as_record(np.ones(4), np.ones((4, 2)), 1, 2)
    assert u.shape == (4, 1) and y.shape == (4, 2)
    with pytest.raises(InputError, match=r"^u and y must have the same number of samples N, got 4 and 3$"):
        as_record(np.ones(4), np.ones(3))
    with pytest.raises(InputError, match=r"^exp: u and y must have the same number of samples N, got 4 and 3$"):
        as_record(np.ones(4), np.ones(3), name="exp")
    with pytest.raises(InputError, match=r"^exp: y must have 2 columns, got shape \(4, 1\)$"):
        as_record(np.ones(4), np.ones(4), 1, 2, name="exp")
    with pytest.raises(InputError, match=r"^exp: u must hold finite samples: sample 2 of channel 1 is nan"):
        as_record([0.0, 1.0, np.nan], np.ones(3), name="exp", axes=("sample", "channel"))


def test_callers_name_their_parameter() -> None:
    """The five places that had their own copy refuse through the shared rules, naming their parameter."""
    arx = ARXModel(np.zeros((1, 1, 1)), np.ones((1, 1, 1)), 1, 1.0)
    with pytest.raises(InputError, match=r"^u must have 1 column, got shape \(5, 2\)$"):
        arx.simulate(np.ones((5, 2)))
    with pytest.raises(InputError, match=r"^u must be a numeric array"):
        arx.simulate([[1.0], [2.0, 3.0]])
    with pytest.raises(InputError, match=r"^B must have at least 1 row"):
        ARXModel(np.zeros((0, 1, 1)), np.zeros((0, 1, 1)), 1, 1.0)
    narx = NARXModel.from_arx(arx)
    with pytest.raises(InputError, match=r"^u must contain only finite values .*u\[2, 0\] is nan"):
        narx.simulate([1.0, 2.0, np.nan])
    with pytest.raises(InputError, match=r"^Phi must have shape \(rows = equations, columns\)"):
        LeastSquares(np.ones((2, 2, 2)), np.ones(2))
    with pytest.raises(InputError, match=r"^weights must be a numeric array"):
        LeastSquares(np.ones((2, 1)), np.ones(2), weights=["a", "b"])
    with pytest.raises(InputError, match=r"^record: u must have at least 1 column"):
        check_record(np.ones((4, 0)), np.ones((4, 1)), 2)
    with pytest.raises(InputError, match=r"^record: y must hold finite samples: sample 3 of channel 1 is nan"):
        check_record(np.ones(4), [0.0, 1.0, 2.0, np.nan], 2)
    with pytest.raises(InputError, match=r"^LinearController\.B must have shape \(1, 2\), got \(1, 3\)$"):
        LinearController([[0.5]], [[1.0, 1.0, 1.0]], [[1.0]], [[0.0, 0.0]], 1.0)
    with pytest.raises(InputError, match=r"^LinearController\.A must be a numeric array"):
        LinearController([["a"]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]], 1.0)
    with pytest.raises(InputError, match=r"^StaticGain\.K must be a numeric array"):
        StaticGain([["a"]])
    with pytest.raises(InputError, match=r"^DiscretePI\.Kc must be a numeric array"):
        DiscretePI(["a"], [1.0], 1.0)
    with pytest.raises(InputError, match=r"^DiscretePI\.tau must have one entry or one per channel \(2\), got shape"):
        DiscretePI([1.0, 2.0], [1.0, 2.0, 3.0], 1.0)
    ctrl = LinearController([[0.5]], [[1.0, -1.0]], [[1.0]], [[0.0, 0.0]], 1.0)
    with pytest.raises(InputError, match=r"^x0 must have shape \(1,\), got \(2,\)$"):
        ctrl.reset([1.0, 2.0])
    with pytest.raises(InputError, match=r"^x0 must contain only finite"):
        ctrl.reset([np.nan])


# ----------------------------------------------------------------- the one recursion of ARX and NARX
def _direct_narx(model: NARXModel, u: np.ndarray, y0: np.ndarray, u0: np.ndarray) -> np.ndarray:
    """(2.135) term by term with the given past, written without the model's plan."""
    ly, lu = model.lags
    y = np.vstack([y0, np.zeros((u.shape[0], model.shape[0]))])
    ue = np.vstack([u0, u])
    for k in range(u.shape[0]):
        for i in range(model.shape[0]):
            acc = 0.0
            for term, c in zip(model.terms[i], model.theta[i], strict=True):
                v = c
                for sig, ch, lag in term:
                    v *= y[ly + k - lag, ch] if sig == "y" else ue[lu + k - lag, ch]
                acc += v
            y[ly + k, i] = acc
    return y[ly:]


@pytest.mark.parametrize("seed", range(6))
def test_arx_and_narx_simulate_through_one_recursion(seed: int) -> None:
    """ARXModel.simulate runs through NARXModel's recursion: both agree with independent loops for random
    orders (FIR, direct feedthrough, non-square, products with outputs and inputs) and a nonzero past."""
    rng = np.random.default_rng(seed)
    p, m = int(rng.integers(1, 3)), int(rng.integers(1, 4))
    na, nb, nk = int(rng.integers(0, 3)), int(rng.integers(1, 4)), int(rng.integers(0, 3))
    arx = ARXModel(0.2 * rng.uniform(-1, 1, (na, p, p)) / p, rng.normal(size=(nb, p, m)), nk, 1.0)
    u = rng.normal(size=(40, m))
    y0, u0 = rng.normal(size=(na, p)), rng.normal(size=(nk + nb - 1, m))
    y = arx.simulate(u, y0, u0)
    # the state space of discretize, started from the same past: x = [y(-1) .. y(-na); u(-1) .. u(-L)]
    Ad, Bd, Cd, Dd = arx.discretize()
    x = np.concatenate([y0[::-1].reshape(-1), u0[::-1].reshape(-1)])
    ys = []
    for k in range(u.shape[0]):
        ys.append(Cd @ x + Dd @ u[k])
        x = Ad @ x + Bd @ u[k]
    np.testing.assert_allclose(y, np.array(ys), rtol=0, atol=1e-12)
    # NARX models: random orders (every seed has products with outputs), inputs only (no recursion), and
    # affine in the past outputs with a constant (the matrix path)
    drawn = NARXOrders.create(p, m, int(rng.integers(0, 3)), int(rng.integers(-1, 2)), int(rng.integers(0, 3)),
                              int(rng.integers(-1, 2)), int(rng.integers(0, 2)))
    for o in (drawn, NARXOrders.create(p, m, 0, 1, 0, 0, 0), NARXOrders.create(p, m, 2, 1, 0, -1, 1)):
        model = NARXModel([0.05 * rng.uniform(-1, 1, len(narx_terms(o))) for _ in range(p)], o, 1.0)
        ly, lu = model.lags
        y0, u0 = 0.1 * rng.normal(size=(ly, p)), rng.normal(size=(lu, m))
        np.testing.assert_allclose(model.simulate(u, y0, u0), _direct_narx(model, u, y0, u0), rtol=0, atol=1e-12)
