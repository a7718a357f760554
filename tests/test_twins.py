"""The single implementations that replaced logical twins (issue #7) against independent formulas.

* the line synthesis (:func:`crident.signals.layout.line_spectrum` / ``synthesize_lines``), used by
  :meth:`Layout.synthesize`, :meth:`Layout.spectrum` and the numpy realisation of the formulations,
  against a direct sum of cosines;
* the crest factor (:func:`crident.signals.metrics.crest_factors`), used by ``crest_factor``, the
  :class:`CrestFactor` block, the Pólya driver and the Pólya backend, against signals whose crest factor
  is known in closed form, with one zero-power rule (``nan``);
* the block ports declared as class attributes, and the one pack/unpack of a flat decision vector.
"""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations import algebra
from crident.formulations import blocks as B
from crident.formulations.algebra import NumpyOps, VariableVector, pack_values, unpack_values
from crident.formulations.core import Formulation
from crident.plants import model0
from crident.solvers import polya, polya_backend
from crident.solvers.conic import ConicData

from crident.errors import InputError
from crident.signals import metrics
from crident.signals.layout import Layout, Line, line_spectrum, synthesize_lines


def direct_cosines(indices: np.ndarray, Ns: int, coef: np.ndarray) -> np.ndarray:
    """``x_c(k) = sum_l |coef_lc| cos(2 pi i_l k / Ns + arg coef_lc)``, term by term (no FFT)."""
    k = np.arange(Ns)[:, None]
    out = np.zeros((Ns, coef.shape[1]))
    for i, row in zip(indices, coef, strict=True):
        out += np.abs(row)[None, :] * np.cos(2.0 * np.pi * i * k / Ns + np.angle(row)[None, :])
    return out


def custom_layout() -> Layout:
    """Shared bins, a line on two channels with offsets, a snow line."""
    lines = (
        Line(1, "primary", (0,), (1.0,), (0.0,)),
        Line(3, "primary", (0,), (0.7,), (0.4,)),
        Line(3, "secondary", (0, 1), (0.3, 1.2), (-1.0, 2.0)),
        Line(5, "correlated", (0, 1), (0.5, 0.9), (0.0, np.pi / 3)),
        Line(7, "snow", (1,), (0.6,), (np.pi,), bounds=(0.0, 2.0)),
    )
    return Layout(Ns=18, T=2.0, channels=2, lines=lines)


# ------------------------------------------------------------------------------------- synthesis
def test_synthesize_lines_is_the_direct_cosine_sum_with_shared_and_nyquist_bins() -> None:
    rng = np.random.default_rng(11)
    Ns = 20
    idx = np.array([1, 4, 4, 7, 10])  # two lines on bin 4, one on the Nyquist bin 10
    coef = rng.normal(size=(5, 3)) + 1j * rng.normal(size=(5, 3))
    want = direct_cosines(idx, Ns, coef)
    np.testing.assert_allclose(synthesize_lines(idx, Ns, coef), want, rtol=0, atol=1e-13)
    # the half spectrum is the rfft of the samples
    np.testing.assert_allclose(line_spectrum(idx, Ns, coef), np.fft.rfft(want, axis=0), rtol=0, atol=1e-12)


def test_layout_synthesis_is_the_direct_sum_of_its_lines() -> None:
    L = custom_layout()
    rng = np.random.default_rng(5)
    phases = rng.uniform(0, 2 * np.pi, L.n_lines)
    scales = np.array([1.0, 1.0, 1.0, 1.0, 0.37])
    k = np.arange(L.Ns)
    want = np.zeros((L.Ns, L.channels))
    for ln, ph, a in zip(L.lines, phases, scales, strict=True):
        for c, amp, off in zip(ln.channels, ln.amplitude, ln.offset, strict=True):
            want[:, c] += a * amp * np.cos(2 * np.pi * ln.index * k * L.T / (L.Ns * L.T) + ph + off)
    np.testing.assert_allclose(L.synthesize(phases, scales), want, rtol=0, atol=1e-13)
    np.testing.assert_allclose(L.spectrum(phases, scales), np.fft.rfft(want, axis=0), rtol=0, atol=1e-12)


def test_formulations_synthesise_through_the_signal_layer() -> None:
    # one implementation: the formulations' names are the signal layer's functions
    assert algebra.synthesize_lines is synthesize_lines
    assert B.synthesize_lines is synthesize_lines
    # and a Multisine evaluated by the numpy realisation is the layout's own synthesis
    L = custom_layout()
    phases = np.random.default_rng(2).uniform(0, 2 * np.pi, L.n_lines)
    f = Formulation(signal=B.Multisine(L, phases=phases), objective=B.CrestFactor(("u",)))
    ev = f.evaluate({"u.phase": phases, "objective.t": np.array([3.0])})
    np.testing.assert_allclose(ev.signals["u"], L.synthesize(phases), rtol=0, atol=1e-13)
    np.testing.assert_allclose(NumpyOps().synthesize(f.signal._form.with_w(np.concatenate(
        [L.initial_scales() * np.cos(phases), L.initial_scales() * np.sin(phases)]))), L.synthesize(phases),
        rtol=0, atol=1e-13)


@pytest.mark.parametrize(
    "indices, coef, match",
    [
        ([0, 2], np.ones((2, 1)), "indices must lie on 1 <= i <= Ns/2"),
        ([2, 9], np.ones((2, 1)), "indices must lie on 1 <= i <= Ns/2"),
        ([1.5], np.ones((1, 1)), "indices must be a 1-D array of integer"),
        ([1, 2], np.ones((3, 1)), r"coef must have shape \(n_lines=2, channels\)"),
    ],
)
def test_synthesize_lines_refuses_bad_input(indices: list, coef: np.ndarray, match: str) -> None:
    with pytest.raises(InputError, match=match):
        synthesize_lines(indices, 16, coef)


# ----------------------------------------------------------------------------------- crest factor
def known_signals(N: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Columns with a closed-form crest factor: a cosine (sqrt 2), a square wave (1), a single pulse
    (sqrt N), a cosine plus an offset ``b`` (``(1 + b) / sqrt(b^2 + 1/2)``), all zeros (nan)."""
    k = np.arange(N)
    b = 0.5
    pulse = np.zeros(N)
    pulse[7] = -3.0
    X = np.column_stack([2.5 * np.cos(2 * np.pi * 3 * k / N), np.where(k % 8 < 4, 1.0, -1.0), pulse,
                         np.cos(2 * np.pi * k / N) + b, np.zeros(N)])
    want = np.array([np.sqrt(2.0), 1.0, np.sqrt(N), (1.0 + b) / np.sqrt(b * b + 0.5), np.nan])
    return X, want


def test_crest_factors_of_known_signals() -> None:
    X, want = known_signals()
    np.testing.assert_allclose(metrics.crest_factors(X), want, rtol=1e-14)
    np.testing.assert_allclose(metrics.crest_factor(X), want, rtol=1e-14)
    assert metrics.crest_factor(X[:, 0]) == pytest.approx(np.sqrt(2.0), rel=1e-14)
    assert np.isnan(metrics.crest_factor(X[:, 4]))  # the zero-power rule
    with pytest.raises(InputError, match="x must be finite"):
        metrics.crest_factor(np.array([1.0, np.nan]))
    assert np.isnan(metrics.crest_factors(np.array([1.0, np.nan]))[0])  # unchecked: NaN propagates


def test_every_crest_factor_is_the_one_function() -> None:
    X, want = known_signals()
    assert polya.crest_factors is metrics.crest_factors
    np.testing.assert_allclose(polya.crest_factors(X), want, rtol=1e-14)
    # the block: targets in signal order, a channel selection, the same nan for the zero channel
    obj = B.CrestFactor(("u", "y"), channels={"y": [4, 0]})
    sig = {"u": X[:, :3], "y": X}
    np.testing.assert_allclose(obj.crest_factors(sig), [*want[:3], want[4], want[0]], rtol=1e-14)
    assert np.isnan(obj.objective_value(sig))  # an undefined crest factor is not hidden
    both = B.CrestFactor(("u", "y"))
    assert both.objective_value({"u": X[:, :3], "y": X[:, [3, 1]]}) == pytest.approx(np.sqrt(64.0), rel=1e-14)
    assert B.CrestFactor(("u", "y"), aggregate="sum").objective_value({"u": X[:, :2], "y": X[:, [3]]}) == (
        pytest.approx(np.sqrt(2.0) + 1.0 + 1.5 / np.sqrt(0.75), rel=1e-14))
    # the Pólya backend reads the formulation's objective block
    L = Layout(Ns=64, T=1.0, channels=1, lines=(Line(3, "primary", (0,), (2.5,), (0.0,)),))
    f = Formulation(signal=B.Multisine(L), objective=obj)
    np.testing.assert_allclose(polya_backend._cf_targets(f, sig), obj.crest_factors(sig), rtol=0, atol=0)
    with pytest.raises(InputError, match="declares .min-max. and .crest-factor., got PeakAmplitude"):
        polya_backend._cf_targets(Formulation(signal=B.Multisine(L), objective=B.PeakAmplitude(("u",))), sig)


def test_crest_factor_start_of_a_zero_channel_is_the_bound() -> None:
    """With a target channel of zero power the epigraph variable starts at its bound 1 (not nan)."""
    L = Layout(Ns=32, T=1.0, channels=2, lines=(Line(1, "primary", (0,), (1.0,), (0.0,)),
                                                 Line(2, "snow", (1,), (1.0,), (0.0,), bounds=(0.0, 1.0))))
    f = Formulation(signal=B.Multisine(L, free="phases+snow"), objective=B.CrestFactor(("u",), aggregate="sum"))
    ctx = f.build(NumpyOps(), values={"u.phase": np.zeros(2), "u.scale": np.zeros(1)}, rng=np.random.default_rng(0))
    t0 = np.asarray(ctx.var_expr["objective.t"]).reshape(-1)
    np.testing.assert_allclose(t0, [np.sqrt(2.0), 1.0], rtol=1e-14)


# ------------------------------------------------------------------------------------- ports
def test_ports_declared_as_class_attributes() -> None:
    P = model0()
    lss = B.LinearSteadyState(P, input="v", name="z")
    assert (lss.reads, lss.publishes) == (("v",), ("z",))
    assert lss.structure == frozenset({"smooth", "linear", "predictor", "line-coefficients"})
    g = B.Gain(np.eye(2), input="a", name="b")
    assert (g.reads, g.publishes, g.structure) == (("a",), ("b",), lss.structure)
    r = B.Recursion(lambda ops, y, u: u[0], outputs=1, input="q", name="w")
    assert (r.reads, r.publishes, r.structure) == (("q",), ("w",), frozenset({"smooth", "predictor"}))
    cf = B.CrestFactor(("u", "y"))
    assert (cf.reads, cf.publishes) == (("u", "y"), ())
    assert cf.structure == frozenset({"smooth", "min-max", "crest-factor", "objective"})
    assert B.PeakAmplitude(("y",)).reads == ("y",) and "linear" in B.PeakAmplitude().structure
    assert B.LpCrestFactor(("u", "e")).reads == ("u", "e")
    for lim in (B.AmplitudeLimit("x", max_abs=1.0), B.MoveLimit("x", 0.5)):
        assert (lim.reads, lim.publishes, lim.structure) == (("x",), (), frozenset({"smooth", "linear", "limits"}))
    ms = B.Multisine(custom_layout(), name="r")
    assert (ms.reads, ms.publishes) == ((), ("r",))


# --------------------------------------------------------------------------------- pack / unpack
def test_pack_and_unpack_are_one_pair() -> None:
    layout = [("a", 0, 2), ("b.c", 2, 3)]
    values = {"a": np.array([1.0, -2.0]), "b.c": np.array([[3.0], [4.0], [5.0]])}
    x = pack_values(layout, 6, values)
    np.testing.assert_array_equal(x, [1.0, -2.0, 3.0, 4.0, 5.0, 0.0])
    back = unpack_values(layout, x)
    np.testing.assert_array_equal(back["b.c"], [3.0, 4.0, 5.0])
    back["a"][0] = 99.0  # copies, not views
    assert x[0] == 1.0
    with pytest.raises(InputError, match="x must have 6 entries"):
        unpack_values(layout, x[:5], 6)
    vec = VariableVector(layout, np.zeros(5), np.ones(5), [])
    np.testing.assert_array_equal(vec.pack(values), x[:5])
    data = ConicData(P=None, q=np.zeros(5), offset=0.0, A=None, b=np.zeros(0), cones=[], layout=layout,  # type: ignore[arg-type]
                     lbx=np.zeros(5), ubx=np.ones(5))
    np.testing.assert_array_equal(data.pack(values), vec.pack(values))
    assert {k: v.tolist() for k, v in data.unpack(x[:5]).items()} == {k: v.tolist() for k, v in
                                                                       vec.unpack(x[:5]).items()}
    with pytest.raises(InputError, match="x must have 5 entries"):
        data.unpack(x)
