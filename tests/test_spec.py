"""The spec registry (schemas per table, user-registered kinds), the solver name at run time, the CLI's
error mapping, and the phasing rules (power-weighted Schroeder)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from crident.formulations import spec as S
from crident.formulations.spec import formulation_from_spec, register_limit, register_objective
from crident.solvers import available, solve
from crident.solvers import base as solver_base
from crident.solvers.ipopt import IpoptBackend
from userblocks import DiffLimit

from crident.cli import main
from crident.errors import InputError
from crident.signals import layouts
from crident.signals.metrics import crest_factor
from crident.signals.spec import REQUIRED, Key, Schema
from crident.signals.synthesis import (
    PHASE_NAMES,
    phases_by_name,
    schroeder_phases,
    schroeder_phases_weighted,
    weighted_schroeder_rule,
)

U_ONLY = """
[signal]
layout = "zippered"
channels = 2
Ns = 32
T = 1.0
ns = 4
na = 2
hf = 0.1

[solver]
name = "ipopt"
starts = 1
"""


# ------------------------------------------------------------------------------------ schema vocabulary
@pytest.mark.parametrize(("key", "value", "pattern"), [
    (Key("int", minimum=1), 0, r"^t\.k: must be >= 1, got 0$"),
    (Key("int"), True, r"^t\.k: must be an integer, got boolean True$"),
    (Key("number", minimum=0.0, exclusive=True), 0, r"^t\.k: must be > 0, got 0$"),
    (Key("number"), float("inf"), r"^t\.k: must be finite"),
    (Key("string", choices=("a", "b")), "c", r"^t\.k: unknown value 'c'; allowed: a, b$"),
    (Key("ints"), [1, 2.5], r"^t\.k\[1\]: must be an integer, got float 2\.5$"),
    (Key("number-or-numbers", minimum=0.0), [1.0, -2.0], r"^t\.k: must be >= 0"),
    (Key("strings"), [], r"^t\.k: must be a non-empty array"),
    (Key("table"), 3, r"^t\.k: must be a table, got integer 3$"),
])
def test_key_messages_name_the_key(key: Key, value: object, pattern: str) -> None:
    with pytest.raises(InputError, match=pattern):
        Schema({"k": key}).check({"k": value}, "t")


def test_schema_fills_defaults_and_refuses_unknown_keys() -> None:
    s = Schema({"a": Key("int", 3), "b": Key("string", REQUIRED, doc="the b"), "c": Key("number")},
               refuse={"d": "applies only elsewhere"})
    assert s.check({"b": "x"}, "t") == {"a": 3, "b": "x"}
    with pytest.raises(InputError, match=r"^t\.b: missing \(the b\)$"):
        s.check({}, "t")
    with pytest.raises(InputError, match=r"^t\.z: unknown key; allowed: a, b, c$"):
        s.check({"b": "x", "z": 1}, "t")
    with pytest.raises(InputError, match=r"^t\.d: applies only elsewhere$"):
        s.check({"b": "x", "d": 1}, "t")


def test_schema_text_lists_every_table_and_kind() -> None:
    text = S.schema_text()
    for needle in ("[plant]", "[signal]", "[objective]", "[[limits]]", "[solver]", "kind = 'move'",
                   "kind = 'peak'", "max_abs (number-or-numbers, optional)", "starts (int, default 1)"):
        assert needle in text


# ---------------------------------------------------------------------------------- user-registered kinds
@pytest.fixture
def diff_kind():
    register_limit("diff", {"signal": Key("string", REQUIRED, choices=("u", "y")),
                            "i": Key("int", 0, minimum=0), "j": Key("int", 1, minimum=0),
                            "bound": Key("number", REQUIRED, minimum=0.0)},
                   lambda t, ctx: DiffLimit(t["signal"], t["i"], t["j"], t["bound"], name="limit_diff"))
    yield
    S.LIMITS.pop("diff")


def test_registered_limit_kind_is_usable_from_toml(diff_kind, tmp_path: Path) -> None:
    doc = tomllib.loads(U_ONLY)
    F, kw = formulation_from_spec(doc)
    free = solve(F, **kw).signals["u"]
    bound = 3.0
    assert np.max(np.abs(free[:, 0] - free[:, 1])) > bound + 1e-3  # the limit binds
    spec = tmp_path / "d.toml"
    spec.write_text(U_ONLY + f'\n[[limits]]\nkind = "diff"\nsignal = "u"\nbound = {bound}\n')
    assert main(["design", str(spec), "--out", str(tmp_path / "o")]) == 0
    data = np.loadtxt(tmp_path / "o" / "signals.csv", delimiter=",", skiprows=1)
    info = json.loads((tmp_path / "o" / "design.json").read_text())
    assert np.max(np.abs(data[:, 2] - data[:, 3])) <= bound + info["tol"]
    assert "limit_diff.upper" in info["residuals"]
    # the generic messages know the new kind and check its schema
    doc["limits"] = [{"kind": "rate"}]
    with pytest.raises(InputError, match=r"^limits\[0\]\.kind: unknown kind 'rate'; allowed: move, amplitude, diff$"):
        formulation_from_spec(doc)
    doc["limits"] = [{"kind": "diff", "signal": "u", "bound": -1.0}]
    with pytest.raises(InputError, match=r"^limits\[0\]\.bound: must be >= 0"):
        formulation_from_spec(doc)
    doc["limits"] = [{"kind": "diff", "signal": "u", "bound": 1.0, "scale": 2}]
    with pytest.raises(InputError, match=r"^limits\[0\]\.scale: unknown key; allowed: kind, signal, i, j, bound$"):
        formulation_from_spec(doc)
    doc["limits"] = [{"kind": "diff", "signal": "y", "bound": 1.0}]
    with pytest.raises(InputError, match=r"^limits\[0\]\.signal: a limit on 'y' needs a \[plant\]"):
        formulation_from_spec(doc)


def test_registered_objective_kind() -> None:
    from crident.formulations.blocks import PeakAmplitude

    register_objective("peak-u", {}, lambda t, ctx: PeakAmplitude(("u",)))
    try:
        doc = tomllib.loads(U_ONLY)
        doc["objective"] = {"kind": "peak-u"}
        F, _ = formulation_from_spec(doc)
        assert F.name == "min peak-u" and F.describe()["blocks"][1]["block"] == "PeakAmplitude"
        doc["objective"] = {"kind": "nope"}
        with pytest.raises(InputError, match=r"^objective\.kind: unknown value 'nope'; allowed: crest-factor, peak, "
                                             r"peak-u$"):
            formulation_from_spec(doc)
    finally:
        S.OBJECTIVES.pop("peak-u")


# ------------------------------------------------------------------------------- solver name at run time
def test_unknown_solver_name_is_refused_by_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(U_ONLY.replace('name = "ipopt"', 'name = "cplex"'))
    assert formulation_from_spec(tomllib.loads(spec.read_text()))[1]["solver"] == "cplex"  # spec layer: a string
    assert main(["design", str(spec), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert f"solver.name: unknown value 'cplex'; allowed: {', '.join(('auto', *available()))}" in err
    assert main(["design", str(spec), "--out", str(tmp_path / "o"), "--solver", "gurobi"]) == 2
    assert "--solver: unknown value 'gurobi'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_a_registered_backend_is_reachable_by_name(tmp_path: Path) -> None:
    solver_base.register("ipopt-copy", IpoptBackend)
    try:
        spec = tmp_path / "s.toml"
        spec.write_text(U_ONLY.replace('name = "ipopt"', 'name = "ipopt-copy"'))
        assert main(["design", str(spec), "--out", str(tmp_path / "o")]) == 0
        assert json.loads((tmp_path / "o" / "design.json").read_text())["solve"]["solver"] == "ipopt-copy"
        assert main(["design", str(spec), "--out", str(tmp_path / "o2"), "--solver", "ipopt-copy"]) == 0
    finally:
        solver_base._REGISTRY.pop("ipopt-copy", None)
        solver_base._INSTANCES.pop("ipopt-copy", None)


# ------------------------------------------------------------------------------------ CLI error mapping
def test_paths_of_the_user_are_input_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(U_ONLY)
    assert main(["design", str(tmp_path), "--out", str(tmp_path / "o")]) == 2  # a folder as the spec
    assert f"{tmp_path}: is a folder" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["signal", str(spec), "--out", str(blocker)]) == 2  # a file where the output folder goes
    assert f"--out: {blocker} is not a folder" in capsys.readouterr().err
    assert main(["signal", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "missing.toml: no such spec file" in err and len(err.strip().splitlines()) == 1


def test_a_bug_is_not_an_input_error(tmp_path: Path) -> None:
    def broken(table, ctx):
        raise ZeroDivisionError("a bug in a factory")

    register_limit("broken", {}, broken)
    try:
        spec = tmp_path / "s.toml"
        spec.write_text(U_ONLY + '\n[[limits]]\nkind = "broken"\n')
        with pytest.raises(ZeroDivisionError):  # propagates: a traceback and exit code 1, not exit 2
            main(["design", str(spec), "--out", str(tmp_path / "o")])
    finally:
        S.LIMITS.pop("broken")


def test_guideline_value_errors_become_input_errors(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["guideline", "--kind", "zippered", "--tau-low", "-1", "--tau-high", "74", "--alpha", "2",
            "--beta", "3", "--channels", "2"]
    assert main(argv) == 2
    assert "crident guideline: error: " in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ phase rules
def _naive_weighted(k: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.array([-2 * np.pi * sum((k[n] - k[l]) * p[l] for l in range(n)) for n in range(len(k))])


def test_weighted_rule_is_schroeders_formula() -> None:
    k, p = np.array([1, 2, 4]), np.array([0.5, 0.25, 0.25])
    np.testing.assert_allclose(weighted_schroeder_rule(k, p), [0.0, -np.pi, -4 * np.pi])
    rng = np.random.default_rng(3)
    k = np.sort(rng.choice(np.arange(1, 80), size=25, replace=False))
    p = rng.uniform(0.1, 1.0, size=25)
    p /= p.sum()
    np.testing.assert_allclose(weighted_schroeder_rule(k, p), _naive_weighted(k, p), rtol=1e-12, atol=1e-9)


def test_weighted_reproduces_2_112_on_a_flat_spectrum() -> None:
    N, Ns = 10, 100  # N divides Ns: the time shift Ns/N = 10 samples is exact
    L = layouts.flat(Ns, 1.0, N)
    k = L.indices
    w, s = schroeder_phases_weighted(L), schroeder_phases(L)
    # (2.112) reflected in time and delayed: phi_w = -phi_(2.112) + 2 pi k / N  (mod 2 pi)
    d = np.angle(np.exp(1j * (w - (-s + 2 * np.pi * k / N))))
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    x_w, x_s = L.synthesize(w)[:, 0], L.synthesize(s)[:, 0]
    n = np.arange(Ns)
    np.testing.assert_allclose(x_w, x_s[(-n - Ns // N) % Ns], atol=1e-12)  # x_w(n) = x_s(-n - Ns/N)
    assert crest_factor(x_w) == pytest.approx(crest_factor(x_s), rel=1e-12)


def test_weighted_is_lower_on_two_level_spectra() -> None:
    # Table 2's standard zippered input: primary band and a secondary band at 10 % power
    std = layouts.zippered(2, 210, 15.0, 26, na=26, hf=0.1, coefficient="power")
    cf_s = crest_factor(std.synthesize(schroeder_phases(std)))
    cf_w = crest_factor(std.synthesize(schroeder_phases_weighted(std)))
    assert cf_s.max() == pytest.approx(2.521, abs=2e-3) and cf_w.max() == pytest.approx(2.139, abs=2e-3)
    # a flat band with a secondary band up to Nyquist at 10 % power
    fl = layouts.flat(210, 15.0, 26, hf=0.1, coefficient="power")
    assert crest_factor(fl.synthesize(schroeder_phases(fl)))[0] > 2.8
    assert crest_factor(fl.synthesize(schroeder_phases_weighted(fl)))[0] < 1.95


def test_phase_names_and_default_start() -> None:
    assert PHASE_NAMES == ("zero", "schroeder", "random", "schroeder-weighted")
    L = layouts.zippered(2, 40, 1.0, 4, na=2, snow=(0.2, 1.0))
    np.testing.assert_array_equal(phases_by_name(L, "schroeder-weighted"), schroeder_phases_weighted(L))
    with pytest.raises(InputError, match=r"^phases: unknown value 'x'; allowed: zero, schroeder, random"):
        phases_by_name(L, "x")
    # a design with fixed phases (free = "snow") uses the weighted rule unless the spec names one
    doc = {"signal": {"layout": "zippered", "channels": 2, "Ns": 40, "T": 1.0, "ns": 4, "na": 2,
                      "snow": [0.2, 1.0], "free": "snow"}}
    F, kw = formulation_from_spec(doc)
    np.testing.assert_array_equal(F.signal.phases, schroeder_phases_weighted(F.signal.layout))
    assert "x0" not in kw
    doc["signal"]["phases"] = "schroeder"
    np.testing.assert_array_equal(formulation_from_spec(doc)[0].signal.phases, schroeder_phases(L))


def test_signal_cli_accepts_the_weighted_rule(tmp_path: Path) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text("[signal]\nlayout = 'flat'\nNs = 210\nT = 1.0\nns = 26\nhf = 0.1\ncoefficient = 'power'\n"
                    "phases = 'schroeder-weighted'\n")
    assert main(["signal", str(spec), "--out", str(tmp_path / "o")]) == 0
    data = np.loadtxt(tmp_path / "o" / "signals.csv", delimiter=",", skiprows=1)
    L = layouts.flat(210, 1.0, 26, hf=0.1, coefficient="power")
    np.testing.assert_array_equal(data[:, 2:], L.synthesize(schroeder_phases_weighted(L)))


def test_a_block_refusing_a_spec_value_is_an_input_error(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from crident.formulations.blocks import MoveLimit

    register_limit("signed-move", {"max": Key("number", REQUIRED)}, lambda t, ctx: MoveLimit("u", t["max"]))
    try:
        spec = tmp_path / "s.toml"
        spec.write_text(U_ONLY + '\n[[limits]]\nkind = "signed-move"\nmax = -1.0\n')
        assert main(["design", str(spec), "--out", str(tmp_path / "o")]) == 2
        assert "limits[0]: MoveLimit.max_move must be >= 0" in capsys.readouterr().err
    finally:
        S.LIMITS.pop("signed-move")
