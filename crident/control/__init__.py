"""Controllers that sit above the solvers: model predictive control (:mod:`crident.control.mpc`)."""

from crident.control.mpc import MPC, MPCWarning, StateSpaceController, discrete_state_space, prediction_matrices

__all__ = ["MPC", "MPCWarning", "StateSpaceController", "discrete_state_space", "prediction_matrices"]
