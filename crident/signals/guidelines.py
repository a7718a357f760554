"""Design guidelines for multisine (zippered, shifted) and PRBS input signals (thesis Chapter 2).

From *a priori* dominant time constants ``tau_L <= tau_H`` (minutes) and the user factors ``alpha``
(closed-loop speed-up) and ``beta`` (settling-time factor) the excitation band is (2.7)

.. math::  \\omega_* = 1 / (\\beta \\tau_H) \\le \\omega \\le \\omega^* = \\alpha / \\tau_L ,

(``w_low`` and ``w_high`` here, rad/min).  The guidelines translate this band into the number of
harmonic lines per channel ``ns``, the sampling time ``T`` (min) and the period ``Ns`` (samples):

* **zippered** multisine, eqs. (2.38)-(2.45) with the iteration of Figure 12 -- every channel has its
  own interleaved grid, so the band must hold ``m`` times as many lines;
* **shifted** multisine, eqs. (2.93)-(2.101) -- all channels share one grid (the inequalities are
  those of the zippered design with ``m`` replaced by 1), channel ``j`` is the base channel delayed by
  ``(j-1) D`` samples with ``D = Ns/m`` (2.93), and the delay must exceed the settling time,
  ``D >= 1/(w_low T)`` (2.94), i.e. ``Ns >= m/(w_low T)`` (2.95)-(2.97).  Note that this last bound
  has no ``2 pi``; it binds only when ``m > 2 pi (1 + delta)``, which is also when the second term
  of (2.99), ``ns + delta >= m/(2 pi) w_high/w_low``, takes over from the first;
* **PRBS**, eqs. (2.83)-(2.88): switching time ``T_sw <= 2.8 tau_L/alpha`` (an integer multiple of
  ``T``), shift ``D >= 5 tau_H/T_sw`` switching intervals and register length ``nr`` with
  ``2**nr - 1 >= max(2 pi beta tau_H/T_sw, m D)``.

Selection rules (documented here because the thesis leaves them to the user)
---------------------------------------------------------------------------
Multisine, ``T`` given, ``Ns`` free -- *the shortest feasible design*: the smallest ``Ns`` and, for
that ``Ns``, the smallest ``ns``.  It is found by the Figure-12 iteration: start from the smallest
``ns`` allowed by (2.42) [(2.99)] and by (2.43) [(2.100)] for this ``T``; take the smallest admissible
``Ns`` above the lower bounds of (2.44) [(2.96)]; if it exceeds the upper bound of (2.44), raise ``ns``
to the lower bound of (2.45) for that ``Ns`` (at least by one) and repeat.  Because the lower bound
on ``Ns`` grows with ``ns`` and every feasible design satisfies (2.45), this never skips the optimum.
An automatically chosen ``Ns`` is rounded up to an even number for the zippered design (so that the
grid ``w_i = 2 pi i/(Ns T)``, ``i = 1..Ns/2``, of (2.8) is complete) and to a multiple of
``lcm(2, m)`` for the shifted design (also making ``D = Ns/m`` an integer).  This rule reproduces
every thesis choice listed in the tests; the "even" rounding is needed for the Weischedel-McAvoy
(377 -> 378) and Jacobsen-Skogestad stage 1 (915 -> 916) lengths, and rounding to multiples of
``2m`` would contradict Model0 (210), Shell (698) and Weischedel-McAvoy (378).

Multisine, ``T`` not given -- ``T`` is the largest value allowed by (2.43) [(2.100)] at the smallest
``ns`` of (2.42) [(2.99)] (a larger ``T`` gives a smaller ``Ns``), rounded **down** to the coarsest
decimal grid (one significant digit, else two, ...) that still satisfies every bound; e.g. 31.4 min
becomes 30 min.  If ``Ns`` is fixed too, ``ns`` is the smallest value for which some ``T`` satisfies
(2.43)-(2.44) and ``T`` is the largest such value, rounded down the same way.

Multisine, ``Ns`` fixed and ``T`` given -- ``ns`` is the smallest value meeting (2.42)-(2.44).

PRBS -- ``T_sw`` is the *largest* multiple of ``T`` allowed by (2.84) and ``nr`` the smallest register
satisfying (2.88), as the thesis does for the Shell fractionator (``T_sw = 64`` min, ``nr = 5``, 496
samples).  This is not always the shortest PRBS in samples (for Shell, ``T_sw = 48`` gives 31 x 12 =
372 samples) -- the thesis' choice favours the longest switching time.  Without ``T``, ``T = T_sw``
is the (2.84) bound rounded down to the decimal grid.  The reported shift ``D`` (samples) is
``ceil(Ns/m)``, the equal spacing of Table 1 (``D = 248`` for Shell with ``m = 2``, which is 15.5
switching intervals: the thesis does not keep ``D`` a multiple of ``T_sw`` in practice) and of
Figure 22 (``D = 166 = ceil(496/3)`` for ``m = 3``); (2.85) is checked for it.

Every design carries the list of its inequalities, each as ``lhs <= rhs`` with both sides evaluated.

Limits (shared with the generators, :mod:`crident.signals.limits`): every design also reports
``(limit) Ns <= 2**31`` (:data:`~crident.signals.limits.NS_MAX`) and a PRBS design
``(limit) nr <= 31`` (:data:`~crident.signals.prbs.NR_GEN_MAX`, the longest register whose period fits
``NS_MAX``), so a design this module returns is one the layouts and :func:`~crident.signals.prbs.prbs_signal`
accept.  A request that needs more is refused before any large integer loop: an
:class:`InfeasibleDesignError` (an :class:`~crident.errors.InputError`) that names the inequality, or the
parameters, and the estimate (e.g. ``Ns >= 3.2e+305 ... exceeds the largest supported period 2**31
samples``).  The band itself must lie in ``1e-290 <= w_low <= w_high <= 1e300`` rad/min so that ``T``,
``Ns T`` and every inequality stay finite floats (time constants near ``1e308`` minutes are refused
with the parameters named; ``tau = 1e-300`` still gives a correct design).

Thesis slips (see the tests): the bandwidth quoted for Model0 in Section 4.1 (0.0167, 0.40) is the
Weischedel-McAvoy one -- ``tau = 75``, ``alpha = 7.5``, ``beta = 3.33`` give 0.0040 and 0.10 -- and
Table 11 lists ``beta = 2`` for Jacobsen-Skogestad stage 2 while its ``w_low = 0.0031`` (and its
``Ns = 500``, ``ns = 43``) need ``beta = 3``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

from crident.errors import InputError, require_choice, require_int
from crident.signals.limits import NS_MAX
from crident.signals.prbs import NR_GEN_MAX

KINDS = ("zippered", "shifted", "prbs")
"""Signal families with a design guideline."""

_RTOL = 1e-9
"""Relative tolerance of the inequality checks and of the integer roundings (guards float noise such
as ``0.4 * 60 = 24.000000000000004`` in the Weischedel-McAvoy ratio)."""

PRBS_SWITCH_FACTOR = 2.8
"""``T_sw <= 2.8 tau_L / alpha`` (2.84), after Gaikwad and Rivera (1996)."""

PRBS_SHIFT_FACTOR = 5.0
"""``D >= 5 tau_H / T_sw`` (2.85): five dominant time constants of settling between channels."""


W_MIN = 1e-290
"""Smallest supported band edge ``w_low``, rad/min (keeps ``T <= pi/w_high`` and ``Ns T`` finite)."""

W_MAX = 1e300
"""Largest supported band edge ``w_high``, rad/min."""


class InfeasibleDesignError(InputError):
    """No design satisfies the guideline inequalities; the message names the violated inequality.

    An :class:`~crident.errors.InputError` (hence a ``ValueError``): the request cannot be met."""


@dataclass(frozen=True)
class Inequality:
    """One guideline inequality ``lhs <= rhs`` with both sides evaluated.

    Attributes
    ----------
    name : str
        Equation number and the inequality in words, e.g.
        ``"(2.42) (1+delta) w_high/w_low <= ns+delta"``.
    lhs, rhs : float
        Both sides, in the units of the inequality (rad/min, minutes, samples or counts).
    holds : bool
        Whether ``lhs <= rhs`` (to a relative tolerance of 1e-9).
    """

    name: str
    lhs: float
    rhs: float
    holds: bool

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready ``{name, lhs, rhs, holds}`` (an infinite side becomes ``None``)."""
        return {"name": self.name, "lhs": _json_float(self.lhs), "rhs": _json_float(self.rhs),
                "holds": bool(self.holds)}

    def __str__(self) -> str:
        mark = "ok" if self.holds else "VIOLATED"
        return f"{self.name}: {self.lhs:.6g} <= {self.rhs:.6g} [{mark}]"


@dataclass(frozen=True)
class Design:
    """A signal design and its inequality report.

    Attributes
    ----------
    kind : str
        ``"zippered"``, ``"shifted"`` or ``"prbs"``.
    inputs : dict
        The request: ``tau_L``, ``tau_H`` (min), ``alpha``, ``beta``, ``m``, ``delta`` and the fixed
        ``T`` / ``Ns`` (``None`` when chosen by the guideline).
    w_low, w_high : float
        Excitation band (2.7), rad/min.
    T : float
        Sampling time, minutes.
    Ns : int
        Period in samples (for a PRBS ``(2**nr - 1) * T_sw / T``).
    ns : int or None
        Harmonic lines per channel in the primary band (multisine only).
    D : int or None
        Shift between consecutive channels in samples (shifted multisine and PRBS with ``m > 1``).
    T_sw : float or None
        PRBS switching time, minutes.
    nr : int or None
        PRBS shift-register length.
    inequalities : tuple of Inequality
        Every guideline inequality with both sides.
    iterations : tuple of (int, int)
        Multisine: the ``(ns, Ns)`` candidates visited by the Figure-12 iteration, last = chosen.
    """

    kind: str
    inputs: dict[str, Any]
    w_low: float
    w_high: float
    T: float
    Ns: int
    ns: int | None = None
    D: int | None = None
    T_sw: float | None = None
    nr: int | None = None
    inequalities: tuple[Inequality, ...] = ()
    iterations: tuple[tuple[int, int], ...] = field(default=())

    @property
    def cycle_minutes(self) -> float:
        """Duration of one period, ``Ns * T`` minutes."""
        return self.Ns * self.T

    @property
    def switch_samples(self) -> int | None:
        """PRBS samples per switching interval ``T_sw / T`` (``None`` for multisines)."""
        return None if self.T_sw is None else int(round(self.T_sw / self.T))

    @property
    def feasible(self) -> bool:
        """Whether every inequality holds (always true for a design returned by this module)."""
        return all(q.holds for q in self.inequalities)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary: ``kind, inputs, w_low, w_high, ns, T, Ns, cycle_minutes``, plus
        ``D, T_sw, nr, switch_samples`` where they apply, ``iterations`` and ``inequalities``
        (a list of ``{name, lhs, rhs, holds}``)."""
        out: dict[str, Any] = {
            "kind": self.kind,
            "inputs": dict(self.inputs),
            "w_low": self.w_low,
            "w_high": self.w_high,
            "ns": self.ns,
            "T": self.T,
            "Ns": self.Ns,
            "cycle_minutes": self.cycle_minutes,
        }
        if self.D is not None:
            out["D"] = self.D
        if self.T_sw is not None:
            out["T_sw"] = self.T_sw
            out["nr"] = self.nr
            out["switch_samples"] = self.switch_samples
        if self.iterations:
            out["iterations"] = [list(it) for it in self.iterations]
        out["inequalities"] = [q.to_dict() for q in self.inequalities]
        return out


# --------------------------------------------------------------------------------------------------
# helpers


def _json_float(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _le(name: str, lhs: float, rhs: float) -> Inequality:
    lhs, rhs = float(lhs), float(rhs)
    holds = lhs <= rhs + _RTOL * max(abs(lhs), abs(rhs), 1e-300) if math.isfinite(lhs) else False
    return Inequality(name, lhs, rhs, bool(holds))


def _ceil(x: float) -> int:
    """Smallest integer ``>= x`` up to float noise."""
    return math.ceil(x - _RTOL * max(abs(x), 1.0))


def _floor(x: float) -> int:
    """Largest integer ``<= x`` up to float noise."""
    return math.floor(x + _RTOL * max(abs(x), 1.0))


def _ceil_multiple(x: float, q: int) -> int:
    """Smallest multiple of ``q`` that is ``>= x`` (up to float noise)."""
    return q * _ceil(x / q)


def round_down_to_grid(x: float, lower: float = 0.0) -> float:
    """Round ``x > 0`` down to the coarsest decimal grid that stays ``>= lower``.

    The grid is tried with one significant digit first, then two, three, ...: 31.4 -> 30,
    7.85 -> 7, 67.2 -> 60; with ``lower = 65`` 67.2 -> 67.

    Parameters
    ----------
    x : float
        Upper bound to round (e.g. the largest admissible sampling time, minutes), ``> 0``.
    lower : float, optional
        Smallest acceptable result (``<= x``), default 0.

    Returns
    -------
    float
        The rounded value, ``lower <= result <= x`` (``x`` itself if no grid of up to 15 digits fits).
    """
    x = float(x)
    if not (x > 0.0 and math.isfinite(x)):
        raise InputError(f"x must be finite and > 0, got {x!r}")
    if lower > x * (1 + _RTOL):
        raise InputError(f"lower must not exceed x: {lower!r} > {x!r}")
    top = math.floor(math.log10(x))
    for digits in range(1, 16):
        k = top - digits + 1
        q = _floor(x / 10.0**k)
        y = q * 10**k if k >= 0 else q / 10 ** (-k)
        y = min(float(y), x)
        if y > 0.0 and y >= lower * (1 - _RTOL):
            return y
    return x


def _number(name: str, value: Any, rule: str = "> 0") -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise InputError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or not value > 0.0:
        raise InputError(f"{name} must be finite and {rule}, got {value!r}")
    return value


def _integer(name: str, value: Any, minimum: int, what: str) -> int:
    return require_int(name, value, minimum, what=what, integral_float=True)


def _limit(what: str, Ns_needed: float, params: str) -> None:
    """Refuse a design that needs ``Ns_needed > NS_MAX`` samples, naming the parameters and the rule."""
    if not Ns_needed <= NS_MAX:
        raise InfeasibleDesignError(
            f"{params}: {what} needs Ns >= {Ns_needed:.6g} samples, which exceeds the largest supported "
            f"period 2**31 = {NS_MAX} samples (crident.signals.limits.NS_MAX)")


def bandwidth(tau_L: float, tau_H: float, alpha: float, beta: float) -> tuple[float, float]:
    """Excitation band (2.7): ``w_low = 1/(beta tau_H)``, ``w_high = alpha/tau_L``.

    Parameters
    ----------
    tau_L, tau_H : float
        Fastest and slowest dominant time constants (2.21), minutes, ``0 < tau_L <= tau_H``.
    alpha : float
        Closed-loop speed-up factor, ``> 0``.
    beta : float
        Settling-time factor (3, 4, 5 for 95, 98, 99 % settling), ``> 0``.

    Returns
    -------
    (float, float)
        ``(w_low, w_high)`` in rad/min.
    """
    tau_L = _number("tau_L", tau_L, "> 0 (minutes)")
    tau_H = _number("tau_H", tau_H, "> 0 (minutes)")
    alpha = _number("alpha", alpha)
    beta = _number("beta", beta)
    if tau_L > tau_H:
        raise InputError(f"tau_L must not exceed tau_H (2.21: tau_L = min, tau_H = max), got "
                         f"tau_L = {tau_L} > tau_H = {tau_H}")
    w_low, w_high = 1.0 / (beta * tau_H), alpha / tau_L
    if not w_low >= W_MIN:
        raise InputError(f"tau_H, beta: w_low = 1/(beta tau_H) = {w_low:.6g} rad/min is below the smallest "
                         f"supported band edge {W_MIN:g} rad/min (beta tau_H = {beta * tau_H:.6g} min must be "
                         f"<= {1 / W_MIN:g} min)")
    if not w_high <= W_MAX:
        raise InputError(f"alpha, tau_L: w_high = alpha/tau_L = {w_high:.6g} rad/min is above the largest "
                         f"supported band edge {W_MAX:g} rad/min")
    if w_low > w_high:
        raise InputError(f"alpha, beta: the band (2.7) needs w_low = 1/(beta tau_H) = {w_low:.6g} <= "
                         f"w_high = alpha/tau_L = {w_high:.6g}")
    return w_low, w_high


def _validate(tau_L: Any, tau_H: Any, alpha: Any, beta: Any, m: Any, delta: Any, T: Any,
              Ns: Any) -> tuple[dict[str, Any], float, float]:
    w_low, w_high = bandwidth(tau_L, tau_H, alpha, beta)
    inputs = {
        "tau_L": float(tau_L),
        "tau_H": float(tau_H),
        "alpha": float(alpha),
        "beta": float(beta),
        "m": _integer("m", m, 1, "number of input channels"),
        "delta": _integer("delta", delta, 0, "low-frequency notch lines per channel"),
        "T": None if T is None else _number("T", T, "> 0 (sampling time, minutes)"),
        "Ns": None if Ns is None else _integer("Ns", Ns, 2, "samples per period"),
    }
    if inputs["Ns"] is not None and inputs["Ns"] > NS_MAX:
        raise InputError(f"Ns = {inputs['Ns']} exceeds the largest supported period 2**31 = {NS_MAX} samples "
                         f"(crident.signals.limits.NS_MAX)")
    if inputs["T"] is not None and not math.isfinite(inputs["T"] * NS_MAX):
        raise InputError(f"T = {inputs['T']:.6g} min is too large: Ns*T must stay finite")
    return inputs, w_low, w_high


def _raise_first_violation(inequalities: list[Inequality], context: str = "") -> None:
    for q in inequalities:
        if not q.holds:
            raise InfeasibleDesignError(f"infeasible design: {q.name} fails: {q.lhs:.6g} > {q.rhs:.6g}"
                                        + (f" ({context})" if context else ""))


# --------------------------------------------------------------------------------------------------
# multisine (zippered and shifted)


def _t_bound_ns(T: float, w_low: float, w_high: float, delta: int) -> int:
    """Smallest ``ns`` with ``T <= pi/(w_high-w_low) (ns-1)/(ns+delta)`` (2.43), for ``T < pi/w_high``."""
    c = T * (w_high - w_low) / math.pi
    if c <= 0.0:
        return 1
    return max(1, _ceil((1.0 + c * delta) / (1.0 - c)))


def _t_bound(ns: int, w_low: float, w_high: float, delta: int) -> float:
    """Right side of (2.43) / (2.100): ``min(pi/w_high, pi/(w_high-w_low) (ns-1)/(ns+delta))``."""
    second = math.inf if w_high == w_low else math.pi / (w_high - w_low) * (ns - 1) / (ns + delta)
    return min(math.pi / w_high, second)


def _multisine_inequalities(kind: str, m: int, delta: int, w_low: float, w_high: float, T: float,
                            Ns: int, ns: int) -> list[Inequality]:
    """Every inequality of (2.38)-(2.45) [zippered] or (2.93)-(2.101) [shifted] for a design."""
    d = delta
    ratio = w_high / w_low
    dw = w_high - w_low
    t43 = math.inf if dw == 0.0 else math.pi / dw * (ns - 1) / (ns + d)
    if kind == "zippered":
        return [
            _le("(2.7) w_low <= w_high", w_low, w_high),
            _le("(2.42) (1+delta) w_high/w_low <= ns+delta", (1 + d) * ratio, ns + d),
            _le("(2.42) ns+delta <= Ns/(2m)", ns + d, Ns / (2 * m)),
            _le("(2.43) T <= pi/w_high", T, math.pi / w_high),
            _le("(2.43) T <= pi/(w_high-w_low) (ns-1)/(ns+delta)", T, t43),
            _le("(2.44) 2m(ns+delta) <= Ns", 2 * m * (ns + d), Ns),
            _le("(2.44) 2 pi m (1+delta)/(w_low T) <= Ns", 2 * math.pi * m * (1 + d) / (w_low * T), Ns),
            _le("(2.44) Ns <= 2 pi m (ns+delta)/(w_high T)", Ns, 2 * math.pi * m * (ns + d) / (w_high * T)),
            _le("(2.45) (w_high-w_low) Ns T/(2 pi m) + 1 + delta <= ns+delta",
                dw * Ns * T / (2 * math.pi * m) + 1 + d, ns + d),
            _le("(2.38) 2 pi m (1+delta)/(Ns T) <= w_low", 2 * math.pi * m * (1 + d) / (Ns * T), w_low),
            _le("(2.38) w_high <= 2 pi m (ns+delta)/(Ns T)", w_high, 2 * math.pi * m * (ns + d) / (Ns * T)),
            _le("(2.38) 2 pi m (ns+delta)/(Ns T) <= pi/T", 2 * math.pi * m * (ns + d) / (Ns * T),
                math.pi / T),
            _ns_limit(Ns),
        ]
    out = [
        _le("(2.7) w_low <= w_high", w_low, w_high),
        _le("(2.99) (1+delta) w_high/w_low <= ns+delta", (1 + d) * ratio, ns + d),
        _le("(2.99) m/(2 pi) w_high/w_low <= ns+delta", m / (2 * math.pi) * ratio, ns + d),
        _le("(2.100) T <= pi/w_high", T, math.pi / w_high),
        _le("(2.100) T <= pi/(w_high-w_low) (ns-1)/(ns+delta)", T, t43),
        _le("(2.101) 2(ns+delta) <= Ns", 2 * (ns + d), Ns),
        _le("(2.101) 2 pi (1+delta)/(w_low T) <= Ns", 2 * math.pi * (1 + d) / (w_low * T), Ns),
        _le("(2.101) Ns <= 2 pi (ns+delta)/(w_high T)", Ns, 2 * math.pi * (ns + d) / (w_high * T)),
        _le("(2.95) m/(w_low T) <= Ns", m / (w_low * T), Ns),
        _le("(2.45) analogue (w_high-w_low) Ns T/(2 pi) + 1 + delta <= ns+delta",
            dw * Ns * T / (2 * math.pi) + 1 + d, ns + d),
    ]
    if m > 1:
        out.append(_le("(2.94) 1/(w_low T) <= D = Ns/m", 1.0 / (w_low * T), Ns / m))
    out.append(_ns_limit(Ns))
    return out


def _ns_limit(Ns: float) -> Inequality:
    return _le("(limit) Ns <= 2**31 samples (crident.signals.limits.NS_MAX)", Ns, NS_MAX)


def _multisine(kind: str, tau_L: Any, tau_H: Any, alpha: Any, beta: Any, m: Any, delta: Any,
               T: Any, Ns: Any) -> Design:
    inputs, w_low, w_high = _validate(tau_L, tau_H, alpha, beta, m, delta, T, Ns)
    m, d = inputs["m"], inputs["delta"]
    T, Ns = inputs["T"], inputs["Ns"]
    if kind == "shifted" and Ns is not None and Ns % m != 0:
        raise InputError(f"Ns must be a multiple of m = {m} so that D = Ns/m (2.93) is an integer, "
                         f"got Ns = {Ns}")
    ratio = w_high / w_low
    dw = w_high - w_low
    # zippered: the band holds m interleaved grids; shifted: one shared grid (m -> 1) ...
    c = m if kind == "zippered" else 1
    # ... rounding quantum of an automatically chosen Ns (see the module docstring)
    quantum = 2 if kind == "zippered" else math.lcm(2, m)
    eq_ns = "(2.42)" if kind == "zippered" else "(2.99)"
    eq_t = "(2.43)" if kind == "zippered" else "(2.100)"
    eq_n = "(2.44)" if kind == "zippered" else "(2.101)"

    # smallest ns from the band alone: (2.42) [(2.99)]
    ns_band = _ceil((1 + d) * ratio) - d
    if kind == "shifted":
        ns_band = max(ns_band, _ceil(m / (2 * math.pi) * ratio) - d)
    ns_band = max(ns_band, 2 if dw > 0 else 1)  # ns = 1 would need T <= 0 in (2.43) when dw > 0
    _limit(f"the band w_high/w_low = alpha beta tau_H/tau_L = {ratio:.6g} ({eq_ns}: ns+delta >= "
           f"{(1 + d) * ratio:.6g} lines per channel, {eq_n}: Ns >= {2 * c}(ns+delta))",
           2 * c * (1 + d) * ratio, "alpha, beta, tau_L, tau_H, m, delta")

    def ns_lower_bound(Tv: float) -> float:  # lower bounds on Ns independent of ns
        lo = 2 * math.pi * c * (1 + d) / (w_low * Tv)
        if kind == "shifted":
            lo = max(lo, m / (w_low * Tv))  # (2.95)
        return lo

    if T is not None and T > math.pi / w_high * (1 + _RTOL):
        raise InfeasibleDesignError(
            f"T = {T:.6g} puts the lines above the Nyquist frequency: {eq_t} T <= pi/w_high fails: "
            f"{T:.6g} > {math.pi / w_high:.6g}")
    if T is not None:
        _limit(f"{eq_n} 2 pi {'m ' if c > 1 else ''}(1+delta)/(w_low T) <= Ns"
               + (" and (2.95) m/(w_low T) <= Ns" if kind == "shifted" else "") + f" at T = {T:.6g} min",
               ns_lower_bound(T) if w_low * T > 0 else math.inf, "T, m, delta")

    if T is None and Ns is None:
        T = round_down_to_grid(_t_bound(ns_band, w_low, w_high, d))
    iterations: list[tuple[int, int]] = []

    if T is not None and Ns is None:
        # Figure 12: ns from (2.42)/(2.43), Ns from (2.44), adjust ns by (2.45) until consistent
        ns = max(ns_band, _t_bound_ns(T, w_low, w_high, d))
        lo = ns_lower_bound(T)
        cap = max(ns, _ceil(lo / (2 * c)) - d) + quantum + 2
        while True:
            Ns_c = _ceil_multiple(max(2 * c * (ns + d), lo), quantum)
            _limit(f"the Figure-12 iteration at ns = {ns} ({eq_n}, T = {T:.6g} min)", Ns_c,
                   "alpha, beta, tau_L, tau_H, m, delta, T")
            iterations.append((ns, Ns_c))
            if Ns_c <= 2 * math.pi * c * (ns + d) / (w_high * T) * (1 + _RTOL):
                Ns = Ns_c
                break
            ns = max(ns + 1, _ceil(dw * Ns_c * T / (2 * math.pi * c) + 1 + d) - d)  # (2.45)
            if ns > cap:  # pragma: no cover - guarded by the Nyquist check above
                raise InfeasibleDesignError(f"{eq_n}: no Ns found for T = {T:.6g} up to ns = {cap}")
    elif T is not None:
        # Ns and T fixed: the smallest ns meeting (2.42)-(2.44)
        lo = ns_lower_bound(T)
        ns = max(ns_band, _t_bound_ns(T, w_low, w_high, d), _ceil(w_high * Ns * T / (2 * math.pi * c)) - d)
        iterations.append((ns, Ns))
        ineq = _multisine_inequalities(kind, m, d, w_low, w_high, T, Ns, ns)
        if Ns < lo * (1 - _RTOL):
            _raise_first_violation([q for q in ineq if "/(w_low T) <= Ns" in q.name],
                                   f"Ns = {Ns} is too short to reach down to w_low at T = {T:.6g}")
        _raise_first_violation(ineq, f"Ns = {Ns} is too short for the ns = {ns} lines per channel "
                                     f"required by {eq_ns}-{eq_n}")
    else:
        # Ns fixed, T free: smallest ns for which some T satisfies (2.43)-(2.44); largest such T
        ns_max = _floor(Ns / (2 * c)) - d
        if ns_band > ns_max:
            ineq = _multisine_inequalities(kind, m, d, w_low, w_high, math.pi / w_high, Ns, ns_band)
            _raise_first_violation([q for q in ineq if q.name.startswith(eq_ns) or "2m(ns" in q.name
                                    or "2(ns" in q.name],
                                   f"Ns = {Ns} is too short for the ns = {ns_band} lines per channel "
                                   f"required by {eq_ns}")
        T_lo = ns_lower_bound(1.0) / Ns  # the Ns lower bounds scale as 1/T
        chosen = None
        # (2.43) is monotone in ns: start at its smallest admissible ns for T_lo (and skip the scan when
        # even pi/w_high < T_lo, where no ns can succeed) so that a long Ns does not scan ~Ns/2 values
        c43 = T_lo * dw / math.pi
        ns_from = ns_band if c43 <= 0.0 else (max(ns_band, _t_bound_ns(T_lo, w_low, w_high, d) - 1)
                                              if c43 < 1.0 else ns_max + 1)
        if math.pi / w_high < T_lo * (1 - _RTOL):
            ns_from = ns_max + 1
        for ns in range(min(ns_from, ns_max + 1), ns_max + 1):
            T_hi = min(_t_bound(ns, w_low, w_high, d), 2 * math.pi * c * (ns + d) / (w_high * Ns))
            if T_lo <= T_hi * (1 + _RTOL):
                chosen = ns, round_down_to_grid(T_hi, min(T_lo, T_hi))
                break
        if chosen is None:
            T_hi = min(_t_bound(ns_max, w_low, w_high, d), 2 * math.pi * c * (ns_max + d) / (w_high * Ns))
            _raise_first_violation(_multisine_inequalities(kind, m, d, w_low, w_high, T_hi, Ns, ns_max),
                                   f"no sampling time fits Ns = {Ns}; evaluated at the largest "
                                   f"admissible T = {T_hi:.6g} and ns = {ns_max}")
            raise InfeasibleDesignError(f"no sampling time T fits Ns = {Ns}")  # pragma: no cover
        ns, T = chosen
        iterations.append((ns, Ns))

    ineq = _multisine_inequalities(kind, m, d, w_low, w_high, T, Ns, ns)
    _raise_first_violation(ineq)
    D = Ns // m if (kind == "shifted" and m > 1) else None
    return Design(kind=kind, inputs=inputs, w_low=w_low, w_high=w_high, T=float(T), Ns=int(Ns),
                  ns=int(ns), D=D, inequalities=tuple(ineq), iterations=tuple(iterations))


def zippered_design(tau_L: float, tau_H: float, alpha: float, beta: float, m: int, delta: int = 0, *,
                    T: float | None = None, Ns: int | None = None) -> Design:
    """Standard zippered multisine design, eqs. (2.38)-(2.45) and Figure 12.

    Parameters
    ----------
    tau_L, tau_H : float
        Fastest and slowest dominant time constants, minutes, ``0 < tau_L <= tau_H``.
    alpha, beta : float
        Speed-up and settling-time factors of (2.7), ``> 0``.
    m : int
        Number of input channels, ``>= 1``.
    delta : int, optional
        Low-frequency notch lines per channel below ``w_low`` (2.13), integer ``>= 0``; default 0.
    T : float, optional
        Fixed sampling time in minutes, ``0 < T <= pi/w_high``; default: chosen (module docstring).
    Ns : int, optional
        Fixed period in samples; default: the shortest feasible one.

    Returns
    -------
    Design
        ``ns`` counts the primary-band lines of *each* channel; the channels together use
        ``m (ns + delta)`` consecutive harmonics of the grid ``2 pi i/(Ns T)``.

    Raises
    ------
    ValueError
        A parameter breaks its rule (named in the message).
    InfeasibleDesignError
        No design exists (e.g. ``T`` above ``pi/w_high``, ``Ns`` too short); the message names the
        violated inequality with both sides.
    """
    return _multisine("zippered", tau_L, tau_H, alpha, beta, m, delta, T, Ns)


def shifted_design(tau_L: float, tau_H: float, alpha: float, beta: float, m: int, delta: int = 0, *,
                   T: float | None = None, Ns: int | None = None) -> Design:
    """Phase-shifted multisine design, eqs. (2.93)-(2.101).

    Parameters are those of :func:`zippered_design`.  All channels share one grid of ``ns`` primary
    lines; channel ``j`` (1-based) is the base channel delayed by ``(j-1) D`` samples, ``D = Ns/m``
    (2.93), with ``D >= 1/(w_low T)`` (2.94).

    Returns
    -------
    Design
        With ``D = Ns // m`` samples when ``m > 1``.

    Raises
    ------
    ValueError, InfeasibleDesignError
        As for :func:`zippered_design`; a fixed ``Ns`` must also be a multiple of ``m``.
    """
    return _multisine("shifted", tau_L, tau_H, alpha, beta, m, delta, T, Ns)


# --------------------------------------------------------------------------------------------------
# PRBS


def _prbs_inequalities(inputs: dict[str, Any], w_low: float, w_high: float, T: float, T_sw: float,
                       nr: int, D: int | None) -> list[Inequality]:
    tau_L, tau_H, alpha, beta, m = (inputs[k] for k in ("tau_L", "tau_H", "alpha", "beta", "m"))
    period = 2**nr - 1
    out = [
        _le("(2.83) w_low <= w_high", w_low, w_high),
        _le("(2.84) T_sw <= 2.8 tau_L/alpha", T_sw, PRBS_SWITCH_FACTOR * tau_L / alpha),
        _le("(2.84) T <= T_sw (T_sw an integer multiple of T)", T, T_sw),
        _le("(2.86) 2 pi beta tau_H/T_sw <= 2^nr - 1", 2 * math.pi * beta * tau_H / T_sw, period),
    ]
    if m > 1:
        d_min = _ceil(PRBS_SHIFT_FACTOR * tau_H / T_sw)
        out.append(_le("(2.87) m ceil(5 tau_H/T_sw) <= 2^nr - 1", m * d_min, period))
        out.append(_le("(2.85) 5 tau_H/T_sw <= D T/T_sw (D in switching intervals)",
                       PRBS_SHIFT_FACTOR * tau_H / T_sw, D * T / T_sw))
    out.append(_nr_limit(nr))
    out.append(_ns_limit(period * int(round(T_sw / T))))
    return out


def _nr_limit(nr: float) -> Inequality:
    return _le(f"(limit) nr <= {NR_GEN_MAX} (the longest register whose period 2^nr - 1 fits Ns <= 2**31)",
               nr, NR_GEN_MAX)


def prbs_design(tau_L: float, tau_H: float, alpha: float, beta: float, m: int, delta: int = 0, *,
                T: float | None = None, Ns: int | None = None) -> Design:
    """PRBS design, eqs. (2.83)-(2.88) (Gaikwad and Rivera, 1996; Rivera and Jun, 2000).

    Parameters
    ----------
    tau_L, tau_H, alpha, beta, m
        As for :func:`zippered_design`.
    delta : int, optional
        Accepted for a uniform interface and validated; a PRBS has no notch lines.
    T : float, optional
        Sampling time in minutes, ``<= 2.8 tau_L/alpha``; default ``T = T_sw``.
    Ns : int, optional
        Fixed period in samples, ``(2**nr - 1) * T_sw/T``; default the register of (2.88).

    Returns
    -------
    Design
        ``T_sw`` (largest multiple of ``T`` within (2.84)), ``nr`` (smallest with (2.88)), ``Ns``
        samples, and ``D = ceil(Ns/m)`` samples when ``m > 1`` (pass it to
        :func:`crident.signals.prbs.prbs_signal`).

    Raises
    ------
    ValueError, InfeasibleDesignError
        As for :func:`zippered_design`.
    """
    inputs, w_low, w_high = _validate(tau_L, tau_H, alpha, beta, m, delta, T, Ns)
    m, T, Ns = inputs["m"], inputs["T"], inputs["Ns"]
    tau_L, tau_H, beta = inputs["tau_L"], inputs["tau_H"], inputs["beta"]
    tsw_max = PRBS_SWITCH_FACTOR * tau_L / inputs["alpha"]
    if T is not None and T > tsw_max * (1 + _RTOL):
        raise InfeasibleDesignError(f"T = {T:.6g} admits no switching time: (2.84) T <= T_sw <= "
                                    f"2.8 tau_L/alpha fails: {T:.6g} > {tsw_max:.6g}")

    def needed(T_sw: float) -> float:  # (2.86)-(2.88)
        need = 2 * math.pi * beta * tau_H / T_sw
        if m > 1:
            need = max(need, m * _ceil(PRBS_SHIFT_FACTOR * tau_H / T_sw))
        return need

    def smallest_nr(T_sw: float) -> int:
        need = needed(T_sw)
        if not need < 2.0 ** (NR_GEN_MAX + 1):  # beyond every supported register (also inf)
            q = _nr_limit(math.log2(need + 1) if math.isfinite(need) else math.inf)
            raise InfeasibleDesignError(
                f"infeasible design: (2.88) needs 2^nr - 1 >= {need:.6g} at T_sw = {T_sw:.6g} min, i.e. "
                f"nr >= {q.lhs:.6g}: {q.name} fails (alpha, beta, tau_L, tau_H, m)")
        nr = max(2, math.ceil(math.log2(need + 1) - _RTOL))
        while 2**nr - 1 < need * (1 - _RTOL):
            nr += 1
        return nr

    if Ns is None:
        if T is None:
            T = T_sw = round_down_to_grid(tsw_max)
        else:
            k = _floor(tsw_max / T)
            _limit(f"(2.84) T_sw = k T with k = {float(k):.6g} samples per switch at T = {T:.6g} min", 3 * k, "T")
            T_sw = k * T
        nr = smallest_nr(T_sw)
        if nr > NR_GEN_MAX:
            _raise_first_violation([_nr_limit(nr)], f"(2.88) needs 2^nr - 1 >= {needed(T_sw):.6g}")
        Ns = (2**nr - 1) * int(round(T_sw / T))
    else:
        found = None
        if T is None:
            nr = round(math.log2(Ns + 1))
            if 2**nr - 1 != Ns:
                raise InputError(f"Ns must be 2**nr - 1 when T is not given (T = T_sw), got Ns = {Ns}")
            T_sw = round_down_to_grid(tsw_max, min(tsw_max, 2 * math.pi * beta * tau_H / Ns))
            found = (T_sw, T_sw, nr)
        else:
            # T_sw = k T with k | Ns and Ns/k = 2^nr - 1; the largest admissible k (longest T_sw) wins
            # (enumerated over the registers nr = 2..NR_GEN_MAX, not over k: k can be ~Ns)
            k_max = _floor(tsw_max / T)
            shapes = [(Ns // (2**r - 1), r) for r in range(2, NR_GEN_MAX + 1)
                      if Ns % (2**r - 1) == 0 and Ns // (2**r - 1) <= k_max]
            if not shapes:
                raise InfeasibleDesignError(
                    f"Ns = {Ns} is not (2^nr - 1) x T_sw/T for any T_sw = k T <= 2.8 tau_L/alpha = "
                    f"{tsw_max:.6g} (2.84), (2.88)")
            for k, nr in shapes:
                if 2**nr - 1 >= needed(k * T) * (1 - _RTOL):
                    found = (T, k * T, nr)
                    break
            if found is None:  # report the inequality that fails for the longest switching time
                k, nr = shapes[0]
                _raise_first_violation(_prbs_inequalities(inputs, w_low, w_high, T, k * T, nr,
                                                          -(-Ns // m) if m > 1 else None),
                                       f"Ns = {Ns} = (2^{nr} - 1) x {k} samples is too short")
        T, T_sw, nr = found
    # Table 1 (m = 2): D = 496/2 = 248; Figure 22 (m = 3): D = 166 = ceil(496/3) samples
    D = -(-Ns // m) if m > 1 else None
    ineq = _prbs_inequalities(inputs, w_low, w_high, T, T_sw, nr, D)
    _raise_first_violation(ineq)
    return Design(kind="prbs", inputs=inputs, w_low=w_low, w_high=w_high, T=float(T), Ns=int(Ns),
                  ns=None, D=D, T_sw=float(T_sw), nr=int(nr), inequalities=tuple(ineq))


def design(kind: str, tau_L: float, tau_H: float, alpha: float, beta: float, m: int, delta: int = 0, *,
           T: float | None = None, Ns: int | None = None) -> Design:
    """Dispatch to :func:`zippered_design`, :func:`shifted_design` or :func:`prbs_design`.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    tau_L, tau_H, alpha, beta, m, delta, T, Ns
        See :func:`zippered_design`.

    Returns
    -------
    Design
    """
    funcs = {"zippered": zippered_design, "shifted": shifted_design, "prbs": prbs_design}
    require_choice("kind", kind, KINDS, joined=True)
    return funcs[kind](tau_L, tau_H, alpha, beta, m, delta, T=T, Ns=Ns)
