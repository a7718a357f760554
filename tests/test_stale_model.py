"""No silent stale model: the compiled problem is keyed on what the blocks compute (their content digest),
so a gain array changed in place, a function swapped on a block or a model's attribute changed is compiled
again and gives the new answer; an unchanged model reuses the compiled problem."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest
from crident.formulations import (
    ClosedLoop,
    CrestFactor,
    Formulation,
    LeastSquares,
    LinearSteadyState,
    Multisine,
    Recursion,
)
from crident.formulations.controllers import pi_with_decoupler
from crident.formulations.digest import content_digest
from crident.plants import ARXModel, model0
from crident.solvers import SolveWarning, cache, solve

from crident.signals.layouts import zippered

T = 15.0
OPTS = {"ipopt.max_iter": 25}


def layout():
    return zippered(2, 32, T, 4, na=1, hf=0.3, amplitude=0.3)


def run(f: Formulation, x0: dict[str, np.ndarray]):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SolveWarning)
        return solve(f, "ipopt", x0=x0, options=OPTS)


def compiled_objects(f: Formulation) -> set[int]:
    return {id(v) for v in cache.entries(f).values()}


def check_recompiled_and_new(f: Formulation, fresh: Formulation, x0, before) -> None:
    """A solve of the changed ``f`` recompiles and equals a solve of ``fresh`` (built anew from the changed data);
    ``before`` is the result before the change, which must differ."""
    seen = compiled_objects(f)
    r = run(f, x0)
    assert r.compile_seconds > 0.0 and not compiled_objects(f) & seen  # compiled again, the stale one dropped
    ref = run(fresh, x0)
    assert r.objective == pytest.approx(ref.objective, rel=1e-12, abs=1e-14)
    np.testing.assert_allclose(r.signals["y"], ref.signals["y"], rtol=1e-10, atol=1e-12)
    assert abs(r.objective - before.objective) > 1e-6 or not np.allclose(r.signals["y"], before.signals["y"])
    assert r.max_residual == pytest.approx(ref.max_residual, rel=1e-9, abs=1e-12)  # verified on the current model


def test_controller_gain_changed_in_place_recompiles() -> None:
    P = model0()
    C, D = pi_with_decoupler(P)
    f = Formulation(blocks=[Multisine(layout(), name="r"), ClosedLoop(P, C, D), CrestFactor(("u", "y"))])
    x0 = {"r.phase": f.initial_point(np.random.default_rng(3))["r.phase"]}
    r1 = run(f, x0)
    assert r1.compile_seconds > 0.0
    hit = run(f, x0)  # unchanged: the cached problem, the same answer
    assert hit.compile_seconds == 0.0 and len(cache.entries(f)) == 1
    assert hit.objective == r1.objective
    C.Kc *= 3.0  # in place: same object, same describe()
    fresh = Formulation(blocks=[Multisine(layout(), name="r"), ClosedLoop(P, copy.deepcopy(C), D),
                                CrestFactor(("u", "y"))])
    check_recompiled_and_new(f, fresh, x0, r1)


def test_recursion_function_swapped_recompiles() -> None:
    def first(ops, y_past, u_past):
        return 0.8 * y_past[0] + 0.2 * u_past[1]

    def second(ops, y_past, u_past):
        return 0.5 * y_past[0] + 0.5 * u_past[0] + 0.1 * u_past[1]

    def model(fn):
        return Formulation(Multisine(layout()), [Recursion(fn, outputs=2)], CrestFactor(("y",)), name="rec")

    f = model(first)
    x0 = {"u.phase": f.initial_point(np.random.default_rng(1))["u.phase"]}
    r1 = run(f, x0)
    assert run(f, x0).compile_seconds == 0.0
    f.outputs[0].f = second
    check_recompiled_and_new(f, model(second), x0, r1)


def test_recursion_closure_changed_recompiles() -> None:
    gain = np.array([0.2])

    def fn(ops, y_past, u_past):
        return 0.8 * y_past[0] + gain[0] * u_past[1]

    f = Formulation(Multisine(layout()), [Recursion(fn, outputs=2)], CrestFactor(("y",)))
    x0 = {"u.phase": f.initial_point(np.random.default_rng(2))["u.phase"]}
    before = f.fingerprint()
    run(f, x0)
    assert f.fingerprint() == before
    gain[0] = 0.7  # a closure's array, changed in place
    assert f.fingerprint() != before


def test_plant_attribute_changed_recompiles() -> None:
    A = np.array([[[0.6, 0.0], [0.0, 0.7]]])
    B = np.array([[[1.0, 0.3], [0.2, 1.0]], [[0.5, 0.0], [0.0, -0.4]]])
    arx = ARXModel(A, B, 1, T)

    def model(m):
        return Formulation(Multisine(layout()), [LinearSteadyState(m)], CrestFactor(("y",)))

    f = model(arx)
    x0 = {"u.phase": f.initial_point(np.random.default_rng(4))["u.phase"]}
    r1 = run(f, x0)
    assert run(f, x0).compile_seconds == 0.0
    arx.B[1, 0, 1] = 0.9  # in place
    check_recompiled_and_new(f, model(copy.deepcopy(arx)), x0, r1)
    r2 = run(f, x0)
    arx.name = "renamed"  # any attribute counts, reassigned
    assert run(f, x0).compile_seconds > 0.0 and r2.compile_seconds == 0.0


def test_least_squares_data_cannot_go_stale() -> None:
    """``LeastSquares`` holds read-only copies of its data: a write in place is refused (so its cheap
    ``fingerprint_key`` cannot miss it), and data assigned anew give the new fit."""
    rng = np.random.default_rng(0)
    Phi, Y = rng.normal(size=(30, 3)), rng.normal(size=(30, 1))
    block = LeastSquares(Phi, Y)
    f = Formulation(blocks=[block])
    r1 = solve(f, "lstsq")
    np.testing.assert_allclose(r1.values["ls.theta"], np.linalg.lstsq(Phi, Y, rcond=None)[0][:, 0], rtol=1e-9)
    with pytest.raises(ValueError, match="read-only"):
        block.Phi[:, 1] *= -2.0
    Phi[:, 1] *= -2.0  # the caller's own array is a different one: the block does not see it
    np.testing.assert_array_equal(solve(f, "lstsq").values["ls.theta"], r1.values["ls.theta"])
    block.Phi = Phi
    Y2 = Y.copy()
    Y2[0] += 5.0
    block.Y = Y2
    r2 = solve(f, "lstsq")
    np.testing.assert_allclose(r2.values["ls.theta"],
                               np.linalg.lstsq(block.Phi, block.Y, rcond=None)[0][:, 0], rtol=1e-9)


def test_content_digest_sees_what_changes_and_ignores_caches() -> None:
    class Holder:
        def __init__(self) -> None:
            self.a = np.arange(6.0).reshape(2, 3)
            self.items = [1, {"k": (2.0, "x")}]
            self._cache = {}
            self.me = self  # a cycle

    h = Holder()
    d = content_digest(h)
    assert content_digest(h) == d
    h._cache["big"] = np.ones(10)  # derived data: not part of the key
    assert content_digest(h) == d
    for change in (lambda: h.a.__setitem__((1, 2), -1.0), lambda: setattr(h, "a", h.a.T.copy()),
                   lambda: h.items[1].__setitem__("k", (2.0, "y")), lambda: setattr(h, "new", None)):
        change()
        assert content_digest(h) != d
        d = content_digest(h)
    base = np.arange(4.0)
    assert content_digest(base) != content_digest(base.astype(np.float32))  # dtype counts
    assert content_digest(base) != content_digest(base.reshape(2, 2))  # shape counts

    def make(k):
        def fn(x, scale=2.0):
            return k * x * scale
        return fn

    f1, f2 = make(1.0), make(1.0)
    assert content_digest(f1) != content_digest(f2)  # identity counts
    d = content_digest(f1)
    f1.__defaults__ = (3.0,)
    assert content_digest(f1) != d


def test_layout_digest_sees_every_line_and_meta() -> None:
    """A layout is digested through ``Layout.__digest_data__``: one line's amplitude, offset or bounds, and a
    change of ``meta`` in place, each change the digest; an equal layout built anew gives the same digest."""
    from dataclasses import replace

    from crident.formulations.digest import content_digest

    from crident.signals.layouts import zippered

    L = zippered(2, 120, 1.0, 5)
    base = content_digest(L)
    assert content_digest(zippered(2, 120, 1.0, 5)) == base
    ln = L.lines[3]
    for changed in (replace(ln, amplitude=(ln.amplitude[0] * (1 + 1e-15),)), replace(ln, offset=(0.5,)),
                    replace(ln, role="snow", bounds=(0.0, 2.0))):
        other = replace(L, lines=L.lines[:3] + (changed,) + L.lines[4:])
        assert content_digest(other) != base
    L.meta["note"] = "changed in place"
    assert content_digest(L) != base
