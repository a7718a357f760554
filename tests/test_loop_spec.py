"""Closed-loop designs in TOML specs ([loop]): the same design as the model written in Python, bit for bit."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from crident.formulations.controllers import StaticGain, pi_with_decoupler
from crident.formulations.spec import formulation_from_spec, schema_text
from crident.plants import model0

import crident.control  # noqa: F401  (registers [loop.controller] kind "mpc")
from crident import formulations as F
from crident import solvers
from crident.control import MPC
from crident.errors import InputError
from crident.signals import layouts
from crident.systems import DiscreteSS

T, NS, NSL = 15.0, 40, 5

PI_SPEC = """
[plant]
name = "model0"

[signal]
layout = "zippered"
channels = 2
Ns = 40
T = 15.0
ns = 5
na = 5
snow = [0.0, 2.0]
amplitude = 0.1
free = "phases+snow"

[loop]                              # the multisine is the loop's reference r
decoupler = "steady-state"          # D = K^-1 diag(K), (2.132)

[loop.controller]
kind = "pi"
lambda = 25.0
tau = 75.0

[objective]
signals = ["u", "y"]
lift_rms = true

[[limits]]
kind = "move"
signal = "u"
max = 0.5

[[limits]]
kind = "amplitude"
signal = "y"
max_abs = 0.5

[solver]
name = "ipopt"
seed = 3
"""


def _same(a: solvers.Result, b: solvers.Result) -> None:
    assert a.ok and b.ok
    assert a.values.keys() == b.values.keys() and a.signals.keys() == b.signals.keys()
    for k in a.values:
        assert np.array_equal(a.values[k], b.values[k]), k
    for k in a.signals:
        assert np.array_equal(a.signals[k], b.signals[k]), k
    assert a.objective == b.objective and a.iterations == b.iterations


def test_pi_loop_spec_gives_the_python_design_bitwise() -> None:
    f, kw = formulation_from_spec(tomllib.loads(PI_SPEC))
    P = model0()
    C, D = pi_with_decoupler(P, lam=25.0, tau=75.0, T=T)
    lay = layouts.zippered(2, NS, T, NSL, na=NSL, snow=(0.0, 2.0), amplitude=0.1)
    py = F.Formulation(blocks=[F.Multisine(lay, free="phases+snow", name="r"), F.ClosedLoop(P, C, D, lift=True),
                               F.CrestFactor(("u", "y"), lift_rms=True),
                               F.MoveLimit("u", 0.5), F.AmplitudeLimit("y", max_abs=0.5)],
                       name=f.name, lift=False)
    assert kw == {"solver": "ipopt", "starts": 1, "seed": 3, "options": {}, "tol": 1e-6}
    a, b = solvers.solve(f, **kw), solvers.solve(py, **kw)
    _same(a, b)
    assert set(a.signals) == {"r", "u", "y", "e"}
    # the loop holds: u and y are the closed-loop steady state of the designed reference
    Gu, Gy = F.ClosedLoop(P, C, D).gains(F.Multisine(lay, name="r")._form)
    R = np.fft.fft(a.signals["r"], axis=0)[lay.indices]
    Y = np.fft.fft(a.signals["y"], axis=0)[lay.indices]
    np.testing.assert_allclose(Y, np.einsum("lij,lj->li", Gy, R), atol=1e-8 * np.abs(Y).max())


def test_mpc_loop_spec_gives_the_python_design_bitwise() -> None:
    spec = tomllib.loads(PI_SPEC)
    spec["signal"].update(free="phases")
    for k in ("na", "snow"):
        del spec["signal"][k]
    spec["objective"].pop("lift_rms")
    spec["loop"] = {"controller": {"kind": "mpc", "PH": 20, "MH": 3, "Ywt": 1.0, "Uwt": [0.5, 0.5]}}
    f, kw = formulation_from_spec(spec)
    P = model0()
    C = MPC(P, T, PH=20, MH=3, Ywt=np.ones(2), Uwt=np.full(2, 0.5)).as_linear_controller()
    lay = layouts.zippered(2, NS, T, NSL, amplitude=0.1)
    py = F.Formulation(F.Multisine(lay, free="phases", name="r"), [F.ClosedLoop(P, C, None, lift=True)],
                       F.CrestFactor(("u", "y")), [F.MoveLimit("u", 0.5), F.AmplitudeLimit("y", max_abs=0.5)],
                       name=f.name, lift=False)
    _same(solvers.solve(f, **kw), solvers.solve(py, **kw))


def test_state_space_plant_and_matrix_decoupler_build_the_same_loop() -> None:
    P = model0()
    A, B, C, D = P.discretize(T)
    ss = DiscreteSS(A, B, C, D, T)
    np.testing.assert_allclose(ss.gain(), P.gain(), rtol=1e-9, atol=1e-12)
    spec = tomllib.loads(PI_SPEC)
    Dss = np.linalg.solve(P.gain(), np.diag(np.diag(P.gain())))
    spec["plant"] = {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()}
    spec["loop"]["decoupler"] = Dss.tolist()
    f, _ = formulation_from_spec(spec)
    loop = next(b for b in f.blocks if isinstance(b, F.ClosedLoop))
    assert isinstance(loop.plant, DiscreteSS) and isinstance(loop.decoupler, StaticGain)
    form = next(b for b in f.blocks if isinstance(b, F.Multisine))._form
    Cpi, Dpi = pi_with_decoupler(P, lam=25.0, tau=75.0, T=T)
    Gu_ref, Gy_ref = F.ClosedLoop(P, Cpi, Dpi).gains(form)
    Gu, Gy = loop.gains(form)
    np.testing.assert_allclose(Gy, Gy_ref, rtol=0, atol=1e-9 * np.abs(Gy_ref).max())
    np.testing.assert_allclose(Gu, Gu_ref, rtol=0, atol=1e-9 * np.abs(Gu_ref).max())


@pytest.mark.parametrize(("edit", "pattern"), [
    (lambda s: s["loop"].update(decoupling="none"), r"^loop\.decoupling: unknown key"),
    (lambda s: s["loop"].update(decoupler="full"), r"^loop\.decoupler: unknown value 'full'"),
    (lambda s: s["loop"].update(decoupler=[[1.0, 0.0]]), r"^loop\.decoupler: must have one row per plant input \(2\)"),
    (lambda s: s["loop"].pop("controller"), r"^loop\.controller: missing"),
    (lambda s: s["loop"]["controller"].update(kind="lqg"), r"^loop\.controller\.kind: unknown kind 'lqg'; allowed: pi"),
    (lambda s: s["loop"]["controller"].pop("kind"), r"^loop\.controller\.kind: missing"),
    (lambda s: s["loop"]["controller"].update(Kc=[1.0, 1.0]), r"^loop\.controller: give exactly one of Kc"),
    (lambda s: s["loop"]["controller"].update(tauu=1.0), r"^loop\.controller\.tauu: unknown key"),
    (lambda s: s["loop"]["controller"].update(tau=-1.0), r"^loop\.controller\.tau: must be > 0"),
    (lambda s: s["loop"]["controller"].update(tuning="fast"), r"^loop\.controller\.tuning: unknown value 'fast'"),
    (lambda s: s["loop"].update(controller={"kind": "pi", "Kc": [1.0, 2.0, 3.0], "tau": 75.0}),
     r"^loop\.controller\.Kc: must be a scalar or one value per channel \(2\)"),
    (lambda s: s["loop"].update(controller={"kind": "pi", "Kc": 50.0, "tau": 75.0}),
     r"^loop: the closed loop is not stable"),
    (lambda s: s["loop"].update(controller={"kind": "mpc", "PH": 5, "MH": 2, "Uwt": 0.1, "u_max": 1.0}),
     r"^loop\.controller\.u_max: .*constrained MPC"),
    (lambda s: s["loop"].update(controller={"kind": "mpc", "PH": 2, "MH": 5, "Uwt": 0.1}),
     r"^loop\.controller: MH \(move horizon\) must be <= PH"),
    (lambda s: s["loop"].update(controller={"kind": "mpc", "PH": 5, "MH": 2}), r"^loop\.controller\.Uwt: missing"),
    (lambda s: s.pop("plant"), r"^loop: a closed-loop design needs the \[plant\] table"),
    (lambda s: s.update(signal={"layout": "flat", "channels": 1, "Ns": 40, "T": 15.0, "ns": 5}),
     r"^plant: the loop's plant has 2 output\(s\) but \[signal\] \(the reference r\) has 1"),
    (lambda s: s.update(export={"signal": "x"}),
     r"^export\.signal: unknown value 'x'; allowed: u, y, r, e"),
])
def test_loop_spec_refusals_name_the_key(edit, pattern: str) -> None:
    spec = tomllib.loads(PI_SPEC)
    edit(spec)
    with pytest.raises(InputError, match=pattern):
        formulation_from_spec(spec)


def test_schema_text_lists_the_loop_and_its_controllers() -> None:
    text = schema_text()
    assert "[loop]" in text and "[loop.controller]" in text and "[export]" in text
    assert "kind = 'pi'" in text and "kind = 'mpc'" in text and "lambda (number" in text
