"""The ``mpc`` kind of a design spec's ``[loop.controller]`` table (``register_controller``).

``[loop.controller] kind = "mpc"`` with ``PH``, ``MH``, ``Ywt`` and ``Uwt`` is the unconstrained :class:`MPC`
of the loop's plant (its own prediction model) at the reference's sampling time, as a linear controller
(:meth:`MPC.as_linear_controller`): ``ClosedLoop(plant, MPC(plant, T, PH=, MH=, Ywt=, Uwt=).as_linear_controller(),
decoupler)``.  Limits of a constrained MPC are refused: a constrained MPC is not linear, and the design's loop is
the periodic steady state of a linear loop.  Importing :mod:`crident.control` registers the kind.
"""

from __future__ import annotations

from typing import Any

from crident.formulations.spec import LoopContext, register_controller
from crident.signals.spec import REQUIRED, Key

from .mpc import MPC

__all__ = ["mpc_controller"]

_CONSTRAINED = ("the loop of a design is linear; a constrained MPC (u, du or y limits) has no linear periodic "
                "steady state: give the limits as [[limits]] of the design instead")


def mpc_controller(table: dict[str, Any], ctx: LoopContext) -> Any:
    """The controller of ``[loop.controller] kind = "mpc"``: the unconstrained MPC of ``ctx.plant`` at ``ctx.T``
    as a :class:`crident.formulations.controllers.LinearController`."""
    p, m = ctx.plant.shape
    mpc = MPC(ctx.plant, ctx.T, PH=table["PH"], MH=table["MH"], Ywt=ctx.per_channel(table["Ywt"], "Ywt", p),
              Uwt=ctx.per_channel(table["Uwt"], "Uwt", m))
    return mpc.as_linear_controller()


register_controller("mpc", {
    "PH": Key("int", REQUIRED, minimum=1, doc="prediction horizon (samples)"),
    "MH": Key("int", REQUIRED, minimum=1, doc="move horizon (samples), <= PH"),
    "Ywt": Key("number-or-numbers", 1.0, minimum=0.0, doc="output weights, a scalar or one per output"),
    "Uwt": Key("number-or-numbers", REQUIRED, minimum=0.0, doc="move weights, a scalar or one per input"),
}, mpc_controller, refuse={k: _CONSTRAINED for k in ("u_min", "u_max", "du_min", "du_max", "y_min", "y_max")})
