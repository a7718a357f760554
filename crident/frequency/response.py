"""The frequency-response object of :mod:`crident.frequency`: a complex array over DFT lines.

A :class:`FrequencyResponse` holds ``G[l, i, j]``, the response from input ``j`` to output ``i`` on line
``l`` (DFT bin ``indices[l]`` of a period of ``Ns`` samples at ``T`` minutes, frequency
``w_l = 2 pi indices[l] / (Ns T)`` rad/min), with a boolean mask of which elements the data define and,
where the data give one, the noise variance of each element.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError


@dataclass(frozen=True)
class FrequencyResponse:
    """A multivariable frequency response on DFT lines.

    Parameters
    ----------
    response : ndarray of complex, shape (lines, p, m)
        ``G[l, i, j]`` from input ``j`` to output ``i`` on line ``l``; ``nan`` where not defined.
    indices : ndarray of int, shape (lines,)
        DFT bin of every line (``1 <= index < Ns/2`` for the estimators of this package).
    Ns : int
        Samples per period.
    T : float
        Sampling time, minutes.
    defined : ndarray of bool, shape (lines, p, m)
        Which elements the data define.
    noise_variance : ndarray of float, shape (lines, p, m), optional
        Variance ``E|G_hat - G|^2`` of each estimated complex element (real plus imaginary part; ``nan`` where
        the data give none), or ``None``.
    method : str
        The estimator that produced it (``"etfe"``, ``"spa"``, ``"arx"``, ...).
    """

    response: NDArray[np.complex128]
    indices: NDArray[np.int64]
    Ns: int
    T: float
    defined: NDArray[np.bool_]
    noise_variance: NDArray[np.float64] | None = None
    method: str = "etfe"

    def __post_init__(self) -> None:
        G = np.asarray(self.response, dtype=complex)
        if G.ndim != 3:
            raise InputError(f"response must have shape (lines, p, m), got {G.shape}")
        idx = np.asarray(self.indices, dtype=np.int64)
        if idx.shape != (G.shape[0],):
            raise InputError(f"indices must have shape (lines={G.shape[0]},), got {idx.shape}")
        d = np.asarray(self.defined, dtype=bool)
        if d.shape != G.shape:
            raise InputError(f"defined must have the shape of response {G.shape}, got {d.shape}")
        G = np.where(d, G, np.nan + 0j)
        object.__setattr__(self, "response", G)
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "defined", d)
        if self.noise_variance is not None:
            v = np.asarray(self.noise_variance, dtype=float)
            if v.shape != G.shape:
                raise InputError(f"noise_variance must have the shape of response {G.shape}, got {v.shape}")
            object.__setattr__(self, "noise_variance", np.where(d, v, np.nan))

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(lines, p, m)``."""
        return self.response.shape  # type: ignore[return-value]

    @property
    def frequencies(self) -> NDArray[np.float64]:
        """Frequency of every line, rad/min, shape ``(lines,)``."""
        return 2.0 * np.pi * self.indices / (self.Ns * self.T)

    def relative_error(self, truth: NDArray[np.complex128]) -> float:
        """Largest ``|G - G_true| / |G_true|`` over the defined elements (``truth`` of shape (lines, p, m);
        an element with ``G_true = 0`` counts its absolute error)."""
        truth = np.asarray(truth, dtype=complex)
        if truth.shape != self.shape:
            raise InputError(f"truth must have shape {self.shape}, got {truth.shape}")
        err = np.abs(self.response - truth)
        scale = np.where(np.abs(truth) > 0, np.abs(truth), 1.0)
        return float(np.max((err / scale)[self.defined], initial=0.0))

    def phase_degrees(self, unwrap: bool = True) -> NDArray[np.float64]:
        """Phase of every element in degrees, shape ``(lines, p, m)``, ``nan`` where not defined.

        With ``unwrap`` (default) each element's phase is continuous along frequency over its defined lines
        (:func:`unwrapped_phase`: steps of more than 180 degrees between neighbouring lines are taken as
        wraps), so a lag beyond -180 degrees reads as one curve; else the principal value in (-180, 180]."""
        if not unwrap:
            return np.where(self.defined, np.degrees(np.angle(self.response)), np.nan)
        return unwrapped_phase(self.response, self.frequencies, self.defined)

    def singular_values(self) -> NDArray[np.float64]:
        """Singular values of ``G`` on every line, shape ``(lines, min(p, m))``; ``nan`` on lines where
        some element is undefined."""
        full = self.defined.all(axis=(1, 2))
        k = min(self.shape[1:])
        sv = np.full((self.shape[0], k), np.nan)
        if np.any(full):
            sv[full] = np.linalg.svd(self.response[full], compute_uv=False)
        return sv

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: ``frequencies`` (rad/min), ``indices``, ``Ns``, ``T``, ``method``, ``shape``,
        ``response: {real, imag}`` and ``defined`` as nested lists of shape (lines, p, m), with ``None``
        (JSON null) where an element is not defined, and ``noise_variance`` likewise (or ``None``)."""

        def nulls(a: NDArray[Any]) -> list[Any]:
            out = np.asarray(a, dtype=object)
            out[~self.defined | ~np.isfinite(np.asarray(a, dtype=float))] = None
            return out.tolist()

        return {
            "method": self.method,
            "Ns": int(self.Ns),
            "T": float(self.T),
            "shape": list(self.shape),
            "indices": self.indices.tolist(),
            "frequencies": self.frequencies.tolist(),
            "response": {"real": nulls(self.response.real), "imag": nulls(self.response.imag)},
            "defined": self.defined.tolist(),
            "noise_variance": None if self.noise_variance is None else nulls(self.noise_variance),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FrequencyResponse:
        """Inverse of :meth:`to_dict`."""
        def arr(x: Any) -> NDArray[np.float64]:
            return np.array(np.where(np.equal(np.array(x, dtype=object), None), np.nan, x), dtype=float)

        G = arr(d["response"]["real"]) + 1j * arr(d["response"]["imag"])
        nv = None if d.get("noise_variance") is None else arr(d["noise_variance"])
        return cls(G, np.asarray(d["indices"], dtype=np.int64), int(d["Ns"]), float(d["T"]),
                   np.asarray(d["defined"], dtype=bool), nv, d.get("method", "etfe"))

    # ------------------------------------------------------------------ display
    def __repr__(self) -> str:
        L, p, m = self.shape
        w = self.frequencies
        band = f"{w.min():.4g}..{w.max():.4g} rad/min" if L else "no line"
        return (f"FrequencyResponse(method={self.method!r}, lines={L}, outputs={p}, inputs={m}, Ns={self.Ns}, "
                f"T={self.T!r}, w={band}, defined={int(self.defined.sum())}/{self.defined.size}"
                f"{', noise_variance' if self.noise_variance is not None else ''})")

    def _repr_html_(self) -> str:
        """The notebook view: the method, the channels, the lines and their frequency range, and a small table of
        ``|G_ij|`` on up to 10 lines (the first and last five; at most 16 elements)."""
        from crident import _html as h

        L, p, m = self.shape
        w = self.frequencies
        info = [("method", self.method), ("outputs x inputs", f"{p} x {m}"), ("lines", L),
                ("DFT bins", f"{int(self.indices.min())} .. {int(self.indices.max())}" if L else "-"),
                ("frequencies (rad/min)", f"{h.fmt(float(w.min()), 4)} .. {h.fmt(float(w.max()), 4)}" if L else "-"),
                ("Ns (samples per period)", int(self.Ns)), ("T (min)", float(self.T)),
                ("defined elements", f"{int(self.defined.sum())} of {self.defined.size}"),
                ("noise variance", "given" if self.noise_variance is not None else "none")]
        elems = [(i, j) for i in range(p) for j in range(m)][:16]
        order = np.argsort(w, kind="stable")
        shown = list(order) if L <= 10 else [*order[:5], None, *order[-5:]]
        rows = []
        mag = np.abs(self.response)
        for line in shown:
            if line is None:
                rows.append(["...", "", "", *([""] * len(elems))])
                continue
            rows.append([int(line), int(self.indices[line]), float(w[line]),
                         *(float(mag[line, i, j]) if self.defined[line, i, j] else None for i, j in elems)])
        head = ["line", "bin", "w (rad/min)", *(f"|G{i + 1}{j + 1}|" for i, j in elems)]
        note = f"<p>the first 16 of {p * m} elements</p>" if p * m > 16 else ""
        return h.fragment(f"crident FrequencyResponse ({self.method})", h.fields(info),
                          h.section("Magnitude", h.table(head, rows) + note))

    # ------------------------------------------------------------------ plots
    def _figure(self, kind: str, path: str | Path | None, truth: NDArray[np.complex128] | None,
                given: Any) -> Any:
        from crident._figures import finish, panels

        w = self.frequencies
        L, p, m = self.shape
        if kind == "singular":
            fig, grid, own = panels("ax", given, 1, 1, figsize=(6, 4), path=path)
            ax = grid[0, 0]
            sv = self.singular_values()
            for r in range(sv.shape[1]):
                ax.loglog(w, sv[:, r], "o", ms=3, label=f"sigma_{r + 1}")
            if truth is not None:
                st = np.linalg.svd(np.asarray(truth), compute_uv=False)
                for r in range(st.shape[1]):
                    ax.loglog(w, st[:, r], "-", lw=1, color="0.4")
            ax.set_xlabel("frequency (rad/min)")
            ax.set_ylabel("singular value")
            ax.legend(fontsize=7)
            ax.set_title(f"{self.method}: singular values")
        else:
            if kind == "phase":
                phase = self.phase_degrees()
                phase_truth = None if truth is None else unwrapped_phase(np.asarray(truth), w)
            fig, axes, own = panels("axes", given, p, m, figsize=(3.2 * m, 2.6 * p), path=path,
                                    what="one per element G_ij, outputs x inputs")
            for i in range(p):
                for j in range(m):
                    ax = axes[i, j]
                    g = self.response[:, i, j]
                    ok = self.defined[:, i, j]
                    if kind == "magnitude":
                        ax.loglog(w[ok], np.abs(g[ok]), "o", ms=3)
                        if truth is not None:
                            ax.loglog(w, np.abs(truth[:, i, j]), "-", lw=1, color="0.4")
                        ax.set_ylabel("|G|")
                    else:  # unwrapped along frequency, so a lag past -180 degrees stays one curve
                        ax.semilogx(w[ok], phase[ok, i, j], "o", ms=3)
                        if truth is not None:
                            ax.semilogx(w, phase_truth[:, i, j], "-", lw=1, color="0.4")
                        ax.set_ylabel("phase (deg, unwrapped)")
                    ax.set_title(f"G{i + 1}{j + 1}", fontsize=9)
                    ax.set_xlabel("rad/min", fontsize=8)
            if own:
                fig.suptitle(f"{self.method}: {kind}")
        return finish(fig, own, path, dpi=90)

    def plot_magnitude(self, path: str | Path | None = None, truth: NDArray[np.complex128] | None = None, *,
                       axes: Any = None) -> Any:
        """Magnitude of every element over frequency (log-log), one panel per element.

        Parameters
        ----------
        path : str or path-like, optional
            Write the figure there (PNG, 90 dpi; the suffix names the format); not with ``axes``.
        truth : ndarray of complex, shape (lines, p, m), optional
            Drawn as a grey line.
        axes : sequence of matplotlib Axes, length p * m, optional
            Draw into these (row-major: ``G11, G12, ..., Gpm``; a ``(p, m)`` array works), e.g. a notebook's
            figure: no figure is created and no file written.  Default a new figure.

        Returns
        -------
        matplotlib.figure.Figure
            The figure drawn on (that of ``axes`` when given).
        """
        return self._figure("magnitude", path, truth, axes)

    def plot_phase(self, path: str | Path | None = None, truth: NDArray[np.complex128] | None = None, *,
                   axes: Any = None) -> Any:
        """Phase (degrees, unwrapped along frequency) of every element over frequency, one panel per element.

        Parameters
        ----------
        path : str or path-like, optional
            Write the figure there (PNG, 90 dpi); not with ``axes``.
        truth : ndarray of complex, shape (lines, p, m), optional
            Drawn as a grey line.
        axes : sequence of matplotlib Axes, length p * m, optional
            Draw into these (row-major, as :meth:`plot_magnitude`); default a new figure.

        Returns
        -------
        matplotlib.figure.Figure
        """
        return self._figure("phase", path, truth, axes)

    def plot_singular_values(self, path: str | Path | None = None, truth: NDArray[np.complex128] | None = None, *,
                             ax: Any = None) -> Any:
        """Singular values over frequency on the lines where the whole matrix is defined.

        Parameters
        ----------
        path : str or path-like, optional
            Write the figure there (PNG, 90 dpi); not with ``ax``.
        truth : ndarray of complex, shape (lines, p, m), optional
            Its singular values drawn as grey lines.
        ax : matplotlib Axes, optional
            Draw into it; default a new figure.

        Returns
        -------
        matplotlib.figure.Figure
        """
        return self._figure("singular", path, truth, ax)


def unwrapped_phase(response: NDArray[np.complex128], frequencies: NDArray[np.float64],
                    defined: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """The phase of a response ``(lines, p, m)`` in degrees, unwrapped along frequency element by element.

    Parameters
    ----------
    response : ndarray of complex, shape (lines, p, m)
    frequencies : ndarray of float, shape (lines,)
        rad/min; the lines are taken in increasing frequency whatever their order.
    defined : ndarray of bool, shape (lines, p, m), optional
        The elements to use (default: the finite ones); the others are ``nan``.

    Returns
    -------
    ndarray of float, shape (lines, p, m)
        Degrees; on each element's first defined line the principal value, then ``numpy.unwrap`` over its
        defined lines in frequency order.
    """
    G = np.asarray(response, dtype=complex)
    w = np.asarray(frequencies, dtype=float)
    if G.ndim != 3 or w.shape != (G.shape[0],):
        raise InputError(f"response must have shape (lines, p, m) and frequencies (lines,), got {G.shape} "
                         f"and {w.shape}")
    ok = np.isfinite(G) if defined is None else np.asarray(defined, dtype=bool) & np.isfinite(G)
    out = np.full(G.shape, np.nan)
    order = np.argsort(w, kind="stable")
    for i in range(G.shape[1]):
        for j in range(G.shape[2]):
            rows = order[ok[order, i, j]]
            if rows.size:
                out[rows, i, j] = np.degrees(np.unwrap(np.angle(G[rows, i, j])))
    return out
