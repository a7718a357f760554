"""ARX and NARX predictors as recursion constraint blocks of the design formulations (thesis Chapter 2, §9).

A predictor block publishes the model's output ``y`` (shape ``(Ns, p)``) for the designed input ``u`` (one
period, ``(Ns, m)``) as decision variables tied to ``u`` by the model's difference equation, one equality
per sample and output (constraint family ``<name>.dynamics``), like
:class:`~crident.formulations.blocks.Recursion`, whose periodic indexing it shares.  The model is a plain
object: a :class:`crident.plants.NARXModel` (polynomial NARX (2.135): its ``terms`` and ``theta``) or an
ARX model (:class:`crident.plants.ARXModel`, or anything with ``A``, ``B``, ``nk``, ``T``; an ``MFD``
through ``to_arx()``), converted to its linear NARX (:meth:`crident.plants.NARXModel.from_arx`).

Transients
----------
``transient="periodic"`` (the default)
    Periodic boundary conditions: the past of sample ``k < lag`` is sample ``k - lag + Ns`` of the same
    period (``ops.roll``, as :class:`~crident.formulations.blocks.Recursion`).  The published ``y`` is a
    periodic orbit of the model under the periodic input, the periodic steady state that the experiment
    reaches after its first cycle (the convention of every other design block, e.g.
    :class:`~crident.formulations.blocks.LinearSteadyState`).  ``Ns p`` variables.  It is the default for
    that reason and because it needs half the variables.
``transient="leading-cycle"``
    Two periods from rest: ``u`` is repeated twice, the model runs from a zero past (deviation variables
    at the operating point) through both, and only the second period is published, so limits and
    objectives see the second period alone; the first absorbs the transient.  ``2 Ns p`` variables, and
    the published ``y`` equals ``model.simulate(vstack([u, u]))[Ns:]``.  It is the run the experiment
    makes when the model's transient has not died out after one period (and the only choice for a NARX
    whose periodic equations have several solutions).

Either way the output samples are *lifted* variables (:meth:`~crident.formulations.Context.variable`,
``lifted=True``): their start is the model's own response to the start input
(:meth:`~crident.plants.NARXModel.periodic_response`, or the two-period simulation), and
:meth:`Formulation.recompute <crident.formulations.Formulation.recompute>` recomputes them from the exported
``u``, so a result's ``y`` is the model's response to its ``u`` and its ``<name>.dynamics`` residual is
the model's own equation evaluated there; the solver's values stay in ``solver_residuals``.

A NARX predictor is smooth (polynomial); an ARX predictor is also linear (structure ``linear``).
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import Context, SignalInfo
from crident.formulations.blocks import Block, check_name
from crident.plants.narx import NARXModel

from crident.errors import InputError, require_choice

__all__ = ["TRANSIENTS", "ARXPredictor", "NARXPredictor"]

TRANSIENTS = ("periodic", "leading-cycle")
"""How a predictor absorbs the model's transient (see the module notes); the first is the default."""


def _as_narx(model: Any, what: str) -> NARXModel:
    if isinstance(model, NARXModel):
        return model
    if all(hasattr(model, k) for k in ("A", "B", "nk")) or callable(getattr(model, "to_arx", None)):
        try:
            return NARXModel.from_arx(model)
        except (AttributeError, TypeError) as exc:
            raise InputError(f"{what}.model must be an ARX model (A, B, nk, T), got {type(model).__name__}") from exc
    raise InputError(f"{what}.model must be a NARXModel or an ARX model (A, B, nk, T), got {type(model).__name__}")


class NARXPredictor(Block):
    """Predictor block: a polynomial NARX model's output as recursion constraints (see the module notes).

    Parameters
    ----------
    model : NARXModel
        The model (an ARX model is converted to its linear NARX).
    input : str
        Name of the input signal, ``(Ns, m)`` (default ``"u"``).
    name : str
        Block name and name of the published output signal, ``(Ns, p)`` (default ``"y"``).
    transient : {"periodic", "leading-cycle"}
        How the transient is absorbed (default ``"periodic"``).

    Raises
    ------
    InputError
        A model of another type, an unknown ``transient``, bad names; on build, an input with another
        number of channels than the model's ``m``, a sampling time that differs from the model's, or a
        period shorter than the model's largest lag.
    """

    _reads, _publishes = "input", "name"
    kind = "NARXPredictor"

    def __init__(self, model: Any, input: str = "u", name: str = "y", transient: str = "periodic") -> None:
        self.model = _as_narx(model, self.kind)
        require_choice(f"{self.kind}.transient", transient, TRANSIENTS)
        self.transient = transient
        self.input = check_name(input, f"{self.kind}.input")
        self.name = check_name(name, f"{self.kind}.name")
        # the union of every output's terms and the matrix of their parameters (zero where absent)
        union: dict[Any, int] = {}
        for terms in self.model.terms:
            for t in terms:
                union.setdefault(t, len(union))
        p = self.model.shape[0]
        Theta = np.zeros((len(union), p))
        for i, (terms, th) in enumerate(zip(self.model.terms, self.model.theta, strict=True)):
            for t, c in zip(terms, th, strict=True):
                Theta[union[t], i] = c
        self.union_terms = list(union)
        self.Theta = Theta

    @property
    def structure(self) -> frozenset[str]:
        """``smooth`` and ``predictor``; also ``linear`` when no term is a product (an ARX model: the
        dynamics are affine in ``y`` and ``u``)."""
        base = {S.SMOOTH, S.PREDICTOR}
        if self.model.linear:
            base.add(S.LINEAR)
        return frozenset(base)

    @property
    def rows(self) -> int:
        """Samples per output of the recursion for a period ``Ns``: ``Ns`` or ``2 Ns`` (leading cycle)."""
        return 2 if self.transient == "leading-cycle" else 1

    def response(self, u: np.ndarray) -> np.ndarray:
        """The model's output over the recursion's samples for one period ``u`` (``(Ns, m)``): the periodic
        response (periodic), or the two-period run from rest (leading cycle); shape ``(rows Ns, p)``."""
        u = np.asarray(u, dtype=float)
        if self.transient == "periodic":
            return self.model.periodic_response(u)
        return self.model.simulate(np.vstack([u, u]))

    def build(self, ctx: Context) -> None:
        ops = ctx.ops
        u = ctx.signal(self.input)
        info = ctx.signal_info[self.input]
        p, m = self.model.shape
        if ops.ncols(u) != m:
            raise InputError(f"{self.kind}({self.name!r}): the model takes m={m} inputs, signal {self.input!r} has "
                             f"{ops.ncols(u)} channels")
        if info.lines is not None and not np.isclose(float(info.lines.T), self.model.T, rtol=1e-12, atol=0.0):
            raise InputError(f"{self.kind}({self.name!r}): the model's sampling time T = {self.model.T} differs from "
                             f"the signal's T = {info.lines.T}")
        Ns = ops.nrows(u)
        ly, lu = self.model.lags
        if max(ly, lu) > Ns:
            raise InputError(f"{self.kind}({self.name!r}): the model reaches {max(ly, lu)} samples back, more than "
                             f"the period Ns={Ns}")
        n = self.rows * Ns
        if self.transient == "periodic":
            ue = u

            def shift(x: Any, lag: int) -> Any:
                return ops.roll(x, lag) if lag else x
        else:
            ue = ops.vstack([u, u])

            def shift(x: Any, lag: int) -> Any:  # zero past: the model at rest before the first period
                if not lag:
                    return x
                return ops.vstack([ctx.const(np.zeros((lag, ops.ncols(x)))), ops.rows(x, np.arange(n - lag))])

        def init(_rng: np.random.Generator, _ctx: Context) -> np.ndarray:
            Y = self.response(np.asarray(u, dtype=float))
            Y = np.where(np.isfinite(Y), Y, 0.0)
            return Y.reshape(-1, order="F")

        yv = ctx.variable("y", n * p, init=init, lifted=True)
        y = ops.hstack([yv[i * n:(i + 1) * n, :] for i in range(p)])
        factors: dict[tuple[str, int, int], Any] = {}

        def factor(f: tuple[str, int, int]) -> Any:
            if f not in factors:
                sig, ch, lag = f
                factors[f] = shift(ops.column(y if sig == "y" else ue, ch), lag)
            return factors[f]

        cols = []
        for term in self.union_terms:
            if not term:
                cols.append(ctx.const(np.ones((n, 1))))
                continue
            col = factor(term[0])
            for f in term[1:]:
                col = ops.mul(col, factor(f))
            cols.append(col)
        rhs = ops.rmatmul(ops.hstack(cols), self.Theta)
        ctx.add_eq("dynamics", y - rhs, 0.0)
        out = y if self.transient == "periodic" else ops.rows(y, np.arange(Ns, 2 * Ns))
        ctx.set_signal(self.name, out, SignalInfo([f"{self.name}{i + 1}" for i in range(p)]), liftable=False)

    def describe(self) -> dict[str, Any]:
        h = hashlib.sha1(np.ascontiguousarray(self.Theta).tobytes())
        h.update(repr(self.union_terms).encode())
        return {"block": self.kind, "name": self.name, "input": self.input, "transient": self.transient,
                "model": self.model.name, "parameters": self.model.n_parameters, "model_sha1": h.hexdigest()}


class ARXPredictor(NARXPredictor):
    """Predictor block of an ARX model ``A(q) y = B(q) u`` (:class:`crident.plants.ARXModel`, or anything with
    ``A``, ``B``, ``nk``, ``T``; an ``MFD`` through ``to_arx()``): its linear NARX as recursion constraints
    (structure ``linear``).  Parameters as :class:`NARXPredictor`."""

    kind = "ARXPredictor"

    def __init__(self, model: Any, input: str = "u", name: str = "y", transient: str = "periodic") -> None:
        if isinstance(model, NARXModel):
            raise InputError("ARXPredictor.model must be an ARX model (A, B, nk, T); use NARXPredictor for a NARXModel")
        super().__init__(model, input=input, name=name, transient=transient)
