"""Identification-test monitoring (thesis Chapter 4, Section 7; issue 20): a resumable session that designs a
stage, runs a cycle (simulated with seeded noise, or supplied by the user), estimates the response and its bound,
fits the control-relevant model, computes the robust bounds and decides: continue, redesign, switch to a
closed-loop test, or halt.

``crident.monitoring`` sits above :mod:`crident.robust` (and everything below it); nothing below imports it.

* :mod:`crident.monitoring.spec`: :class:`SessionSpec` (TOML in and out), its parts, design recipes;
* :mod:`crident.monitoring.analysis`: :func:`analyse`, one cycle's analysis (:class:`CycleAnalysis`);
* :mod:`crident.monitoring.decision`: :func:`decide`, the halt rule as a pure function (:class:`Decision`);
* :mod:`crident.monitoring.gate`: :func:`gate_controller`, the closed-loop safety gate before a closed-loop stage;
* :mod:`crident.monitoring.redesign`: :func:`suggest_redesign`, the gamma and direction a fitted gain suggests;
* :mod:`crident.monitoring.session`: :class:`Session`, cycle by cycle, saved after every cycle.
"""

from crident.monitoring.analysis import CycleAnalysis, analyse, design_controller, fit_model
from crident.monitoring.decision import ACTIONS, CRITERIA, Decision, decide
from crident.monitoring.gate import GATE_MODES, GateCheck, GateResult, check_loop, gate_controller
from crident.monitoring.redesign import RedesignSuggestion, slowest_time_constant, suggest_redesign
from crident.monitoring.session import STATE_FILE, Session, load_summary, summary_markdown
from crident.monitoring.spec import (
    DESIGN_RECIPES,
    ControllerSpec,
    FitSpec,
    PlantSpec,
    SessionSpec,
    StageSpec,
    WeightSpec,
    build_design,
    design_cycle,
    register_design,
    spec_differences,
)

__all__ = ["ACTIONS", "CRITERIA", "DESIGN_RECIPES", "GATE_MODES", "STATE_FILE", "ControllerSpec", "CycleAnalysis",
           "Decision", "FitSpec", "GateCheck", "GateResult", "PlantSpec", "RedesignSuggestion", "Session",
           "SessionSpec", "StageSpec", "WeightSpec", "analyse", "build_design", "check_loop", "decide",
           "design_controller", "design_cycle", "fit_model", "gate_controller", "load_summary", "register_design",
           "slowest_time_constant", "spec_differences", "suggest_redesign", "summary_markdown"]
