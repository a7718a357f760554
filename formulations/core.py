"""The declarative :class:`Formulation`: an ordered set of blocks that builds into any backend."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations.algebra import Context, NumpyOps, Ops
from crident.formulations.blocks import Block, CrestFactor, Multisine


@dataclass
class Evaluation:
    """A formulation evaluated at a point with the model's own numbers (numpy realisation).

    Attributes
    ----------
    values : dict
        Variable values by full name.
    signals : dict
        Every published signal, arrays ``(Ns, channels)``.
    objective : float
        Objective value.
    residuals : dict
        Per constraint family, the largest violation (``max(lhs - ub, 0)`` for inequalities,
        ``max |lhs - value|`` for equalities), and for variable bounds under ``"<variable>.bounds"``.
    """

    values: dict[str, np.ndarray]
    signals: dict[str, np.ndarray]
    channel_names: dict[str, list[str]]
    objective: float
    residuals: dict[str, float]

    @property
    def max_residual(self) -> float:
        return max(self.residuals.values(), default=0.0)

    def feasible(self, tol: float = 1e-6) -> bool:
        """True when every constraint family and bound holds to ``tol``."""
        return self.max_residual <= tol


class Formulation:
    """A design or estimation task as a declarative model.

    Parameters
    ----------
    signal : Block
        The signal block that holds the decision variables (for example :class:`Multisine`).
    outputs : Block or sequence of Block, optional
        Predictor blocks (plants, recursions, closed loops) that publish further signals.
    objective : Block, optional
        The objective block (for example :class:`CrestFactor`).  Exactly one block must set an
        objective.
    limits : sequence of Block, optional
        Limit blocks.
    blocks : sequence of Block, optional
        Any further user blocks, built last.
    name : str
        A label for exports.
    lift : bool or None
        Lift published signals to variables with defining equalities (see
        :meth:`~crident.formulations.algebra.Context.lift`): the same optimum, a sparser model.
        ``None`` (default) lifts when the model has limit blocks, where it pays: each limit or
        crest-factor row then touches one or two variables instead of every phase.

    Notes
    -----
    Blocks are built in the order signal, outputs, objective, limits, blocks.  Block names must be
    unique; they become Pyomo block names and prefix variable and constraint names.
    """

    def __init__(
        self,
        signal: Block,
        outputs: Block | Sequence[Block] = (),
        objective: Block | None = None,
        limits: Sequence[Block] = (),
        blocks: Sequence[Block] = (),
        name: str = "formulation",
        lift: bool | None = None,
    ) -> None:
        if isinstance(outputs, Block):
            outputs = [outputs]
        self.signal = signal
        self.outputs = list(outputs)
        self.objective = objective
        self.limits = list(limits)
        self.extra = list(blocks)
        self.name = name
        self.lift = bool(limits) if lift is None else bool(lift)
        for b in self.blocks:
            if not isinstance(b, Block):
                raise ValueError(f"every part of a Formulation must be a Block, got {type(b).__name__}")
        names = [b.name for b in self.blocks]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"block names must be unique; repeated: {dup} (give the blocks distinct name=...)")
        self._cache: dict[str, Any] = {}

    @property
    def blocks(self) -> list[Block]:
        out: list[Block] = [self.signal, *self.outputs]
        if self.objective is not None:
            out.append(self.objective)
        return out + self.limits + self.extra

    @property
    def structure(self) -> frozenset[str]:
        """The combined structure of the blocks (terms of :mod:`crident.formulations.structure`).

        The union of every block's terms, with ``SMOOTH`` and ``LINEAR`` kept only when every block
        declares them, and the derived ``CONVEX`` when every block is ``LINEAR`` or a
        ``QUADRATIC_OBJECTIVE``."""
        from crident.formulations import structure as S

        per = [b.structure for b in self.blocks]
        out: set[str] = set().union(*per) if per else set()
        for term in (S.SMOOTH, S.LINEAR):
            if not all(term in s for s in per):
                out.discard(term)
        if all(S.LINEAR in s or S.QUADRATIC_OBJECTIVE in s for s in per):
            out.add(S.CONVEX)
        return frozenset(out)

    def fingerprint(self) -> str:
        """A key that changes when the model changes: the identity, class and description of every
        block, in order, and the lifting flag.  Solvers cache compiled problems on it."""
        import hashlib
        import json

        parts = [bool(self.lift)] + [
            [id(b), type(b).__qualname__, json.dumps(b.describe(), sort_keys=True, default=repr)]
            for b in self.blocks
        ]
        return hashlib.sha1(json.dumps(parts, default=repr).encode()).hexdigest()

    @property
    def features(self) -> frozenset[str]:
        """Union of the blocks' features (read by the solver registry)."""
        f: set[str] = set()
        for b in self.blocks:
            f |= b.features
        return frozenset(f)

    def build(self, ops: Ops, values: dict[str, np.ndarray] | None = None,
              rng: np.random.Generator | None = None, backend: dict[str, Any] | None = None) -> Context:
        """Build every block into a context of the given realisation."""
        ctx = Context(ops, values=values, rng=rng, backend=backend)
        ctx.lift_signals = self.lift
        for b in self.blocks:
            ctx.begin_block(b.name)
            b.build(ctx)
        if ctx.objective is None:
            raise ValueError("the formulation has no objective: add an objective block (e.g. CrestFactor)")
        return ctx

    def initial_point(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A start point: every variable from its block's initialiser (random phases with ``rng``)."""
        values: dict[str, np.ndarray] = {}
        self.build(NumpyOps(), values=values, rng=rng)
        return values

    def complete(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``values`` with every lifted variable recomputed from the others (its defining expression).

        A backend that changes only the independent variables (the Pólya driver changes phases) calls
        this so that the lifted signal samples agree with them.
        """
        self.variable_specs()
        keep = {k: v for k, v in values.items() if k not in self._cache["lifted"]}
        out = dict(keep)
        self.build(NumpyOps(), values=out, rng=np.random.default_rng(0))
        return out

    def variable_specs(self) -> dict[str, Any]:
        """Name, size and bounds of every variable, in declaration order."""
        if "specs" not in self._cache:
            ctx = self.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
            self._cache["specs"] = ctx.variables
            self._cache["lifted"] = set(ctx.lifted)
        return self._cache["specs"]

    def evaluate(self, values: dict[str, np.ndarray]) -> Evaluation:
        """Evaluate signals, objective and constraint residuals at ``values`` (numpy realisation)."""
        vals = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in values.items()}
        self.variable_specs()
        if self._cache["lifted"] - vals.keys():  # lifted samples not given: their definitions
            vals = self.complete(vals)
        ctx = self.build(NumpyOps(), values=dict(vals), rng=None)
        res: dict[str, float] = {}
        for c in ctx.constraints:
            lhs = np.asarray(c.lhs, dtype=float).reshape(-1)
            if c.kind == "soc":
                res[c.name] = max(float(np.linalg.norm(lhs[1:]) - lhs[0]), 0.0)
            elif c.kind == "psd":
                M = lhs.reshape(c.dim, c.dim, order="F")
                res[c.name] = max(float(-np.linalg.eigvalsh(0.5 * (M + M.T))[0]), 0.0)
            elif c.kind == "le":
                r = float(np.max(lhs - c.bound, initial=0.0))
                res[c.name] = max(r, 0.0)
            else:
                res[c.name] = float(np.max(np.abs(lhs - c.bound), initial=0.0))
        for name, spec in ctx.variables.items():
            v = vals[name]
            r = float(max(np.max(spec.lb - v, initial=0.0), np.max(v - spec.ub, initial=0.0)))
            res[f"{name}.bounds"] = max(r, 0.0)
        sigs = {k: np.asarray(v, dtype=float) for k, v in ctx.signals.items()}
        names = {k: ctx.signal_info[k].channels for k in ctx.signals}
        return Evaluation(vals, sigs, names, float(np.asarray(ctx.objective, dtype=float)), res)

    def describe(self) -> dict[str, Any]:
        """JSON-ready description of every block."""
        return {"name": self.name, "blocks": [b.describe() for b in self.blocks],
                "features": sorted(self.features)}

    # convenience for the Pólya driver and reports
    def multisine(self) -> Multisine | None:
        return self.signal if isinstance(self.signal, Multisine) else None

    def crest_factor_objective(self) -> CrestFactor | None:
        return self.objective if isinstance(self.objective, CrestFactor) else None
