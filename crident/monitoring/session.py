"""The identification-test session: design a stage, run a cycle, estimate, bound, judge, decide; saved every cycle.

A :class:`Session` works in a session folder ``out``:

* ``out/state.json``: the whole state (:func:`crident.io.write_state`: temporary file, fsync, rename, checksum),
  rewritten after every cycle: the spec, the position (stage, cycles done), the current stage's design (its
  period and, open loop, its layout) and record so far, the plant's (or the loop's) state, and one entry per
  cycle with its decision;
* ``out/<stage>-c<cycle>/`` (:class:`crident.io.SessionDir` stages, one per cycle): ``cycle.csv`` (the cycle's
  ``u``, ``y`` and, simulated, ``y_clean`` and ``noise``), ``analysis.json`` (every number of the analysis),
  ``decision.json`` and the plots;
* ``out/summary.json``, ``out/summary.md``: every stage and decision so far (rewritten atomically).

Order within a cycle: run (or take) the cycle, analyse, write the cycle's folder, then the state.  A process
killed before the state is written leaves the previous state; the resumed session runs that cycle again
(its folder is replaced by the same content), so no cycle is lost or repeated.

Determinism: the noise of simulated cycle ``c`` (1-based) of stage ``s`` (0-based) is drawn from
``numpy.random.default_rng(numpy.random.SeedSequence([seed, s, c]))``; the plant state is carried in the state
file (repr-exact floats), so a resumed session equals an uninterrupted one to the last bit.

Resume cost: a resumed session does not rebuild the current stage's design (a recipe such as a Table 11 stage runs
Polya's search, about 2 CPU s at ``Ns = 916``): its cycles read the period and the layout that the state saved at
the stage start (``Layout.to_dict``, repr-exact).  A state without the layout (a design without one) rebuilds it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import InputError, SolveFailed, as_float_array
from crident.monitoring.analysis import CycleAnalysis, analyse, design_controller
from crident.monitoring.decision import CRITERIA, decide
from crident.monitoring.spec import SessionSpec, design_cycle, spec_differences, ss_from_dict, ss_to_dict

__all__ = ["STATE_FILE", "Session"]

STATE_FILE = "state.json"
"""The session's state file inside its folder."""

STATE_VERSION = 1


def _matrix(x: Any) -> list[list[float]]:
    return np.asarray(x, dtype=float).tolist()


def _ss_dict(K: Any) -> dict[str, Any]:
    return ss_to_dict(K)


def _ss_from(d: dict[str, Any]) -> Any:
    return ss_from_dict(d)


class Session:
    """A monitoring session on the folder ``out`` (module notes).

    Parameters
    ----------
    spec : SessionSpec
        What to run.
    out : str or Path
        The session folder (created); a folder that already holds a session is refused (use :meth:`resume`).
    command : str, optional
        The command recorded in the manifest.

    Attributes
    ----------
    spec : SessionSpec
    out : Path
    state : dict
        The saved state (module notes); ``state["entries"]`` lists every cycle with its decision.
    last_analysis : CycleAnalysis or None
        The analysis of the last cycle run by this process.
    """

    def __init__(self, spec: SessionSpec, out: str | Path, *, command: str = "crident monitor",
                 _state: dict[str, Any] | None = None) -> None:
        from crident.io import SessionDir

        if not isinstance(spec, SessionSpec):
            raise InputError(f"spec must be a SessionSpec, got {type(spec).__name__}")
        self.spec = spec
        self.dir = SessionDir(out, command=command)
        self.out = self.dir.out
        self.last_analysis: CycleAnalysis | None = None
        self._plant_ss: Any = None
        self._designs: dict[int, Any] = {}
        self._layouts: dict[int, Any] = {}
        if _state is None:
            if (self.out / STATE_FILE).exists():
                raise InputError(f"--out: {self.out} holds a session already ({self.out / STATE_FILE}); resume it "
                                 "(Session.resume, --resume) or choose another folder")
            self.state: dict[str, Any] = {"version": STATE_VERSION, "spec": spec.to_dict(), "status": "running",
                                          "stage": 0, "cycle": 0, "design": None, "layout": None, "u": [], "y": [],
                                          "plant_state": None, "loop_state": None, "controller": None,
                                          "outputs": None, "last_model": None, "loop": None, "entries": []}
            self._start_stage(0, None)
            self._save()
        else:
            self.state = _state

    # ------------------------------------------------------------------ resume
    @classmethod
    def resume(cls, out: str | Path, spec: SessionSpec | None = None, *, force: bool = False,
               command: str = "crident monitor") -> Session:
        """Continue the session saved in ``out`` where it stopped.

        Parameters
        ----------
        out : str or Path
            The session folder.
        spec : SessionSpec, optional
            The spec to continue with; default the saved one.  A spec that differs from the saved one is
            refused, naming what changed, unless ``force``.
        force : bool
            Continue with a changed ``spec`` (the current stage keeps the design and controller it started with;
            the changed fields apply from the next cycle on, e.g. a larger ``max_cycles``, and to later stages).

        Raises
        ------
        InputError
            No state file, a truncated or corrupted one (its path named), or a changed spec without ``force``.
        """
        from crident.errors import require_bool
        from crident.io import check_out_dir, read_state

        force = require_bool("force", force)
        path = check_out_dir(out) / STATE_FILE
        if not path.exists():
            raise InputError(f"--out: {path.parent} holds no session to resume ({path} does not exist)")
        state = read_state(path)
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION or "spec" not in state:
            raise InputError(f"state file {path}: not a monitoring session state (version {STATE_VERSION})")
        saved = SessionSpec.from_dict(state["spec"])
        if spec is None:
            spec = saved
        else:
            diff = spec_differences(state["spec"], spec.to_dict())
            if diff and not force:
                raise InputError(f"spec: the spec differs from the session's saved spec in {', '.join(diff[:8])}"
                                 f"{' ...' if len(diff) > 8 else ''}; pass force=True (--force) to continue with it")
            if diff:
                if state["stage"] >= len(spec.stages):
                    raise InputError(f"spec.stages: the session is at stage {state['stage'] + 1}; the new spec has "
                                     f"{len(spec.stages)} stage(s)")
                state = dict(state, spec=spec.to_dict())
        session = cls(spec, out, command=command, _state=state)
        session.clear_leftovers()
        session._write_summary()  # a process killed between the state and the summary left an older summary
        return session

    def clear_leftovers(self) -> list[str]:
        """Remove what a killed process left in the session folder: temporary files of the state, summary and
        manifest writes, and the temporary folder of the cycle it was writing; returns their names."""
        done = []
        for name in (STATE_FILE, "summary.json", "summary.md", "manifest.json"):
            for tmp in sorted(self.out.glob(f".{name}.*.tmp")):
                tmp.unlink(missing_ok=True)
                done.append(tmp.name)
        if not self.finished:
            st = self.spec.stages[self.stage_index]
            done += self.dir.recover(f"{st.name}-c{self.cycle_index + 1:02d}")
        return done

    # ------------------------------------------------------------------ properties
    @property
    def finished(self) -> bool:
        """The session halted (a decision ``halt``)."""
        return self.state["status"] == "finished"

    @property
    def entries(self) -> list[dict[str, Any]]:
        """One entry per cycle run: stage, cycle, folder, decision and summary numbers."""
        return list(self.state["entries"])

    @property
    def stage_index(self) -> int:
        """The current stage (0-based)."""
        return int(self.state["stage"])

    @property
    def cycle_index(self) -> int:
        """Cycles done in the current stage."""
        return int(self.state["cycle"])

    @property
    def Ns(self) -> int:
        """The current stage's period, samples."""
        return len(self.state["design"])

    @property
    def controller(self) -> Any:
        """The current closed-loop stage's controller as a :class:`crident.systems.DiscreteSS` (``None`` in open
        loop or for user data)."""
        c = self.state.get("controller")
        return None if c is None else _ss_from(c)

    def expected_cycle(self) -> str:
        """``"<stage> cycle <n>"``: the next cycle, as messages name it."""
        return f"{self.spec.stages[self.stage_index].name} cycle {self.cycle_index + 1}"

    # ------------------------------------------------------------------ stage start
    def _design_object(self, index: int) -> Any:
        if index not in self._designs:
            self._designs[index] = self.spec.stage_design(index)
        return self._designs[index]

    def _stage_layout(self, index: int) -> Any:
        """The layout of stage ``index``'s design: the design object's when this process built it, else (a resumed
        session, at the current stage) the one the state saved at the stage start, else the rebuilt design's."""
        if index in self._designs:
            return getattr(self._designs[index], "layout", None)
        if index == self.stage_index and self.state.get("layout") is not None:
            if index not in self._layouts:
                from crident.signals.layout import Layout

                self._layouts[index] = Layout.from_dict(self.state["layout"])
            return self._layouts[index]
        return getattr(self._design_object(index), "layout", None)

    def _start_stage(self, index: int, analysis: CycleAnalysis | None,
                     loop: tuple[dict[str, Any] | None, dict[str, Any] | None] | None = None) -> None:
        """Fix the design (and, closed loop, the controller) of stage ``index`` into the state."""
        st = self.spec.stages[index]
        des = self._design_object(index)
        if hasattr(des, "prepare") and callable(des.prepare):
            from crident.monitoring.analysis import steady_state_gain
            from crident.systems import to_discrete

            model = None if analysis is None else analysis.model
            des.prepare({"stage": index, "analysis": analysis, "model": model,
                         "gain": None if model is None else steady_state_gain(to_discrete(model, self.spec.T))})
        x = design_cycle(des, index)
        lags = self.spec.stage_lags(index)
        if lags is not None and lags >= x.shape[0]:
            raise InputError(f"stages[{index}].lags: the lag window ({lags}) must be shorter than one cycle of the "
                             f"stage (Ns = {x.shape[0]} samples)")
        T_des = getattr(des, "T", None)
        if T_des is not None and abs(float(T_des) - self.spec.T) > 1e-12 * self.spec.T:
            raise InputError(f"stages[{index}]: the design's T = {T_des} differs from session.T = {self.spec.T}")
        kind = getattr(des, "kind", None)
        if kind is not None and kind != st.kind:
            raise InputError(f"stages[{index}]: the design is {kind!r} loop, the stage says {st.kind!r}")
        if st.kind == "closed" and loop is None and analysis is None and not self.state["entries"] \
                and self.spec.gate != "off":
            raise InputError(f"policy.gate: stage {index + 1} ({st.name!r}) is a closed-loop stage with no analysed "
                             "cycle before it, so the closed-loop safety gate has no data to check its controller "
                             "against; run an open-loop stage first or set policy.gate = 'off'")
        ctrl, info = (None, None) if st.kind == "open" else (loop or self._closed_loop(index, analysis))
        lay = getattr(des, "layout", None) if st.kind == "open" else None
        lay_doc = lay.to_dict() if callable(getattr(lay, "to_dict", None)) else None
        if st.kind == "closed" and ctrl is None and self.spec.plant.source == "simulate":
            raise InputError(f"stages[{index}]: a closed-loop stage needs a controller: give the design a controller "
                             "or run an open-loop stage before it (its last fit designs one)")
        self.state.update(stage=index, cycle=0, design=_matrix(x), layout=lay_doc, u=[], y=[], controller=ctrl,
                          loop=info, loop_state=None)

    def _closed_loop(self, index: int, analysis: CycleAnalysis | None
                     ) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
        """The controller of closed-loop stage ``index`` (the design's, else the session's controller designed on
        the last fitted model with the stage's ``uwt_scale``) as a state-space dict, and its loop's stability on
        the simulated plant (``None`` for user data)."""
        from crident.systems import interconnect, to_discrete

        st = self.spec.stages[index]
        K = getattr(self._design_object(index), "controller", None)
        model = analysis.model if analysis is not None else (
            None if self.state.get("last_model") is None else _ss_from(self.state["last_model"]))
        if K is None:
            if model is None:
                return None, {"stable": False, "spectral_radius": None,
                              "reason": "no fitted model to design the controller on"}
            K = design_controller(model, self.spec.controller, self.spec.T, st.uwt_scale)
            designed_on: dict[str, Any] | None = _ss_dict(to_discrete(model, self.spec.T))
        else:
            designed_on = None
        gate = None
        if self.spec.gate != "off":
            gate, K = self._gate(index, analysis, K)
            if K is None:
                return None, {"stable": None, "spectral_radius": None, "gate": gate, "model": designed_on,
                              "reason": "refused by the closed-loop safety gate"}
        ctrl = _ss_dict(to_discrete(K, self.spec.T))
        info: dict[str, Any] = {}
        if gate is not None:
            info["gate"] = gate
        if designed_on is not None:
            info["model"] = designed_on  # the fitted model the controller was designed on
        if self.spec.plant.source != "simulate":
            return ctrl, info or None
        cl = interconnect(self._plant(), _ss_from(ctrl))
        return ctrl, {"stable": bool(cl.stable), "spectral_radius": float(cl.spectral_radius), **info}

    def _gate(self, index: int, analysis: CycleAnalysis | None, K: Any) -> tuple[dict[str, Any], Any]:
        """The closed-loop safety gate (:func:`crident.monitoring.gate.gate_controller`) on the controller ``K`` of
        closed-loop stage ``index``, from the last analysed cycle (the fitted model and ``P~`` on the band): the
        gate's record and the controller the stage runs (``None``: refused)."""
        from crident.monitoring.gate import GateResult, gate_controller

        st = self.spec.stages[index]
        own = getattr(self._design_object(index), "controller", None) is not None
        if analysis is None:
            res = GateResult(mode=self.spec.gate, action="refused", printed_uwt_scale=None if own else st.uwt_scale,
                             uwt_scale=None, reason="no analysed cycle to check the controller against (the last "
                             "cycle was not analysed)", factor=self.spec.gate_factor, steps=self.spec.gate_steps)
            return res.to_dict(), None
        res, K2 = gate_controller(analysis.model, analysis.full_bound.estimate, T=self.spec.T, mode=self.spec.gate,
                                  controller=K if own else None, controller_spec=self.spec.controller,
                                  uwt_scale=st.uwt_scale, factor=self.spec.gate_factor, steps=self.spec.gate_steps,
                                  band=analysis.band)
        return res.to_dict(), K2

    # ------------------------------------------------------------------ cycles
    def _plant(self) -> Any:
        if self._plant_ss is None:
            from crident.systems import to_discrete

            self._plant_ss = to_discrete(self.spec.plant.plant(), self.spec.T)
        return self._plant_ss

    def simulate_cycle(self) -> dict[str, np.ndarray]:
        """Run the next cycle on the spec's plant (no state change): ``u``, ``y``, ``y_clean``, ``noise`` and the
        plant's (or loop's) final state ``x``."""
        if self.spec.plant.source != "simulate":
            raise InputError("plant.source is 'user': supply the cycles with Session.feed(u_cycle, y_cycle)")
        P = self._plant()
        s, c = self.stage_index, self.cycle_index + 1
        x_design = np.asarray(self.state["design"], dtype=float)
        rng = np.random.default_rng(np.random.SeedSequence([self.spec.seed, s, c]))
        noise = np.sqrt(self.spec.plant.noise_variance) * rng.standard_normal((x_design.shape[0], P.outputs))
        xp = np.zeros(P.A.shape[0]) if self.state["plant_state"] is None else np.asarray(self.state["plant_state"])
        if self.spec.stages[s].kind == "open":
            if x_design.shape[1] != P.inputs:
                raise InputError(f"stages[{s}]: the design has {x_design.shape[1]} channel(s), the plant "
                                 f"{P.inputs} input(s)")
            y_clean, xs = P.simulate(x_design, xp)
            return {"u": x_design, "y": y_clean + noise, "y_clean": y_clean, "noise": noise, "x": xs[-1]}
        from crident.systems import interconnect

        K = _ss_from(self.state["controller"])
        cl = interconnect(P, K)
        if x_design.shape[1] != P.outputs:
            raise InputError(f"stages[{s}]: the reference has {x_design.shape[1]} channel(s), the plant "
                             f"{P.outputs} output(s)")
        x0 = (np.concatenate([xp, np.zeros(K.A.shape[0])]) if self.state["loop_state"] is None
              else np.asarray(self.state["loop_state"]))
        p, m = P.outputs, P.inputs
        w = np.hstack([x_design, np.zeros((x_design.shape[0], m + p)), noise])
        out, xs = cl.system.simulate(w, x0)
        y_clean, u = out[:, :p], out[:, p:]
        return {"u": u, "y": y_clean + noise, "y_clean": y_clean, "noise": noise, "r": x_design, "x": xs[-1]}

    def step(self) -> dict[str, Any]:
        """Run the next simulated cycle, analyse and decide, save; returns the cycle's entry."""
        if self.finished:
            raise InputError(f"the session in {self.out} has halted; nothing to run")
        data = self.simulate_cycle()
        return self._cycle(data)

    def feed(self, u_cycle: Any, y_cycle: Any = None, *, T: float | None = None) -> dict[str, Any]:
        """Analyse one cycle a user supplies (measured ``u`` and ``y``); returns the cycle's entry.

        Parameters
        ----------
        u_cycle : array_like, shape (Ns, m), or ExperimentRecord
            The cycle's plant inputs (a record of one cycle carries ``y``, ``T`` and its period).
        y_cycle : array_like, shape (Ns, p)
            The cycle's measured outputs.
        T : float, optional
            The data's sampling time, min (checked against the session's).

        Raises
        ------
        InputError
            A cycle of the wrong length, with NaN or inf, with another sampling time or period, or with other
            channels than the session's cycles so far; the message names the cycle.
        """
        if self.finished:
            raise InputError(f"the session in {self.out} has halted; it takes no more cycles")
        where = self.expected_cycle()
        Ns = self.Ns
        from crident.record import ExperimentRecord

        if isinstance(u_cycle, ExperimentRecord):
            rec = u_cycle
            if y_cycle is not None:
                raise InputError(f"{where}: give a record or u and y, not both")
            if rec.period is not None and int(rec.period) != Ns:
                raise InputError(f"{where}: the record's period is {rec.period} samples; the stage's period is {Ns}")
            if T is not None and abs(float(T) - float(rec.T)) > 0:
                raise InputError(f"{where}: T = {T} differs from the record's T = {rec.T}")
            T = float(rec.T)
            u_cycle, y_cycle = rec.u, rec.y
        if T is not None:
            from crident.errors import require_finite

            Tv = require_finite(f"{where}: T", T, positive=True)
            if abs(Tv - self.spec.T) > 1e-12 * self.spec.T:
                raise InputError(f"{where}: the data's sampling time T = {Tv} min differs from the session's "
                                 f"T = {self.spec.T} min (a changed period)")
        if y_cycle is None:
            raise InputError(f"{where}: y_cycle is required")
        u = as_float_array(f"{where}: u_cycle", u_cycle, ndim=2) if np.ndim(u_cycle) == 2 else \
            as_float_array(f"{where}: u_cycle", np.reshape(np.asarray(u_cycle, dtype=float), (-1, 1)), ndim=2)
        y = as_float_array(f"{where}: y_cycle", y_cycle, ndim=2) if np.ndim(y_cycle) == 2 else \
            as_float_array(f"{where}: y_cycle", np.reshape(np.asarray(y_cycle, dtype=float), (-1, 1)), ndim=2)
        for name, a in (("u_cycle", u), ("y_cycle", y)):
            if a.shape[0] != Ns:
                raise InputError(f"{where}: {name} has {a.shape[0]} samples; one cycle of the stage is Ns = {Ns}")
        kind = self.spec.stages[self.stage_index].kind
        m_design = len(self.state["design"][0])
        if kind == "open" and u.shape[1] != m_design:
            raise InputError(f"{where}: u_cycle has {u.shape[1]} channel(s); the design has {m_design}")
        if kind == "closed" and y.shape[1] != m_design:
            raise InputError(f"{where}: y_cycle has {y.shape[1]} channel(s); the reference has {m_design}")
        p0 = self.state.get("outputs")
        if p0 is not None and y.shape[1] != p0:
            raise InputError(f"{where}: y_cycle has {y.shape[1]} channel(s); the session's cycles have {p0}")
        return self._cycle({"u": u, "y": y})

    def _cycle(self, data: dict[str, Any]) -> dict[str, Any]:
        from crident import interrupt
        from crident.io import write_json, write_signals_csv
        from crident.record import ExperimentRecord

        s = self.stage_index
        st = self.spec.stages[s]
        c = self.cycle_index + 1
        u_all = np.vstack([np.asarray(self.state["u"], dtype=float).reshape(-1, data["u"].shape[1]), data["u"]])
        y_all = np.vstack([np.asarray(self.state["y"], dtype=float).reshape(-1, data["y"].shape[1]), data["y"]])
        record = ExperimentRecord(u_all, y_all, self.spec.T, period=self.Ns)
        layout = self._stage_layout(s) if st.kind == "open" else None
        analysis: CycleAnalysis | None = None
        error = None
        if c - st.skip_cycles >= 2:
            try:
                analysis = analyse(record, skip=st.skip_cycles, layout=layout, level=self.spec.level,
                                   fit=self.spec.fit, controller=self.spec.controller, T=self.spec.T,
                                   uwt_scale=st.uwt_scale, weight=self.spec.weight.weight(), seed=self.spec.seed,
                                   method=self.spec.method, lags=self.spec.stage_lags(s), form=self.spec.form)
            except InputError as exc:
                error = "analysis refused: " + " ".join(str(exc).split())
            except SolveFailed as exc:
                error = "solve failed: " + " ".join(str(exc).split())
        else:
            error = f"{c - st.skip_cycles} kept cycle(s): the ETFE bound needs 2"
        failure = error if analysis is None and c - st.skip_cycles >= 2 else None
        next_kind = self.spec.stages[s + 1].kind if s + 1 < len(self.spec.stages) else None
        if analysis is not None:
            from crident.systems import to_discrete

            last_model: Any = _ss_dict(to_discrete(analysis.model, self.spec.T))
        else:
            last_model = self.state.get("last_model")
        loop = None
        if next_kind == "closed" and c == st.max_cycles:
            saved, self.state = self.state, dict(self.state, last_model=last_model)
            try:
                loop = self._closed_loop(s + 1, analysis)
            finally:
                self.state = saved
        info = None if loop is None else loop[1]
        gate = None if info is None else info.get("gate")
        dec = decide(None if analysis is None else analysis.criteria(), cycle=c, max_cycles=st.max_cycles,
                     next_kind=next_kind, share=self.spec.share,
                     next_stable=None if info is None else info.get("stable"), failure=failure,
                     next_gate=None if gate is None else bool(gate["passed"]))
        folder = f"{st.name}-c{c:02d}"
        entry = {"stage": s, "stage_name": st.name, "kind": st.kind, "cycle": c, "folder": folder,
                 "analysed": analysis is not None, "error": error, "decision": dec.to_dict(),
                 "numbers": _numbers(analysis), "next_loop": None if loop is None else loop[1]}
        if dec.action == "redesign":
            entry["redesign"] = self._suggestion(analysis, last_model)
        title = f"{st.name} cycle {c}"
        replace = folder in self.dir.stages() or (self.out / folder).exists()
        with self.dir.stage(folder, replace=replace) as sd:
            sig = {"u": data["u"], "y": data["y"]}
            for k in ("y_clean", "noise", "r"):
                if k in data:
                    sig[k] = data[k]
            write_signals_csv(sd / "cycle.csv", self.spec.T, sig)
            write_json(sd / "decision.json", {**entry, "title": title})
            if analysis is not None:
                write_json(sd / "analysis.json", analysis.to_dict())
                if self.spec.plots:
                    analysis.plot(sd.path, title=title)
        new = dict(self.state)
        new["entries"] = [*self.state["entries"], entry]
        new["u"], new["y"] = _matrix(u_all), _matrix(y_all)
        new["cycle"] = c
        new["outputs"] = int(data["y"].shape[1])
        new["last_model"] = last_model
        if "x" in data:
            if st.kind == "open":
                new["plant_state"] = np.asarray(data["x"], dtype=float).tolist()
            else:
                new["loop_state"] = np.asarray(data["x"], dtype=float).tolist()
        old_state, self.state = self.state, new
        try:
            if dec.action == "halt":
                self.state["status"] = "finished"
            elif dec.action in ("redesign", "switch"):
                if st.kind == "closed" and self.state["loop_state"] is not None:
                    n_p = self._plant().A.shape[0] if self.spec.plant.source == "simulate" else 0
                    self.state["plant_state"] = list(self.state["loop_state"][:n_p])
                self._start_stage(s + 1, analysis, loop)
        except BaseException:
            self.state = old_state
            raise
        self.last_analysis = analysis
        with interrupt.deferred("saving the session state"):
            self._save()
        return entry

    def _suggestion(self, analysis: CycleAnalysis | None, last_model: dict[str, Any] | None) -> dict[str, Any]:
        """The gamma and direction the stage's last fitted model suggests for the next design
        (:func:`crident.monitoring.redesign.suggest_redesign`), or why there is none."""
        from crident.monitoring.analysis import steady_state_gain
        from crident.monitoring.redesign import suggest_redesign

        if last_model is None:
            return {"error": "no fitted model in the stage"}
        model = _ss_from(last_model) if analysis is None else analysis.model
        try:
            from crident.systems import to_discrete

            ss = to_discrete(model, self.spec.T)
            return {"from": "last analysed cycle" if analysis is not None else "last fitted model",
                    **suggest_redesign(steady_state_gain(ss), model=ss, T=self.spec.T).to_dict()}
        except (InputError, np.linalg.LinAlgError) as exc:
            return {"error": " ".join(str(exc).split())}

    def run(self, cycles: int | None = None, on_cycle: Callable[[dict[str, Any]], None] | None = None
            ) -> dict[str, Any]:
        """Run simulated cycles until the session halts (or ``cycles`` more cycles); returns :meth:`summary`.

        Ctrl-C (``KeyboardInterrupt``): the last completed cycle is saved; the state is marked interrupted and
        :class:`crident.interrupt.Interrupted` is raised naming the cycle it stopped in.
        """
        from crident import interrupt
        from crident.errors import require_int
        from crident.io import write_state

        cycles = require_int("cycles", cycles, 1, optional=True)
        done = 0
        try:
            while not self.finished and (cycles is None or done < cycles):
                entry = self.step()
                done += 1
                if on_cycle is not None:
                    on_cycle(entry)
        except KeyboardInterrupt as exc:
            where = self.expected_cycle() if not self.finished else "the end"
            with interrupt.deferred("saving the session state"):
                self.state["status"] = "interrupted"
                write_state(self.out / STATE_FILE, self.state)
                self.state["status"] = "running"
            raise interrupt.Interrupted(f"{where}; the session is saved after {len(self.state['entries'])} "
                                        "cycle(s)") from exc
        return self.summary()

    def _save(self) -> None:
        """Write the state, then hold it as it reads back (keys sorted, arrays as lists), then the summary."""
        from crident.io import to_jsonable, write_state

        write_state(self.out / STATE_FILE, self.state)
        self.state = json.loads(json.dumps(to_jsonable(self.state), sort_keys=True, allow_nan=False))
        self._write_summary()

    def stage_record(self, index: int) -> Any:
        """The cycles run in stage ``index`` so far as one :class:`crident.record.ExperimentRecord` (``period`` the
        stage's ``Ns``), read back from the cycles' ``cycle.csv`` (repr-exact: the data the analysis saw), with the
        extra signals ``y_clean``, ``noise`` (simulated) and ``r`` (closed loop), and its provenance: the session's
        name, the stage (name, kind) and the cycles.

        Raises
        ------
        InputError
            ``index`` is not a stage, or no cycle of it was run.
        """
        from crident.errors import require_int
        from crident.io import read_signals_csv
        from crident.record import ExperimentRecord

        index = require_int("index", index, 0, len(self.spec.stages) - 1)
        es = [e for e in self.state["entries"] if e["stage"] == index]
        if not es:
            raise InputError(f"index: stage {self.spec.stages[index].name!r} has no cycle yet")
        parts = []
        for e in es:
            files = self.dir.read_stage(e["folder"])
            parts.append(read_signals_csv(files["cycle.csv"]))
        names = parts[0][0]
        data = np.vstack([d for _, d in parts])

        def cols(pred: Callable[[str], bool]) -> np.ndarray:
            return data[:, [i for i, n in enumerate(names) if pred(n)]]

        u = cols(lambda n: n[0] == "u" and n[1:].isdigit())
        y = cols(lambda n: n[0] == "y" and n[1:].isdigit())
        extra = {}
        for key in ("y_clean", "noise", "r"):
            c = cols(lambda n, key=key: n.startswith(key) and n[len(key):].isdigit())
            if c.shape[1]:
                extra[key] = c
        st = self.spec.stages[index]
        prov = {"source": "monitoring session", "session": self.spec.name, "stage": st.name, "kind": st.kind,
                "cycles": [int(e["cycle"]) for e in es]}
        return ExperimentRecord(u, y, self.spec.T, period=data.shape[0] // len(es), extra=extra or None,
                                provenance=prov)

    # ------------------------------------------------------------------ display
    def __repr__(self) -> str:
        n = len(self.spec.stages)
        where = "finished" if self.finished else (f"stage {self.stage_index + 1} of {n} "
                                                  f"({self.spec.stages[self.stage_index].name!r}), "
                                                  f"{self.cycle_index} cycle(s) done in it")
        return (f"Session({self.spec.name!r}, out={str(self.out)!r}, status={self.state['status']!r}, {where}, "
                f"cycles={len(self.state['entries'])})")

    def _repr_html_(self) -> str:
        """The notebook view of :meth:`summary`: status, the stages (cycles run of their maximum, the last
        decision) and every decision with its failed criteria (how many lines, the first of them)."""
        from crident import _html as h

        summ = self.summary()
        info = [("status", summ["status"]), ("halt rule met", h.flag(summ["met"])), ("cycles run", summ["cycles"]),
                ("folder", str(self.out))]
        if not self.finished:
            info.append(("next", self.expected_cycle()))
        stages = h.table(["stage", "kind", "cycles", "of at most", "last decision"],
                         [[st["name"], st["kind"], st["cycles"], st["max_cycles"], st["final"]]
                          for st in summ["stages"]])
        rows = []
        for st in summ["stages"]:
            for d in st["decisions"]:
                failed = "; ".join(f"{k} ({len(v)} lines: {', '.join(map(str, v[:6]))}{', ...' if len(v) > 6 else ''})"
                                   if v else k for k, v in d["failed"].items())
                rows.append([st["name"], d["cycle"], d["action"], h.flag(d["met"]), failed or None,
                             d["error"] or d["reason"]])
        decisions = (h.table(["stage", "cycle", "decision", "met", "failed criteria", "note"], rows) if rows
                     else "<p>no cycle run yet</p>")
        return h.fragment(f"crident monitoring Session {summ['name']}", h.fields(info), h.section("Stages", stages),
                          h.section("Decisions", decisions))

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        """Every stage and decision so far: ``{name, status, stages: [{name, kind, cycles, decisions}], entries}``."""
        stages = []
        for i, st in enumerate(self.spec.stages):
            es = [e for e in self.state["entries"] if e["stage"] == i]
            stages.append({"name": st.name, "kind": st.kind, "max_cycles": st.max_cycles, "cycles": len(es),
                           "final": es[-1]["decision"]["action"] if es else None,
                           "decisions": [{"cycle": e["cycle"], **e["decision"], "error": e["error"]} for e in es]})
        last = self.state["entries"][-1]["decision"] if self.state["entries"] else None
        return {"name": self.spec.name, "status": self.state["status"], "met": bool(last and last["met"]),
                "cycles": len(self.state["entries"]), "stages": stages, "entries": self.state["entries"]}

    def _write_summary(self) -> None:
        from crident.io import atomic_write_text, write_json

        summ = self.summary()
        write_json(self.out / "summary.json", summ)
        atomic_write_text(self.out / "summary.md", summary_markdown(summ))


def _fmax(x: Any) -> float | None:
    a = np.asarray(x, dtype=float)
    a = a[np.isfinite(a)]
    return float(a.max()) if a.size else None


def _numbers(a: CycleAnalysis | None) -> dict[str, Any] | None:
    if a is None:
        return None
    lb = a.loopshaping
    avail = np.isin(lb.status["S"], ("available", "unbounded"))
    d = a.to_dict()
    return {"band_lines": int(a.band.size), "analysed_lines": int(a.lines.size), "max_rho": _fmax(a.rho),
            "max_rs_upper": _fmax(a.rs_upper), "c_S_available": int(avail.sum()),
            "c_S_share": float(avail.sum() / max(a.band.size, 1)), "max_sigma_S": _fmax(a.sigma_S),
            "sigma_min_gain": d["sigma_min_gain"], "cycles_kept": int(a.cycles)}


def _cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def summary_markdown(summ: dict[str, Any]) -> str:
    """The Markdown form of :meth:`Session.summary`."""
    out = [f"# Monitoring session {summ['name']}", "",
           f"Status: **{summ['status']}**; {summ['cycles']} cycle(s); halt rule met: **{summ['met']}**.", ""]
    for st in summ["stages"]:
        out += [f"## {st['name']} ({st['kind']} loop, {st['cycles']} of at most {st['max_cycles']} cycles)", ""]
        if not st["decisions"]:
            out += ["Not run.", ""]
            continue
        out += ["| cycle | decision | met | failed criteria (lines) | note |", "|---|---|---|---|---|"]
        for d in st["decisions"]:
            failed = "; ".join(f"{k} ({len(d['failed'][k])})" if d["failed"][k] else k
                               for k in CRITERIA if k in d["failed"]) or "-"
            out.append(f"| {d['cycle']} | {d['action']} | {d['met']} | {failed} | {d['error'] or d['reason']} |")
        out.append("")
    gated = [e for e in summ["entries"] if (e.get("next_loop") or {}).get("gate")]
    if gated:
        out += ["## Closed-loop safety gate", "", "| after | mode | action | printed Uwt scale | Uwt scale run | "
                "checks (scale: nominal radius, max rho) | reason |", "|---|---|---|---|---|---|---|"]
        for e in gated:
            g = e["next_loop"]["gate"]
            ch = "; ".join(f"{_cell(c['uwt_scale'])}: {_cell(c['nominal_radius'])}, {_cell(c['max_rho'])}"
                           for c in g["checks"]) or "-"
            out.append(f"| {e['folder']} | {g['mode']} | {g['action']} | {_cell(g['printed_uwt_scale'])} | "
                       f"{_cell(g['uwt_scale'])} | {ch} | {g['reason']} |")
        out.append("")
    sugg = [e for e in summ["entries"] if e.get("redesign")]
    if sugg:
        out += ["## Redesign suggested by the fitted gain", "", "| after | gamma range | gamma | direction | "
                "sigma(gain) | slowest tau, min |", "|---|---|---|---|---|---|"]
        for e in sugg:
            r = e["redesign"]
            if "error" in r:
                out.append(f"| {e['folder']} | - | - | - | - | {r['error']} |")
                continue
            out.append(f"| {e['folder']} | {r['gamma_range'][0]:.4g} .. {r['gamma_range'][1]:.4g} | "
                       f"{r['gamma']:.4g} | [{', '.join(f'{x:.4f}' for x in r['direction'])}] | "
                       f"{', '.join(f'{x:.4g}' for x in r['singular_values'])} | {_cell(r['tau_slowest'])} |")
        out.append("")
    out += ["## Numbers per cycle", "", "| folder | max rho(E_m H) | max RS mu | c_S available | max sigma(S) | "
            "sigma_min(gain) |", "|---|---|---|---|---|---|"]
    for e in summ["entries"]:
        n = e["numbers"] or {}
        share = f"{n['c_S_available']}/{n['band_lines']}" if n else "-"
        out.append(f"| {e['folder']} | {_cell(n.get('max_rho'))} | {_cell(n.get('max_rs_upper'))} | {share} | "
                   f"{_cell(n.get('max_sigma_S'))} | {_cell(n.get('sigma_min_gain'))} |")
    return "\n".join(out) + "\n"


def load_summary(out: str | Path) -> dict[str, Any]:
    """The ``summary.json`` of a session folder."""
    path = Path(out) / "summary.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot be read ({exc})") from exc
