"""Controllers and closed-loop simulation (above :mod:`crident.solvers` in the layers).

- :mod:`crident.control.pi`: the decentralised PI with steady-state decoupler of (2.132) from any plant's gain,
  and the continuous PI of (2.137) discretised;
- :mod:`crident.control.mpc`: model predictive control in the MATLAB MPC Toolbox convention (PH, MH, Ywt,
  Uwt; DMC output-disturbance estimate), unconstrained as a linear controller (its loop, poles, S and H through
  :mod:`crident.systems`), constrained as a parametric QP solved through the registry at every step;
- :mod:`crident.control.simulate`: :func:`simulate_loop` of any plant under any controller with
  ``reset()`` / ``step(r, y)``, closed-loop poles first for linear controllers, and the :class:`LoopResult`
  metrics; nonlinear plants (the column) through the :class:`NonlinearPlant` protocol;
- :mod:`crident.control.modmpc`: MoD-MPC, the MPC step of the local linear Model-on-Demand model at every sample.

Every linear controller is a :class:`~crident.formulations.controllers.LinearController`.
"""

from crident.formulations.controllers import LinearController

from . import loop_spec  # noqa: F401  (registers [loop.controller] kind = "mpc" of design specs)
from .modmpc import LocalARX, MoDMPC, affine_state_space
from .mpc import MPC, MPCWarning, prediction_matrices
from .pi import THESIS_2_137, continuous_pi, imc_pi_gains, pi_controller
from .simulate import (
    LoopResult,
    NonlinearPlant,
    StateSpaceStepper,
    UnstableLoop,
    as_controller,
    is_nonlinear_plant,
    simulate_loop,
)

__all__ = [
    "THESIS_2_137",
    "MPC",
    "MPCWarning",
    "LinearController",
    "LoopResult",
    "NonlinearPlant",
    "StateSpaceStepper",
    "UnstableLoop",
    "as_controller",
    "continuous_pi",
    "imc_pi_gains",
    "is_nonlinear_plant",
    "pi_controller",
    "prediction_matrices",
    "simulate_loop",
    "LocalARX",
    "MoDMPC",
    "affine_state_space",
]
