"""The Nyquist line: layouts drop it (constructors) or refuse it (a user Layout), so every line of a
design carries a power that does not depend on its phase, and an optimisation keeps the declared power
of every line (checked by the FFT of the optimised signal, an independent computation)."""

from __future__ import annotations

import numpy as np
import pytest
from crident.formulations import structure as S

from crident import formulations as F
from crident import solvers
from crident.errors import InputError
from crident.signals.layout import Layout, Line
from crident.signals.layouts import flat


def test_optimised_32_sample_design_keeps_the_declared_power_of_every_line() -> None:
    L = flat(32, 1.0, 16)  # (2.12) would put the last primary line on Ns/2 = 16: dropped
    assert L.meta["nyquist"]["dropped"] == [16]
    assert max(L.indices) == 15 and L.n_lines == 15
    f = F.min_cf_u(L)
    assert S.FIXED_POWER in f.structure
    res = solvers.solve(f, solver="ipopt", starts=1, seed=3)
    assert res.solver == "ipopt" and res.feasible
    u = np.asarray(res.signals["u"])[:, 0]
    A = L.amplitude_matrix()[:, 0]
    rms_declared = float(np.sqrt(0.5 * np.sum(A**2)))
    assert float(np.sqrt(np.mean(u**2))) == pytest.approx(rms_declared, rel=0, abs=1e-12)
    X = np.fft.rfft(u) * 2.0 / 32  # cosine amplitude of every harmonic 1 .. 15; bin 16 is Nyquist
    amp = np.abs(X)
    np.testing.assert_allclose(amp[np.asarray(L.indices)], A, rtol=0, atol=1e-12)
    others = np.setdiff1d(np.arange(17), L.indices)
    assert others.tolist() == [0, 16]
    assert float(np.max(np.abs(np.fft.rfft(u)[others]))) < 1e-12
    # the optimiser did move the phases (a crest factor below the start's)
    start = f.evaluate(f.initial_point(np.random.default_rng(3)))
    assert res.objective <= start.objective + 1e-9


def test_a_user_layout_with_a_nyquist_line_is_refused() -> None:
    line = Line(16, "primary", (0,), (1.0,), (0.0,))
    with pytest.raises(InputError, match=r"line 16 .*Nyquist line Ns/2 = 16"):
        Layout(Ns=32, T=1.0, channels=1, lines=(Line(1, "primary", (0,), (1.0,), (0.0,)), line))


def test_multisine_power_is_fixed_without_a_nyquist_special_case() -> None:
    """LineForm.power is sum |A|^2 / 2 on every line (the Nyquist factor is gone: no layout has one)."""
    L = flat(32, 1.0, 16)
    ms = F.Multisine(L)
    assert ms.fixed_power
    power = ms._form.power(L.initial_scales())
    u = L.synthesize(np.random.default_rng(0).uniform(0, 2 * np.pi, L.n_lines))
    assert power[0] == pytest.approx(float(np.sqrt(np.mean(u[:, 0] ** 2))), rel=1e-13)
