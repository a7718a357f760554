"""Complex uncertainty block structures in MATLAB ``mussv``'s convention, and their D-scalings.

A structure is a list of rows ``[r, c]``:

``[n, 0]``
    a repeated complex scalar ``delta I_n`` (``n x n``); its D-scale is any Hermitian positive definite
    ``n x n`` matrix;
``[r, c]`` with ``r, c >= 1``
    a full complex ``r x c`` block (``[1, 1]`` is a complex scalar); its D-scale is ``d I`` on the block's
    rows and columns (``d > 0``).

``Delta = diag(Delta_1, ..., Delta_K)`` is ``(sum r) x (sum c)`` and ``M`` is ``(sum c) x (sum r)``, so that
``M Delta`` and ``Delta M`` are square (``mussv``: "M must have sum(BLK(:,2)) rows and sum(BLK(:,1))
columns", with a repeated scalar counting ``n`` for both).  Block ``i`` owns the rows ``rows[i]`` of ``M``
(``c_i`` of them) and the columns ``cols[i]`` (``r_i``).  A scaling is the pair ``D_L`` (on the rows of
``M``, ``d_i I_{c_i}``) and ``D_R`` (on the columns, ``d_i I_{r_i}``), with ``D_R Delta D_L^-1 = Delta``; the
upper bound is ``sigma_max(D_L M D_R^-1)``.  For square blocks ``D_L = D_R``.

The scalings are parametrised linearly by a real vector ``y`` through ``X_L = D_L^H D_L = sum_k y_k EL_k``
and ``X_R = D_R^H D_R = sum_k y_k ER_k`` (one parameter per full block; ``n^2`` per repeated scalar block:
``n`` diagonal entries, then the real and imaginary parts of each entry above the diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from crident.errors import InputError


@dataclass(frozen=True)
class UncertaintyBlock:
    """One block of a structure.

    Attributes
    ----------
    kind : str
        ``"full"`` or ``"repeated"``.
    rows : int
        Rows of the block ``Delta_i`` (``r``; columns of ``M`` it takes).
    cols : int
        Columns of ``Delta_i`` (``c``; rows of ``M`` it takes).
    """

    kind: str
    rows: int
    cols: int


class BlockStructure:
    """A complex block structure (see the module notes).

    Parameters
    ----------
    blocks : array_like of int, shape (K, 2) or (2,)
        ``mussv``'s block rows: ``[n, 0]`` a repeated complex scalar of size ``n``, ``[r, c]`` a full
        ``r x c`` complex block.

    Attributes
    ----------
    blocks : tuple of UncertaintyBlock
    m_rows, m_cols : int
        The shape ``M`` must have: ``sum c`` rows, ``sum r`` columns.
    rows, cols : tuple of slice
        Block ``i``'s rows and columns of ``M``.
    """

    def __init__(self, blocks: object) -> None:
        try:
            arr = np.asarray(blocks)
        except (TypeError, ValueError) as exc:
            raise InputError(f"blocks must be an integer array of rows [r, c], got {blocks!r}") from exc
        if arr.ndim == 1 and arr.size == 2:
            arr = arr.reshape(1, 2)
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] == 0:
            raise InputError(f"blocks must have shape (K, 2) with K >= 1 (rows [r, c]), got shape {arr.shape}")
        if arr.dtype.kind not in "iuf" or not np.all(np.isfinite(arr.astype(float))):
            raise InputError("blocks must hold finite integers")
        if np.any(arr != np.round(arr)):
            raise InputError("blocks must hold integers, got non-integer entries")
        arr = arr.astype(int)
        out = []
        for i, (r, c) in enumerate(arr):
            if r < 0 or c < 0:
                raise InputError(f"blocks row {i} = [{r}, {c}]: negative entries (real uncertainty) are not "
                                 "supported; only complex blocks [n, 0] and [r, c] with r, c >= 1")
            if r == 0:
                raise InputError(f"blocks row {i} = [{r}, {c}]: a block needs r >= 1 ([n, 0] is a repeated "
                                 "scalar, [r, c] a full block)")
            if c == 0:
                out.append(UncertaintyBlock("repeated", int(r), int(r)))
            else:
                out.append(UncertaintyBlock("full", int(r), int(c)))
        self.blocks: tuple[UncertaintyBlock, ...] = tuple(out)
        self.array = arr
        rs, cs, r0, c0 = [], [], 0, 0
        for b in out:
            rs.append(slice(c0, c0 + b.cols))  # rows of M: the block's columns count
            cs.append(slice(r0, r0 + b.rows))
            c0 += b.cols
            r0 += b.rows
        self.rows: tuple[slice, ...] = tuple(rs)
        self.cols: tuple[slice, ...] = tuple(cs)
        self.m_rows, self.m_cols = c0, r0
        self._basis: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.blocks)

    def __repr__(self) -> str:
        return f"BlockStructure({self.array.tolist()})"

    @property
    def square(self) -> bool:
        """True when every block is square (then ``D_L = D_R``)."""
        return all(b.rows == b.cols for b in self.blocks)

    def check_matrix(self, M: np.ndarray, name: str = "M") -> None:
        """Refuse an ``M`` (``(..., m_rows, m_cols)``) whose shape does not match the structure."""
        if M.shape[-2:] != (self.m_rows, self.m_cols):
            raise InputError(f"{name} has shape {M.shape[-2:]} per line but blocks {self.array.tolist()} need "
                             f"({self.m_rows}, {self.m_cols}) (sum of column sizes c, sum of row sizes r; a "
                             "repeated scalar [n, 0] counts n for both)")

    def parameter_basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(EL, ER, block_of)``: the Hermitian basis of the scalings, ``EL`` ``(m, m_rows, m_rows)`` and
        ``ER`` ``(m, m_cols, m_cols)`` complex, and the block of every parameter ``(m,)``."""
        if self._basis is not None:
            return self._basis
        EL, ER, owner = [], [], []
        for i, b in enumerate(self.blocks):
            rs, cs = self.rows[i], self.cols[i]
            if b.kind == "full":
                L = np.zeros((self.m_rows, self.m_rows), complex)
                R = np.zeros((self.m_cols, self.m_cols), complex)
                L[rs, rs] = np.eye(b.cols)
                R[cs, cs] = np.eye(b.rows)
                EL.append(L)
                ER.append(R)
                owner.append(i)
                continue
            n = b.rows
            local = []
            for p in range(n):
                E = np.zeros((n, n), complex)
                E[p, p] = 1.0
                local.append(E)
            for p in range(n):
                for q in range(p + 1, n):
                    E = np.zeros((n, n), complex)
                    E[p, q] = E[q, p] = 1.0
                    local.append(E)
                    E = np.zeros((n, n), complex)
                    E[p, q], E[q, p] = 1j, -1j
                    local.append(E)
            for E in local:
                L = np.zeros((self.m_rows, self.m_rows), complex)
                R = np.zeros((self.m_cols, self.m_cols), complex)
                L[rs, rs] = E
                R[cs, cs] = E
                EL.append(L)
                ER.append(R)
                owner.append(i)
        self._basis = (np.array(EL), np.array(ER), np.array(owner))
        return self._basis

    def identity_parameters(self) -> np.ndarray:
        """The parameters of ``D = I``, shape ``(m,)``."""
        EL, _ER, _ = self.parameter_basis()
        y = np.zeros(EL.shape[0])
        pos = 0
        for b in self.blocks:
            if b.kind == "full":
                y[pos] = 1.0
                pos += 1
            else:
                y[pos : pos + b.rows] = 1.0
                pos += b.rows * b.rows
        return y

    def scalar_parameters(self, d2: np.ndarray) -> np.ndarray:
        """Parameters of ``D = diag(d_i I)``: ``d2`` ``(..., K)`` holds ``d_i^2``; returns ``(..., m)``."""
        EL, _ER, owner = self.parameter_basis()
        ident = self.identity_parameters()
        return np.asarray(d2)[..., owner] * ident

    def random_delta(self, rng: np.random.Generator, lines: int = 1) -> np.ndarray:
        """A random ``Delta`` of the structure with every block of norm 1, shape ``(lines, m_cols, m_rows)``."""
        out = np.zeros((lines, self.m_cols, self.m_rows), complex)
        for i, b in enumerate(self.blocks):
            if b.kind == "full":
                A = rng.standard_normal((lines, b.rows, b.cols)) + 1j * rng.standard_normal((lines, b.rows, b.cols))
                A /= np.linalg.norm(A, 2, axis=(1, 2))[:, None, None]
            else:
                A = np.exp(2j * np.pi * rng.random(lines))[:, None, None] * np.eye(b.rows)
            out[:, self.cols[i], self.rows[i]] = A
        return out


def as_structure(blocks: object) -> BlockStructure:
    """``blocks`` as a :class:`BlockStructure` (an existing one is returned as is)."""
    return blocks if isinstance(blocks, BlockStructure) else BlockStructure(blocks)
