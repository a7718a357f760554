"""The declarative :class:`Formulation`: a set of blocks, built in dependency order into any backend."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import Context, LineForm, NumpyOps, Ops, VariableSpec
from crident.formulations.blocks import Block, Composite, check_name, combine_structure, order_blocks
from crident.formulations.digest import content_digest

from crident.errors import InputError, require_choice, require_finite
from crident.signals.limits import memory_budget

REALISATIONS = ("numpy", "casadi", "pyomo")
"""The realisations :meth:`Formulation.estimate_bytes` knows."""


@dataclass
class Evaluation:
    """A formulation evaluated at a point with the model's own numbers (numpy realisation).

    Attributes
    ----------
    values : dict
        Variable values by full name.
    signals : dict
        Every published signal, arrays ``(Ns, channels)``.
    channel_names : dict
        Channel names per signal.
    objective : float
        The objective: for a min-max objective block (one with ``objective_value``, e.g.
        :class:`~crident.formulations.CrestFactor`) the value recomputed from the signals (the crest
        factor itself, not the epigraph variable ``t``); otherwise the objective expression's value.
    residuals : dict
        Per constraint family, the largest violation (``max(lhs - ub, 0)`` for inequalities,
        ``max |lhs - value|`` for equalities), and for variable bounds under ``"<variable>.bounds"``.
    model_objective : float
        The value of the model's objective expression (the epigraph variable ``t`` for a min-max).
    solver_residuals : dict, optional
        Set by :meth:`Formulation.recompute`: the residuals of the values as the solver returned them
        (lifted samples included), beside ``residuals`` of the recomputed point.

    Notes
    -----
    A residual that is NaN (a NaN value, a NaN signal) counts as a violation: :attr:`max_residual` is
    then NaN and :meth:`feasible` is ``False``.
    """

    values: dict[str, np.ndarray]
    signals: dict[str, np.ndarray]
    channel_names: dict[str, list[str]]
    objective: float
    residuals: dict[str, float]
    model_objective: float = float("nan")
    solver_residuals: dict[str, float] | None = None

    @property
    def max_residual(self) -> float:
        """The largest residual (``0.0`` for none); NaN when any residual is NaN (NaN-safe, unlike
        Python's ``max``, which skips a NaN that is not first)."""
        return _nan_max(self.residuals.values())

    @property
    def solver_max_residual(self) -> float | None:
        """The largest of :attr:`solver_residuals` (NaN-safe), ``None`` when not set."""
        return None if self.solver_residuals is None else _nan_max(self.solver_residuals.values())

    def feasible(self, tol: float = 1e-6) -> bool:
        """True when every constraint family and bound holds to ``tol`` (finite, ``>= 0``); a NaN
        residual is infeasible."""
        tol = require_finite("tol", tol, nonnegative=True)
        r = self.max_residual
        return bool(r == r and r <= tol)


@dataclass(frozen=True)
class BuildSummary:
    """What a model declares, from one numpy build (:meth:`Formulation.summary`).

    Attributes
    ----------
    variables : dict of str to VariableSpec
        Every variable (name, size, bounds), in declaration order.
    lifted : frozenset of str
        The lifted variables (functions of the others).
    constraint_families : tuple of (str, str, int)
        ``(name, kind, rows)`` of every constraint family in build order (``kind``: ``eq``, ``le``, ``soc``,
        ``psd``).
    objective : Block or None
        The top-level block that set the objective (``None`` when it is nested in a composite).
    """

    variables: dict[str, VariableSpec]
    lifted: frozenset[str]
    constraint_families: tuple[tuple[str, str, int], ...]
    objective: Block | None


def _nan_max(values: Any) -> float:
    out = 0.0
    for v in values:
        v = float(v)
        if v != v:
            return float("nan")
        out = max(out, v)
    return out


def _worst(*xs: float) -> float:
    """NaN-safe ``max(0, *xs)``."""
    return _nan_max(xs)


def _all_blocks(blocks: Sequence[Block]) -> list[Block]:
    out: list[Block] = []
    for b in blocks:
        out.append(b)
        if isinstance(b, Composite):
            out += _all_blocks(b.children)
    return out


class Formulation:
    """A design or estimation task as a declarative model: a set of blocks connected by signal names.

    Every block declares the signals it ``reads`` and ``publishes``; :meth:`build` builds the blocks in
    dependency order (:func:`~crident.formulations.blocks.order_blocks`), so the order they are given
    in does not matter.  The slots ``signal``, ``outputs``, ``objective``, ``limits`` and ``blocks`` are
    a convenience: ``Formulation(blocks=[Multisine(L, name="r"), ClosedLoop(P, C), CrestFactor(("u",
    "y")), MoveLimit("u", 0.5)])`` is the same model as one given by slots.

    Parameters
    ----------
    signal : Block, optional
        The signal block that holds the decision variables (for example :class:`Multisine`).
    outputs : Block or sequence of Block, optional
        Predictor blocks (plants, recursions, closed loops) that publish further signals.
    objective : Block, optional
        The objective block (for example :class:`CrestFactor`).  Exactly one block must set an
        objective.
    limits : sequence of Block, optional
        Limit blocks.
    blocks : sequence of Block, optional
        Further blocks, sorted into the views below by their structure: the ``objective`` term makes
        the objective (when none is given), ``limits`` a limit, ``predictor`` an output, the first
        source (publishes, reads nothing) the signal (when none is given); the rest stay in ``extra``.
    name : str
        A label for exports.
    lift : bool or None
        Lift published signals to variables with defining equalities (see
        :meth:`~crident.formulations.algebra.Context.lift`): the same optimum, a sparser model.
        ``None`` (default) lifts when the model has limit blocks, where it pays: each limit or
        crest-factor row then touches one or two variables instead of every phase.

    Attributes
    ----------
    signal, outputs, objective, limits, extra
        Views of the set by role (lists may be extended; the model is always their union).

    Notes
    -----
    Block names must be unique; they become Pyomo block names and prefix variable and constraint
    names.  A signal read by no block's ``publishes`` is reported when the model is built; a cycle of
    reads raises at construction (feedback is declared inside :class:`ClosedLoop`).
    """

    def __init__(
        self,
        signal: Block | None = None,
        outputs: Block | Sequence[Block] = (),
        objective: Block | None = None,
        limits: Sequence[Block] = (),
        blocks: Sequence[Block] = (),
        name: str = "formulation",
        lift: bool | None = None,
    ) -> None:
        if isinstance(outputs, Block):
            outputs = [outputs]
        parts = [p for p in [signal, *outputs, objective, *limits, *blocks] if p is not None]
        for b in parts:
            if not isinstance(b, Block):
                raise InputError(f"every part of a Formulation must be a Block, got {type(b).__name__}")
        for b in _all_blocks(parts):
            check_name(getattr(b, "name", None), f"block name of {type(b).__name__}")
        if not isinstance(name, str):
            raise InputError(f"Formulation.name must be a string, got {name!r}")
        if lift is not None and not isinstance(lift, bool | np.bool_):
            raise InputError(f"Formulation.lift must be True, False or None, got {lift!r}")
        self.signal = signal
        self.outputs: list[Block] = list(outputs)
        self.objective = objective
        self.limits: list[Block] = list(limits)
        self.extra: list[Block] = []
        for b in blocks:
            st = b.structure
            if S.OBJECTIVE in st and self.objective is None:
                self.objective = b
            elif S.LIMITS in st:
                self.limits.append(b)
            elif S.PREDICTOR in st:
                self.outputs.append(b)
            elif self.signal is None and b.publishes and not b.reads:
                self.signal = b
            else:
                self.extra.append(b)
        self.name = name
        self.lift = bool(self.limits) if lift is None else bool(lift)
        names = [b.name for b in self._parts()]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise InputError(f"block names must be unique; repeated: {dup} (give the blocks distinct name=...)")
        self.blocks  # noqa: B018 - a cycle of reads is reported at construction
        self._memo: tuple[str, BuildSummary] | None = None
        self._pinned: list[str | None] = []  # the fingerprint while pinned (see :meth:`pinned`)
        self._pin_memo: dict[Any, Any] = {}

    @contextlib.contextmanager
    def pinned(self) -> Iterator[str]:
        """Compute :meth:`fingerprint` once and return that value inside the ``with`` block.

        A solve uses it: the model does not change while a backend solves it (backends never write to a
        formulation), and the content digest of a large model costs milliseconds each of the dozen times a
        solve asks.  Nested pins share the outermost value; a change made to the model inside the block is not
        seen until it ends.
        """
        outer = not self._pinned
        if outer:
            self._pin_memo: dict[Any, Any] = {}
        self._pinned.append(self._pinned[-1] if self._pinned else None)
        try:
            fp = self.fingerprint()
            self._pinned[-1] = fp
            yield fp
        finally:
            self._pinned.pop()
            if outer:
                self._pin_memo = {}

    def pin_memo(self) -> dict[Any, Any] | None:
        """A dict that lives as long as the outermost :meth:`pinned` block (``None`` outside one): what a solve
        derives from the unchanging model once (for example a backend's ``accepts`` verdict) goes in it."""
        return self._pin_memo if getattr(self, "_pinned", None) else None

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_pinned"] = []  # a pin belongs to the process that holds it
        state["_pin_memo"] = {}
        state["_memo"] = None  # a cached build summary holds the blocks' initialiser closures; rebuilt on demand
        return state

    def _parts(self) -> list[Block]:
        out: list[Block] = [] if self.signal is None else [self.signal]
        out += self.outputs
        if self.objective is not None:
            out.append(self.objective)
        return out + self.limits + self.extra

    @property
    def blocks(self) -> list[Block]:
        """Every block, in dependency order of their ports (stable: the given order where free; computed once
        per :meth:`pinned` block)."""
        memo = self.pin_memo() if hasattr(self, "_pin_memo") else None
        if memo is not None and "blocks" in memo:
            return list(memo["blocks"])
        out = order_blocks(self._parts())
        if memo is not None:
            memo["blocks"] = tuple(out)
        return out

    @property
    def structure(self) -> frozenset[str]:
        """The combined structure of the blocks (terms of :mod:`crident.formulations.structure`).

        The union of every block's terms, with ``SMOOTH`` and ``LINEAR`` kept only when every block
        declares them, and the derived ``CONVEX`` when every block is ``LINEAR`` or a
        ``QUADRATIC_OBJECTIVE``."""
        memo = self.pin_memo() if hasattr(self, "_pin_memo") else None
        if memo is not None and "structure" in memo:
            return memo["structure"]
        out = combine_structure([b.structure for b in self.blocks])
        if memo is not None:
            memo["structure"] = out
        return out

    def publisher(self, signal: str) -> Block | None:
        """The block that publishes ``signal`` (``None`` when none does)."""
        return next((b for b in self.blocks if signal in b.publishes), None)

    def fingerprint(self) -> str:
        """A key that changes when the model changes: the identity, class, description and content digest
        (:func:`crident.formulations.digest.content_digest`: every array's bytes, every attribute of the
        plants, controllers and models a block holds, its functions' code and closures) of every block, in
        order, and the lifting flag.  Solvers cache compiled problems on it, so a gain array changed in place
        or a function swapped on a block is compiled again.

        A block with a ``fingerprint_key()`` method gives that instead of its description and digest: a
        cheaper key that still changes whenever the block's model does (``LeastSquares`` gives a version
        number of its read-only data, so no fingerprint hashes the regressor).  Inside :meth:`pinned` the
        value computed on entry is returned."""
        pinned = getattr(self, "_pinned", None)
        if pinned and pinned[-1] is not None:
            return pinned[-1]
        import hashlib
        import json

        parts = [bool(self.lift)] + [
            (id(b), type(b).__qualname__, json.dumps(b.fingerprint_key(), sort_keys=True, default=repr))
            if hasattr(b, "fingerprint_key") else
            (id(b), type(b).__qualname__, json.dumps(b.describe(), sort_keys=True, default=repr), content_digest(b))
            for b in self.blocks
        ]
        return hashlib.sha1(repr(parts).encode()).hexdigest()

    def build(self, ops: Ops, values: dict[str, np.ndarray] | None = None,
              rng: np.random.Generator | None = None, backend: dict[str, Any] | None = None) -> Context:
        """Build every block, in dependency order, into a context of the given realisation."""
        blocks = self.blocks
        known = {s for b in blocks for s in b.publishes}
        for b in blocks:
            for s in b.reads:
                if s not in known:
                    raise InputError(f"signal {s!r} is not defined by any block (read by block {b.name!r}); "
                                     f"known: {sorted(known)}")
        ctx = Context(ops, values=values, rng=rng, backend=backend)
        ctx.lift_signals = self.lift
        for b in blocks:
            ctx.begin_block(b.name)
            b.build(ctx)
        if ctx.objective is None:
            raise InputError("the formulation has no objective: add an objective block (e.g. CrestFactor)")
        return ctx

    def initial_point(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A start point: every variable from its block's initialiser (random phases with ``rng``)."""
        values: dict[str, np.ndarray] = {}
        self.build(NumpyOps(), values=values, rng=rng)
        return values

    def summary(self) -> BuildSummary:
        """What one numpy build of the model declares (memoised on :meth:`fingerprint`, so never stale):
        the variables, the lifted ones, the constraint families and the objective block."""
        fp = self.fingerprint()
        if self._memo is None or self._memo[0] != fp:
            declared = self._declared_summary()
            if declared is not None:
                self._memo = (fp, declared)
                return declared
            ctx = self.build(NumpyOps(), values={}, rng=np.random.default_rng(0))
            fams = tuple((c.name, c.kind, int(c.size)) for c in ctx.constraints)
            obj = next((b for b in self.blocks if b.name == ctx.objective_block), None)
            self._memo = (fp, BuildSummary(ctx.variables, frozenset(ctx.lifted), fams, obj))
        return self._memo[1]

    def _declared_summary(self) -> BuildSummary | None:
        """The summary of a one-block model whose block states its variables without a build (a method
        ``declared_variables() -> dict[str, VariableSpec]``, full names; it then declares no constraint and no
        lifted variable and sets the objective, as :class:`~crident.formulations.LeastSquares` does), else
        ``None``.  ``tests/test_lstsq_explicit.py`` checks it equals the build's."""
        if len(self.blocks) != 1:
            return None
        block = self.blocks[0]
        declared = getattr(block, "declared_variables", None)
        if not callable(declared):
            return None
        return BuildSummary(dict(declared()), frozenset(), (), block)

    def _specs(self) -> tuple[dict[str, VariableSpec], frozenset[str]]:
        s = self.summary()
        return s.variables, s.lifted

    def constraint_families(self) -> tuple[tuple[str, str, int], ...]:
        """``(name, kind, rows)`` of every constraint family, in build order (:meth:`summary`)."""
        return self.summary().constraint_families

    def lifted(self) -> frozenset[str]:
        """Names of the lifted variables (functions of the others, recomputed by :meth:`complete`)."""
        return self._specs()[1]

    def complete(self, values: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """``values`` with every lifted variable recomputed from the others (its defining expression).

        A backend that changes only the independent variables (the Pólya driver changes phases) calls
        this so that the lifted signal samples agree with them.
        """
        lifted = self.lifted()
        out = {k: v for k, v in values.items() if k not in lifted}
        self.build(NumpyOps(), values=out, rng=np.random.default_rng(0))
        return out

    def variable_specs(self) -> dict[str, VariableSpec]:
        """Name, size and bounds of every variable, in declaration order (memoised on
        :meth:`fingerprint`, so never stale)."""
        return self._specs()[0]

    def evaluate(self, values: dict[str, np.ndarray]) -> Evaluation:
        """Evaluate signals, objective and constraint residuals at ``values`` (numpy realisation).

        ``objective`` is the min-max objective block's ``objective_value`` recomputed from the signals
        (the crest factor, not the epigraph variable) when the block has one; ``model_objective`` is the
        value of the objective expression.
        """
        return self._evaluate(values, self.lifted())

    def _evaluate(self, values: dict[str, np.ndarray], lifted: frozenset[str]) -> Evaluation:
        vals = {k: np.asarray(v, dtype=float).reshape(-1) for k, v in values.items()}
        fast = None if lifted else self._explicit_evaluation(vals)
        if fast is not None:
            return fast
        if lifted - vals.keys():  # lifted samples not given: their definitions
            vals = self.complete(vals)
        ctx = self.build(NumpyOps(), values=dict(vals), rng=None)
        res: dict[str, float] = {}
        for c in ctx.constraints:
            lhs = np.asarray(c.lhs, dtype=float).reshape(-1)
            if not np.all(np.isfinite(lhs)):
                res[c.name] = float("nan")  # a NaN or inf row is a violation, whatever its kind
            elif c.kind == "soc":
                res[c.name] = _worst(float(np.linalg.norm(lhs[1:]) - lhs[0]))
            elif c.kind == "psd":
                M = lhs.reshape(c.dim, c.dim, order="F")
                res[c.name] = _worst(float(-np.linalg.eigvalsh(0.5 * (M + M.T))[0]))
            elif c.kind == "le":
                res[c.name] = _worst(float(np.max(lhs - c.bound, initial=0.0)))
            else:
                res[c.name] = _worst(float(np.max(np.abs(lhs - c.bound), initial=0.0)))
        for name, spec in ctx.variables.items():
            v = vals[name]
            if np.any(np.isnan(v)):
                res[f"{name}.bounds"] = float("nan")
                continue
            res[f"{name}.bounds"] = _worst(float(np.max(spec.lb - v, initial=0.0)),
                                           float(np.max(v - spec.ub, initial=0.0)))
        sigs = {k: np.asarray(v, dtype=float) for k, v in ctx.signals.items()}
        names = {k: ctx.signal_info[k].channels for k in ctx.signals}
        model_obj = float(np.asarray(ctx.objective, dtype=float))
        obj_block = next((b for b in self.blocks if b.name == ctx.objective_block), None)
        recompute = getattr(obj_block, "objective_value", None)
        obj = float(recompute(sigs)) if callable(recompute) else model_obj
        return Evaluation(vals, sigs, names, obj, res, model_obj)

    def _explicit_evaluation(self, vals: dict[str, np.ndarray]) -> Evaluation | None:
        """The evaluation of a model that is one explicit linear residual naming its signal
        (:func:`crident.formulations.residual.explicit_residual`), computed as ``A x - b`` without a numpy
        build: the same signal, objective (its sum of squares) and bound residuals as the build gives (to
        rounding: one product per part instead of one product of the shared matrix).  ``None`` when the
        model is not one, or ``vals`` is not exactly its variable."""
        from crident.formulations.residual import explicit_residual

        data = explicit_residual(self)
        if data is None or data.signal is None or list(vals) != [data.variable] \
                or vals[data.variable].size != data.size:
            return None
        x = vals[data.variable]
        spec = self.summary().variables[data.variable]
        R = data.signal_value(x)
        obj = float((R * R).sum())
        if np.isnan(x).any():
            bounds = float("nan")
        else:
            bounds = _worst(max(0.0, float((spec.lb - x).max(initial=0.0))),
                            max(0.0, float((x - spec.ub).max(initial=0.0))))
        return Evaluation(dict(vals), {data.signal: R}, {data.signal: list(data.channels)}, obj,
                          {f"{data.variable}.bounds": bounds}, obj)

    def recompute(self, values: dict[str, np.ndarray]) -> Evaluation:
        """Evaluate at the independent variables of ``values`` with every lifted variable recomputed.

        Every lifted variable (the samples of a lifted signal, a closed loop's per-line amplitudes) is
        dropped and recomputed from its definition (:meth:`complete`), so the signals of the result are
        always the model's response to the exported decision variables (for a plant, its periodic
        steady state under the exported ``u``), even when the solver stopped at an infeasible iterate
        whose lifted samples disagree with them.  The residuals of ``values`` as given are kept in
        ``solver_residuals``.

        Parameters
        ----------
        values : dict
            Variable values by full name (as a solver returns them).

        Returns
        -------
        Evaluation
            The evaluation at the recomputed point, with ``solver_residuals`` set.
        """
        lifted = self.lifted()
        if not lifted & values.keys():  # nothing to recompute: the values as given are the exported point
            ev = self._evaluate(values, lifted)
            ev.solver_residuals = dict(ev.residuals)
            return ev
        raw = self._evaluate(values, lifted)
        ev = self._evaluate({k: v for k, v in values.items() if k not in lifted}, lifted)
        ev.solver_residuals = raw.residuals
        return ev

    def memory_breakdown(self, realisation: str = "casadi") -> dict[str, int]:
        """Estimated bytes of building the model in ``realisation``, by part (see :meth:`estimate_bytes`).

        Returns
        -------
        dict
            ``"synthesis_matrices"`` (sparse ``(Ns, 2 n)`` matrices kept per channel of every line form),
            ``"synthesis_work"`` (the dense temporaries of the largest one), ``"backend_copies"`` (the
            backend's copy of the matrices: CasADi ``DM``, Pyomo expression terms), ``"variables"``,
            ``"constraints"`` and ``"samples"``; bytes each.
        """
        require_choice("realisation", realisation, REALISATIONS)
        ops = _SizeOps()
        ctx = self.build(ops, values={}, rng=np.random.default_rng(0))
        n_var = sum(v.size for v in ctx.variables.values())
        n_rows = sum(c.size for c in ctx.constraints)
        per_var, per_row, per_term, per_dm = {"numpy": (8, 24, 0, 0), "casadi": (64, 64, 0, 16),
                                              "pyomo": (400, 400, 200, 0)}[realisation]
        out = {"synthesis_matrices": 0, "synthesis_work": 0, "backend_copies": 0,
               "variables": per_var * n_var, "constraints": per_row * n_rows,
               "samples": 8 * 3 * ops.samples}
        if realisation == "numpy":  # FFT synthesis: O(Ns m) per signal, no matrix
            out["synthesis_work"] = max((16 * (Ns // 2 + 1) * m for Ns, _n, m in ops.ffts), default=0)
            return out
        work = 0
        for Ns, nnz_cols, n in ops.forms.values():  # LineForm.matrices: E, Z, [Re, -Im] dense; csr kept
            work = max(work, 16 * Ns * n * 3)
            for cols in nnz_cols:
                nnz = Ns * cols
                out["synthesis_matrices"] += 12 * nnz + 4 * (Ns + 1)
                out["backend_copies"] += (per_dm + per_term) * nnz
        for Ns, n, m in ops.splits:  # synthesize_split: dense line basis and its two real parts
            work = max(work, 32 * Ns * n)
            out["backend_copies"] += m * 2 * Ns * n * (8 if realisation == "casadi" else 12 + per_term)
        out["synthesis_work"] = work
        return out

    def estimate_bytes(self, realisation: str = "casadi") -> int:
        """An estimate (not a measurement) of the peak bytes of building the model in ``realisation``.

        Computed before building, by one build of the numpy realisation (FFT synthesis, ``O(Ns)`` memory
        per signal) that records the size of every line form: the symbolic realisations ("casadi",
        "pyomo") build per channel of every line form a sparse ``(Ns, 2 n)`` synthesis matrix (12 bytes
        per nonzero; ``n`` lines, zero coefficients dropped) from dense temporaries (the complex line
        basis and products, 48 ``Ns n`` bytes), and copy it into the backend (CasADi ``DM``: 16 bytes per
        nonzero; Pyomo: an expression term, about 200 bytes each); the variables and constraint rows
        add a per-entry cost (numpy 8 / 24, CasADi 64 / 64, Pyomo 400 / 400 bytes).  The solver's own
        memory (Jacobian, factorisation) comes on top.

        Parameters
        ----------
        realisation : {"numpy", "casadi", "pyomo"}

        Returns
        -------
        int
            Estimated bytes (the sum of :meth:`memory_breakdown`).
        """
        return int(sum(self.memory_breakdown(realisation).values()))

    def describe(self) -> dict[str, Any]:
        """JSON-ready description of every block and the model's structure."""
        return {"name": self.name, "blocks": [b.describe() for b in self.blocks],
                "structure": sorted(self.structure)}


class _SizeOps(NumpyOps):
    """The numpy realisation, recording the size of every synthesis a symbolic build would make."""

    def __init__(self) -> None:
        self.forms: dict[int, tuple[int, list[int], int]] = {}  # per shared cache: (Ns, nnz columns/ch, n)
        self.splits: list[tuple[int, int, int]] = []
        self.ffts: list[tuple[int, int, int]] = []
        self.samples = 0

    def synthesize(self, form: LineForm) -> Any:
        key = id(form._cache)
        if key not in self.forms:
            nz = [2 * int(np.count_nonzero(form.coef[:, c])) for c in range(form.channels)]
            self.forms[key] = (int(form.Ns), nz, form.n_lines)
        self.ffts.append((int(form.Ns), form.n_lines, form.channels))
        self.samples += int(form.Ns) * form.channels
        return super().synthesize(form)

    def synthesize_split(self, indices: np.ndarray, Ns: int, re: Any, im: Any) -> Any:
        m = self.ncols(re)
        self.splits.append((int(Ns), int(np.asarray(indices).size), m))
        self.ffts.append((int(Ns), int(np.asarray(indices).size), m))
        self.samples += int(Ns) * m
        return super().synthesize_split(indices, Ns, re, im)


def check_build_memory(formulation: Formulation, realisation: str, budget: Any = None) -> int:
    """Refuse a build whose estimated memory exceeds the budget, before building.

    Parameters
    ----------
    formulation : Formulation
        The model.
    realisation : {"numpy", "casadi", "pyomo"}
        The realisation about to be built.
    budget : int, optional
        Bytes; default :func:`crident.signals.limits.memory_budget` (2 GiB, or
        ``$CRIDENT_MEMORY_BUDGET``).

    Returns
    -------
    int
        The estimate (:meth:`Formulation.estimate_bytes`), bytes, when within the budget.

    Raises
    ------
    InputError
        The estimate exceeds the budget; the message gives it in GiB and the advice.
    """
    if not isinstance(formulation, Formulation):
        raise InputError(f"formulation must be a Formulation, got {type(formulation).__name__}")
    limit = memory_budget(budget)
    est = formulation.estimate_bytes(realisation)
    if est > limit:
        raise InputError(
            f"building {formulation.name!r} in the {realisation} realisation needs an estimated "
            f"{est / 1024**3:.3g} GiB ({est} bytes; its dense synthesis matrices grow as Ns x 2n per "
            f"channel), more than the memory budget of {limit / 1024**3:.3g} GiB: use solver='polya', which "
            f"synthesises by FFT, or fewer lines / a shorter period, or raise the budget (budget=..., or "
            f"CRIDENT_MEMORY_BUDGET in bytes)")
    return est
