"""``crident design SPEC.toml --out DIR`` end to end, and the validation of design specs."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import numpy as np
import pytest
from crident.formulations import Formulation
from crident.formulations import spec as S
from crident.formulations.spec import formulation_from_spec, load_spec
from crident.plants import LinearPlant
from crident.solvers import solve
from specs import PLANT_Y

from crident.cli import main
from crident.signals.metrics import crest_factor

ELEMENTS = [[[[1.0, 10.0, 0.0]], [[0.5, 5.0, 2.0]]], [[[-0.4, 8.0, 1.0]], [[1.2, 20.0, 0.0]]]]

U_ONLY = """
[signal]
layout = "zippered"
channels = 2
Ns = 64
T = 1.0
ns = 8
na = 4
hf = 0.1

[objective]
kind = "crest-factor"
signals = ["u"]

[solver]
starts = 2
seed = 3
"""




def write(tmp_path: Path, body: str, name: str = "spec") -> Path:
    p = tmp_path / f"{name}.toml"
    p.write_text(body)
    return p


def run(tmp_path: Path, body: str, *extra: str, name: str = "spec") -> tuple[int, Path]:
    out = tmp_path / f"out_{name}"
    return main(["design", str(write(tmp_path, body, name)), "--out", str(out), *extra]), out


def read_csv(out: Path) -> tuple[list[str], np.ndarray]:
    lines = (out / "signals.csv").read_text().splitlines()
    return lines[0].split(","), np.loadtxt(out / "signals.csv", delimiter=",", skiprows=1, ndmin=2)


def periodic_move(x: np.ndarray) -> np.ndarray:
    return np.max(np.abs(x - np.roll(x, 1, axis=0)), axis=0)


# ------------------------------------------------------------------------------------ end to end
def test_u_only_min_cf(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = run(tmp_path, U_ONLY, "--solver", "ipopt")
    assert code == 0
    header, data = read_csv(out)
    assert header == ["k", "t_min", "u1", "u2"]
    assert data.shape == (64, 4)  # exactly one period
    np.testing.assert_array_equal(data[:, 0], np.arange(64))
    np.testing.assert_allclose(data[:, 1], 1.0 * np.arange(64))
    info = json.loads((out / "design.json").read_text())
    assert info["status"] in ("optimal", "acceptable") and info["feasible"] is True
    assert info["solver"] == "ipopt" and info["solve"]["solver"] == "ipopt"  # --solver overrides auto
    assert info["solve"]["starts"] == 2 and info["solve"]["seed"] == 3 and len(info["starts"]) == 2
    assert info["signals_file"] == "signals.csv" and (out / info["signals_file"]).is_file()
    assert info["spec"] == tomllib.loads(U_ONLY)
    assert info["formulation"]["name"] == "min CF(u)"
    u = data[:, 2:]
    cf = crest_factor(u)
    for c in range(2):
        m = info["metrics"][f"u{c + 1}"]
        assert set(m) >= {"CF", "PIPS", "max_dx", "max", "min"}
        assert m["CF"] == pytest.approx(cf[c], rel=1e-9)
        assert m["max_dx"] == pytest.approx(periodic_move(u)[c], rel=1e-9)
        assert m["max"] == pytest.approx(u[:, c].max(), rel=1e-9)
        assert m["min"] == pytest.approx(u[:, c].min(), rel=1e-9)
    # min-max objective: the largest CF is the objective and below the Schroeder start's
    assert info["objective"] == pytest.approx(cf.max(), rel=1e-6)
    assert cf.max() < 1.6
    text = capsys.readouterr().out
    assert "status" in text and "feasible" in text and "u1: CF=" in text and "u2: CF=" in text


def test_constrained_min_cf_y_with_plant(tmp_path: Path) -> None:
    code, out = run(tmp_path, PLANT_Y)
    assert code == 0
    header, data = read_csv(out)
    assert header == ["k", "t_min", "u1", "u2", "y1", "y2"]
    assert data.shape == (48, 6)
    np.testing.assert_allclose(data[:, 1], 2.0 * np.arange(48))
    u, y = data[:, 2:4], data[:, 4:6]
    plant = LinearPlant(ELEMENTS)
    np.testing.assert_allclose(y, plant.periodic_steady_state(u, 2.0), rtol=0, atol=1e-9)

    info = json.loads((out / "design.json").read_text())
    assert info["formulation"]["name"] == "min CF(y)"
    assert info["feasible"] is True and info["status"] in ("optimal", "acceptable")
    tol = info["tol"]
    assert info["max_residual"] <= tol
    # the residuals agree with the limits recomputed from the CSV (periodic moves)
    du, dy = periodic_move(u), periodic_move(y)
    res = info["residuals"]
    assert res["limit_move_u.upper"] == pytest.approx(max(np.max(du - 3.5), 0.0), abs=1e-9)
    assert res["limit_move_y.upper"] == pytest.approx(max(np.max(dy - 0.9), 0.0), abs=1e-9)
    assert res["limit_abs_y.upper"] == pytest.approx(max(np.max(y - [1.3, 0.75]), 0.0), abs=1e-9)
    assert np.all(du <= 3.5 + tol) and np.all(dy <= 0.9 + tol)
    assert np.all(np.abs(y) <= np.array([1.3, 0.75]) + tol)
    for name, x in (("u", u), ("y", y)):
        for c in range(2):
            m = info["metrics"][f"{name}{c + 1}"]
            assert m["max_dx"] == pytest.approx(periodic_move(x)[c], rel=1e-9, abs=1e-12)
            assert m["CF"] == pytest.approx(crest_factor(x[:, c]), rel=1e-9)
    # the limits matter: the same model without them, from the same starts, breaks a limit
    f = formulation_from_spec(tomllib.loads(PLANT_Y))[0]
    free = solve(Formulation(f.signal, f.outputs, f.objective), "ipopt", starts=2, seed=0)
    mu, my = free.signals["u"], free.signals["y"]
    assert periodic_move(mu).max() > 3.5 + 1e-3 or periodic_move(my).max() > 0.9 + 1e-3 \
        or np.any(np.abs(my).max(axis=0) > np.array([1.3, 0.75]) + 1e-3)
    assert info["objective"] == pytest.approx(crest_factor(y).max(), rel=1e-6)


def test_infeasible_design_exits_1_and_writes_files(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    # y has a fixed rms (fixed-power multisine, rms(y1) ~ 0.867): |y1| <= 0.88 needs CF(y1) <= 1.015, which the
    # pre-check cannot rule out (max >= rms holds) but no phase choice of these 2 x 10 lines reaches
    body = PLANT_Y.replace("max_abs = [1.3, 0.75]", "max_abs = 0.88").replace("starts = 2", "starts = 1")
    code, out = run(tmp_path, body, "--starts", "1")
    assert code == 1
    info = json.loads((out / "design.json").read_text())
    assert info["feasible"] is False and info["max_residual"] > info["tol"]
    header, data = read_csv(out)
    assert data.shape == (48, 6)
    y = data[:, 4:6]
    assert info["residuals"]["limit_abs_y.upper"] == pytest.approx(max(np.max(y - 0.88), 0.0), abs=1e-9)
    cap = capsys.readouterr()
    assert cap.out == ""  # one plain line on stderr: no summary, no Python warning
    lines = cap.err.strip().splitlines()
    worst = max(info["residuals"], key=info["residuals"].get)
    assert len(lines) == 1 and lines[0].startswith("crident design: infeasible: status ")
    assert f"largest residual {info['max_residual']:.3g} in {worst} (tol 1e-06)" in lines[0]


def test_help_via_subprocess() -> None:
    r = subprocess.run([sys.executable, "-m", "crident.cli", "design", "--help"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0
    for word in ("--out", "--solver", "--starts", "--seed", "--progress", "SPEC"):
        assert word in r.stdout


# ---------------------------------------------------------------------------------- the spec format
def test_docstring_example_is_table2_case3() -> None:
    block = S.__doc__.split("reads::\n", 1)[1].split("\nTables and keys", 1)[0]
    doc = tomllib.loads(textwrap.dedent(block))
    F, kw = formulation_from_spec(doc)
    assert F.name == "min CF(y)"
    assert kw == {"solver": "ipopt", "starts": 8, "seed": 0, "tol": 1e-6, "options": {"ipopt.max_iter": 3000}}
    L = F.signal.layout
    assert (L.Ns, L.T, L.channels, L.kind) == (210, 15.0, 2, "modified-zippered")
    desc = F.describe()["blocks"]
    assert [b["block"] for b in desc] == ["Multisine", "LinearSteadyState", "CrestFactor", "MoveLimit",
                                          "AmplitudeLimit", "MoveLimit"]
    assert desc[1]["plant"] == "model0" and desc[2]["signals"] == ["y"]
    assert [b.get("signal") for b in desc[3:]] == ["u", "y", "y"]
    assert {b.get("max_move", b.get("max_abs")) for b in desc[3:]} == {0.5}


def test_plant_elements_and_defaults() -> None:
    doc = tomllib.loads(PLANT_Y)
    del doc["objective"], doc["solver"], doc["limits"]
    F, kw = formulation_from_spec(doc)
    assert kw == {"solver": "auto", "starts": 1, "seed": 0, "options": {}, "tol": 1e-6}
    assert F.name == "min CF(u)" and F.signal.free == "phases"
    assert "predictor" in F.structure and F.publisher("y") is not None  # y is published when a plant is given
    doc["objective"] = {"kind": "peak", "signals": ["y", "u"]}
    F, _ = formulation_from_spec(doc)
    assert F.name == "min peak(u, y)"
    doc["objective"] = {"signals": ["u", "y"]}
    assert formulation_from_spec(doc)[0].name == "min max(CF(u), CF(y))"


def test_explicit_phases_give_the_first_start() -> None:
    doc = tomllib.loads(U_ONLY)
    doc["signal"]["phases"] = "schroeder"
    F, kw = formulation_from_spec(doc)
    from crident.signals.synthesis import schroeder_phases

    np.testing.assert_array_equal(kw["x0"]["u.phase"], schroeder_phases(F.signal.layout))


def test_malformed_toml_names_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = write(tmp_path, "[signal]\nlayout = \n", "broken")
    with pytest.raises(ValueError, match=r"broken\.toml.*not a valid TOML file.*line 2"):
        load_spec(p)
    assert main(["design", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "broken.toml" in err and "crident design: error" in err
    assert not (tmp_path / "o").exists()


def test_missing_file_exits_2(tmp_path: Path) -> None:
    assert main(["design", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2


def _edit(base: str, **changes: object) -> dict:
    doc = tomllib.loads(base)
    for path, value in changes.items():
        *head, last = path.split("__")
        d = doc
        for h in head:
            d = d[int(h)] if h.isdigit() else d.setdefault(h, {})
        if value is _DEL:
            del d[last]
        else:
            d[last] = value
    return doc


_DEL = object()

BAD_SPECS = [
    # unknown table / keys
    (dict(model={"x": 1}),
      r"^model: unknown table; allowed tables: plant, signal, objective, limits, solver"),
    (dict(plant__gain=2.0), r"^plant\.gain: unknown key"),
    (dict(signal__bogus=1), r"^signal\.bogus: unknown key"),
    (dict(objective__weights=[1, 2]), r"^objective\.weights: unknown key"),
    (dict(limits__0__max_abs=1.0), r"^limits\[0\]\.max_abs: unknown key; allowed: kind, signal, max$"),
    (dict(limits__1__max=1.0),
      r"^limits\[1\]\.max: unknown key; allowed: kind, signal, max_abs, lower, upper"),
    (dict(solver__threads=4), r"^solver\.threads: unknown key"),
    # unknown values
    (dict(limits__1__kind="moves"), r"^limits\[1\]\.kind: unknown kind 'moves'; allowed: move, amplitude$"),
    (dict(limits__0__kind=_DEL), r"^limits\[0\]\.kind: missing"),
    (dict(limits__0__signal="r"), r"^limits\[0\]\.signal: unknown value 'r'; allowed: u, y"),
    (dict(limits__0__max=_DEL), r"^limits\[0\]\.max: missing"),
    (dict(objective__kind="weyl"), r"^objective\.kind: unknown value 'weyl'; allowed: crest-factor, peak"),
    (dict(objective__signals=["z"]), r"^objective\.signals\[0\]: unknown value 'z'"),
    (dict(objective__signals=[]), r"^objective\.signals: must be a non-empty array"),
    (dict(objective__aggregate="mean"), r"^objective\.aggregate: unknown value 'mean'; allowed: max, sum"),
    (dict(objective__kind="peak"), r"^objective\.aggregate: applies only to kind 'crest-factor'"),
    # the spec layer checks only that solver.name is a string; the registry is checked at run time (CLI)
    (dict(solver__name=7), r"^solver\.name: must be a string, got integer 7"),
    (dict(signal__free="amplitudes"),
      r"^signal\.free: unknown value 'amplitudes'; allowed: phases, phases\+snow"),
    (dict(signal__free="snow"), r"^signal\.free: .*snow lines"),
    (dict(signal__layout="prbs"), r"^signal\.layout: 'prbs' has no phases to optimise"),
    (dict(signal__layout="spiral"), r"^signal: unknown layout 'spiral' for key 'layout'"),
    (dict(signal__delta=1, signal__gamma=2.0), r"^signal: key 'gamma' does not apply to layout 'zippered'"),
    (dict(signal__Ns=_DEL), r"^signal: layout 'zippered' needs the key 'Ns'"),
    (dict(plant__name="model9", plant__elements=_DEL), r"^plant\.name: unknown plant name 'model9'"),
    (dict(plant__name="model0"), r"^plant: give exactly one of plant\.name .* and plant\.elements"),
    (dict(plant__elements=[[[[1.0, -10.0, 0.0]]]]), r"^plant\.elements: tau in elements\[0\]\[0\]"),
    # wrong types
    (dict(signal__Ns=48.0), r"^signal\.Ns: must be an integer, got float 48\.0"),
    (dict(signal__T="2"), r"^signal\.T: must be a number, got string '2'"),
    (dict(signal__channels=True), r"^signal\.channels: must be an integer, got boolean"),
    (dict(signal__direction=1.0), r"^signal\.direction: must be an array"),
    (dict(signal__suppress=[1, "a"]), r"^signal\.suppress\[1\]: must be an integer"),
    (dict(signal__phases=0), r"^signal\.phases: must be a string"),
    (dict(plant=[1, 2]), r"^plant: must be a table"),
    (dict(plant__elements="model0"), r"^plant\.elements: must be an array"),
    (dict(plant__name=7, plant__elements=_DEL), r"^plant\.name: must be a string"),
    (dict(objective__signals=[1]), r"^objective\.signals\[0\]: must be a string"),
    (dict(limits__0__max="0.5"), r"^limits\[0\]\.max: must be a number or an array of numbers"),
    (dict(limits__0__max=[1.0, 2.0, 3.0]),
      r"^limits\[0\]\.max: must be a scalar or one value per channel \(2\)"),
    (dict(limits__0__max=-1.0), r"^limits\[0\]\.max: must be >= 0"),
    (dict(limits__1__max_abs=[1.0, "x"]), r"^limits\[1\]\.max_abs\[1\]: must be a number"),
    (dict(limits__1__max_abs=_DEL, limits__1__lower=1.0, limits__1__upper=0.0), r"^limits\[1\]: .*lower"),
    (dict(limits__1__max_abs=_DEL), r"^limits\[1\]\.max_abs: missing"),
    (dict(limits={"kind": "move"}), r"^limits: must be an array of tables"),
    (dict(solver__starts=0), r"^solver\.starts: must be >= 1"),
    (dict(solver__starts=1.5), r"^solver\.starts: must be an integer"),
    (dict(solver__seed="0"), r"^solver\.seed: must be an integer"),
    (dict(solver__tol=0.0), r"^solver\.tol: must be > 0"),
    (dict(solver__options=3), r"^solver\.options: must be a table"),
    # y without a plant, plant/signal mismatch, repeated limit
    (dict(plant=_DEL), r"^objective\.signals: 'y' needs a \[plant\] table"),
    (dict(plant=_DEL, objective__signals=["u"]), r"^limits\[1\]\.signal: a limit on 'y' needs a \[plant\]"),
    (dict(signal__channels=3, signal__Ns=64),
      r"^plant: the plant has 2 input\(s\) but \[signal\] has 3 channel\(s\)"),
    (dict(plant__elements=[[[[1.0, 10.0, 0.0]]]]),
      r"^plant: the plant has 1 input\(s\) but \[signal\] has 2"),
    (dict(limits__2__signal="u"),
      r"^limits\[2\]: a second move limit on 'u' \(limits\[0\] already sets one\)"),
    (dict(signal=_DEL), r"^signal: the spec needs a \[signal\] table"),
]


@pytest.mark.parametrize(("changes", "pattern"), BAD_SPECS, ids=[p for _, p in BAD_SPECS])
def test_bad_spec_names_the_key(changes: dict, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        formulation_from_spec(_edit(PLANT_Y, **changes))


def test_bad_spec_via_cli_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = PLANT_Y.replace('kind = "amplitude"', 'kind = "moves"')
    code, out = run(tmp_path, body)
    assert code == 2 and not out.exists()
    assert "limits[1].kind: unknown kind 'moves'; allowed: move, amplitude" in capsys.readouterr().err


def test_solver_that_refuses_the_model_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out = run(tmp_path, PLANT_Y, "--solver", "polya")
    assert code == 2 and not out.exists()
    assert "polya" in capsys.readouterr().err


def test_prbs_via_cli_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    body = '[signal]\nlayout = "prbs"\nT = 1.0\nnr = 5\nswitch = 1\n'
    assert run(tmp_path, body)[0] == 2
    assert "signal.layout: 'prbs' has no phases to optimise" in capsys.readouterr().err
