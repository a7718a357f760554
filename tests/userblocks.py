"""A user-defined block shared by the formulation and solver tests (composability of own blocks)."""

from __future__ import annotations

from crident.formulations import Block, Context
from crident.formulations import structure as S


class DiffLimit(Block):
    """User block: |x_i(k) - x_j(k)| <= bound for two channels of a signal."""

    def __init__(self, signal: str, i: int, j: int, bound: float, name: str = "diff") -> None:
        self.signal, self.i, self.j, self.bound, self.name = signal, i, j, bound, name

    @property
    def reads(self) -> tuple[str, ...]:
        return (self.signal,)

    @property
    def structure(self) -> frozenset[str]:
        return frozenset({S.SMOOTH, S.LINEAR, S.LIMITS})

    def build(self, ctx: Context) -> None:
        x = ctx.signal(self.signal)
        d = ctx.ops.column(x, self.i) - ctx.ops.column(x, self.j)
        ctx.add_le("upper", d, self.bound)
        ctx.add_ge("lower", d, -self.bound)
