"""Small monitoring session specs shared by the monitoring tests and the benchmark (quick: tiny Ns, few cycles)."""

from __future__ import annotations

SISO = """
[session]
name = "siso-quick"
T = 1.0
seed = 3
plots = false

[plant]
name = "siso_table10"
noise_variance = 0.001

[controller]
kind = "mpc"
PH = 20
MH = 3
Ywt = [1.0]
Uwt = [0.1]

[weight]
kind = "4.6"
Mp = 2.0
wB = 0.1

[fit]
kind = "arx"
order = [1, 1, 1]

[[stages]]
name = "s1"
max_cycles = 4
skip_cycles = 1
[stages.signal]
layout = "flat"
Ns = 32
T = 1.0
ns = 5

[[stages]]
name = "s2"
kind = "closed"
max_cycles = 3
skip_cycles = 1
[stages.signal]
layout = "flat"
Ns = 32
T = 1.0
ns = 5
amplitude = 0.2
"""
"""Table 10's plant 1/(10 s + 1), Mp = 2, w_B = 0.1: an open-loop stage, then a closed-loop one."""

JS = """
[session]
name = "js-quick"
T = 8.0
seed = 5
plots = false

[plant]
name = "jacobsen_skogestad"
noise_variance = 0.001

[controller]
kind = "mpc"
PH = 35
MH = 5
Ywt = [1.0, 1.0]
Uwt = [0.05, 0.03]

[weight]
kind = "4.116"

[fit]
kind = "arx"
order = [2, 2, 1]

[[stages]]
name = "z1"
max_cycles = 3
skip_cycles = 1
uwt_scale = 0.5
[stages.signal]
layout = "zippered"
channels = 2
Ns = 40
T = 8.0
ns = 5
amplitude = 0.4

[[stages]]
name = "z2"
max_cycles = 3
skip_cycles = 1
uwt_scale = 0.3
[stages.signal]
layout = "zippered"
channels = 2
Ns = 40
T = 8.0
ns = 5
amplitude = 4.0
"""
"""Jacobsen-Skogestad with T = 8 min, output noise variance 0.001, MPC PH 35, MH 5, W_p of (4.116): two zippered
open-loop stages."""

JS_SPA = JS.replace('uwt_scale = 0.5\n', 'uwt_scale = 0.5\nlags = 12\n', 1) + """
[estimator]
method = "spa"
level = 0.95
lags = 16
"""
"""The :data:`JS` session with the spectral-analysis estimator: 12 lags at stage z1, the session's 16 at z2."""
