"""The one writer of ``signals.csv`` and of JSON result files, shared by ``signal``, ``design`` and ``reproduce``.

Conventions
-----------
``signals.csv``
    Header ``k,t_min,<signal><channel>...``: the sample number ``k = 0 .. Ns-1``, the time ``t_min = k T``
    in minutes, then every published signal, one column per channel (``u1..um``, then ``y1..yp``, then
    ``r1..``, then any other signal in alphabetical order), exactly one period.  Every number is written
    repr-exact (``format(x, ".17g")``): reading the file back gives the very same floats.  A NaN or an
    infinite sample is refused (:class:`ValueError` naming the column and the sample): a ``signals.csv``
    holds only finite numbers.
JSON
    :func:`to_jsonable` (the one JSON cleaner) turns numpy arrays and scalars into plain data and maps
    NaN and +-inf to ``null``; floats are written by :mod:`json`, i.e. repr-exact.

Every writer is atomic: it writes a temporary file in the destination folder and moves it into place
with :func:`os.replace`, so an interrupted run leaves either the old file or the complete new one,
never a half-written file.  Figures too: :func:`save_figure` is the one ``savefig`` of the library.

Run folders
-----------
A command's files are written together by :func:`run_output` (a :class:`RunDir`): the output place is
checked first (:func:`check_out_dir`, nothing is created), every file of the run is written into a
temporary folder beside ``--out`` and moved into place at the end, with ``manifest.json`` (the run's
files with their sizes and SHA-256, the command, the time and ``complete``).  The files an earlier run
listed in its manifest and this run does not write are removed; files no manifest lists (the user's) are
left alone.  An exception (``KeyboardInterrupt`` included) inside the context removes the temporary
folder and leaves the old output folder as it was.

Session folders
---------------
A session that grows stage by stage (a design, then its estimation, then a monitoring cycle ...) writes
into a :class:`SessionDir`: ``with SessionDir(out).stage("design") as st: write_json(st / "x.json", ...)``.
Each stage's files go into ``out/<stage>/``, written in a temporary folder inside ``out`` and moved into
place by one rename; its entry (files with sizes and SHA-256, command, time, ``complete``) is then
appended to ``out/manifest.json``, rewritten atomically (temporary file, fsync, rename).  Adding or
resuming a stage never removes an earlier one; an existing stage is refused unless ``replace=True``; an
exception inside the context leaves no file of the stage.  :func:`write_state` / :func:`read_state`
keep a JSON state (saved after every cycle) with a checksum, so a truncated or corrupted file is
refused naming its path.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from crident.errors import InputError, require_bool, require_finite
from crident.signals.layout import to_jsonable

__all__ = [
    "MANIFEST",
    "SIGNAL_ORDER",
    "STATE_FORMAT",
    "RunDir",
    "SessionDir",
    "StageDir",
    "atomic_write_text",
    "check_out_dir",
    "check_stage_name",
    "ensure_dir",
    "format_number",
    "ordered_signals",
    "read_manifest",
    "read_signals_csv",
    "read_state",
    "run_output",
    "save_figure",
    "signals_csv_text",
    "table_csv_text",
    "to_json_text",
    "to_jsonable",
    "write_json",
    "write_mat",
    "write_signals_csv",
    "write_state",
    "write_table_csv",
]

SIGNAL_ORDER = ("u", "y", "r")
"""The signals that lead the columns of ``signals.csv``, in this order; any other follows alphabetically."""


def format_number(x: float) -> str:
    """A float as the shortest-safe repr-exact text of ``signals.csv`` (``format(x, ".17g")``)."""
    return format(float(x), ".17g")


def ensure_dir(path: str | Path, what: str = "--out") -> Path:
    """Create the folder ``path`` (and its parents) if missing; returns it as a :class:`~pathlib.Path`.

    Raises
    ------
    InputError
        When ``path`` exists and is not a folder, cannot be created or is not writable (the message names
        ``what`` and the path).
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        raise InputError(f"{what}: {p} is not a folder (a file is in the way: {exc.filename})") from exc
    except PermissionError as exc:
        raise InputError(f"{what}: cannot create the folder {p}: permission denied") from exc
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{what}: the folder {p} is not writable")
    return p


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _default_mode(path: str | Path, folder: bool = False) -> None:
    """Give a file (folder) made by :mod:`tempfile` (modes 0600 / 0700) the mode of a plainly created one."""
    os.chmod(path, (0o777 if folder else 0o666) & ~_umask())


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then :func:`os.replace`).

    The parent folder is created if missing.  On any error the temporary file is removed and ``path`` is
    left as it was.
    """
    path = Path(path)
    _atomic_write(path, lambda fh: fh.write(text), "w", encoding="utf-8", newline="\n")
    return path


def _atomic_write(path: Path, write: Callable[[IO[Any]], object], mode: str, **open_kw: Any) -> None:
    """Call ``write`` on a temporary file beside ``path`` (opened with ``mode``), flush it to disk, then move it
    onto ``path`` with :func:`os.replace`.

    The parent folder is created if missing.  On any error the temporary file is removed and ``path`` is
    left as it was.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_kw) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        _default_mode(tmp)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def save_figure(fig: Any, path: str | Path, dpi: float | None = None) -> Path:
    """Write the matplotlib figure ``fig`` to ``path`` atomically and close it; returns the path.

    The format is the suffix of ``path`` (``.png``, ``.pdf``, ``.svg``, ...: any format of the figure's
    canvas); the figure is rendered into a temporary file in the destination folder (created with its
    parents if missing), flushed to disk and moved into place with :func:`os.replace`.  On any error (a
    figure that fails to draw, an interrupt) the temporary file is removed and ``path`` is left as it was.
    The figure is closed in every case (it leaves pyplot's figure list).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or path-like
        Destination file; its suffix names the format.
    dpi : float, optional
        Resolution in dots per inch, ``> 0`` (``None``: matplotlib's ``savefig.dpi``).

    Raises
    ------
    InputError
        ``path`` without a suffix or with a format the canvas cannot write (the supported ones are listed),
        or a ``dpi`` that is not a finite number ``> 0``; nothing is written.
    """
    try:
        path = Path(path)
        fmt = path.suffix[1:].lower()
        supported = fig.canvas.get_supported_filetypes()
        if not fmt or fmt not in supported:
            raise InputError(f"path: the figure format is the file's suffix, one of {sorted(supported)}; got "
                             f"{path.name!r}")
        if dpi is not None:
            dpi = require_finite("dpi", dpi, positive=True)
        kw = {} if dpi is None else {"dpi": dpi}
        _atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **kw), "wb")
    finally:
        _close_figure(fig)
    return path


def _close_figure(fig: Any) -> None:
    """Drop ``fig`` from pyplot's figure list (when pyplot is in use; a bare ``Figure`` has nothing to close)."""
    import sys

    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)


def ordered_signals(signals: Mapping[str, Any]) -> list[str]:
    """Signal names in the column order of ``signals.csv``: u, y, r, then the others alphabetically."""
    first = [s for s in SIGNAL_ORDER if s in signals]
    return first + sorted(s for s in signals if s not in SIGNAL_ORDER)


def signals_csv_text(T: float, signals: Mapping[str, np.ndarray]) -> str:
    """The text of ``signals.csv`` (see the module notes) for one period of ``signals``.

    Parameters
    ----------
    T : float
        Sampling time in minutes (``t_min = k T``).
    signals : mapping of str to array_like
        Arrays of shape ``(Ns,)`` or ``(Ns, channels)``, all with the same ``Ns``.

    Raises
    ------
    ValueError
        No signal, signals of different lengths, or a NaN / infinite sample (the message names the column
        and the sample ``k``).
    """
    names = ordered_signals(signals)
    if not names:
        raise ValueError("signals: nothing to write (no signal given)")
    cols: list[np.ndarray] = []
    header = ["k", "t_min"]
    Ns = None
    for s in names:
        x = np.asarray(signals[s], dtype=float)
        x = x.reshape(x.shape[0], -1) if x.ndim else x.reshape(1, 1)
        if Ns is None:
            Ns = x.shape[0]
        elif x.shape[0] != Ns:
            raise ValueError(f"signals: signal {s!r} has {x.shape[0]} samples, expected {Ns} (one period each)")
        for j in range(x.shape[1]):
            bad = np.flatnonzero(~np.isfinite(x[:, j]))
            if bad.size:
                raise ValueError(f"signals: column {s}{j + 1} holds a non-finite value {x[bad[0], j]!r} at "
                                 f"k = {int(bad[0])}; signals.csv takes finite numbers only")
        cols.append(x)
        header += [f"{s}{j + 1}" for j in range(x.shape[1])]
    T = float(T)
    if not math.isfinite(T):
        raise ValueError(f"T: must be finite, got {T!r}")
    data = np.column_stack(cols)
    lines = [",".join(header)]
    for k in range(data.shape[0]):
        lines.append(",".join([str(k), format_number(k * T), *(format(v, ".17g") for v in data[k].tolist())]))
    return "\n".join(lines) + "\n"


def write_signals_csv(path: str | Path, T: float, signals: Mapping[str, np.ndarray]) -> Path:
    """Write one period of every signal to ``path`` (``signals.csv`` format, atomic); returns the path.

    Parameters
    ----------
    path : str or Path
        Output file (parent folders are created).
    T : float
        Sampling time in minutes.
    signals : mapping of str to array_like
        Arrays of shape ``(Ns, channels)`` (see :func:`signals_csv_text`).
    """
    return atomic_write_text(path, signals_csv_text(T, signals))


def read_signals_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read a ``signals.csv``: the header names and the data array, shape ``(Ns, 2 + columns)``."""
    path = Path(path)
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def table_csv_text(header: list[str] | tuple[str, ...], rows: Any) -> str:
    """The text of a CSV table: ``header``, then one line per row (numbers repr-exact, NaN and inf as ``nan`` /
    ``inf`` / ``-inf``, which :func:`numpy.loadtxt` reads back; booleans as ``1`` / ``0``; other values as text,
    which must not hold a comma, quote or newline).

    Raises
    ------
    ValueError
        A row of another length than the header, or a text cell with a comma, quote or newline.
    """
    def cell(v: Any, where: str) -> str:
        if isinstance(v, (bool, np.bool_)):
            return "1" if v else "0"
        if isinstance(v, (int, np.integer)):
            return str(int(v))
        if isinstance(v, (float, np.floating)):
            return format(float(v), ".17g")
        text = str(v)
        if any(c in text for c in ',"\n\r'):
            raise ValueError(f"table: {where} holds a comma, quote or newline: {text!r}")
        return text

    lines = [",".join(cell(h, "the header") for h in header)]
    for i, r in enumerate(rows):
        r = list(r)
        if len(r) != len(header):
            raise ValueError(f"table: row {i} has {len(r)} cells, the header {len(header)}")
        lines.append(",".join(cell(v, f"row {i}") for v in r))
    return "\n".join(lines) + "\n"


def write_table_csv(path: str | Path, header: list[str] | tuple[str, ...], rows: Any) -> Path:
    """Write a CSV table atomically (see :func:`table_csv_text`); returns the path."""
    return atomic_write_text(path, table_csv_text(header, rows))


def write_mat(path: str | Path, variables: Mapping[str, Any]) -> Path:
    """Write ``variables`` to the MATLAB file ``path`` atomically (:func:`scipy.io.savemat`, format 5, no
    compression: :func:`scipy.io.loadmat` reads the very same numbers back); returns the path."""
    from scipy.io import savemat

    path = Path(path)
    data = dict(variables)
    _atomic_write(path, lambda fh: savemat(fh, data, format="5", oned_as="column"), "wb")
    return path


def _default(obj: Any) -> Any:
    """JSON fallback for objects :func:`to_jsonable` leaves alone (paths, sets, other objects as text)."""
    if isinstance(obj, (set, frozenset)):
        return sorted(to_jsonable(list(obj)), key=str)
    if isinstance(obj, complex):
        return [obj.real, obj.imag] if math.isfinite(abs(obj)) else None
    return str(obj)


def to_json_text(obj: Any) -> str:
    """``obj`` as indented JSON text (NaN and inf as ``null``, floats repr-exact), with a final newline."""
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False, default=_default) + "\n"


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (see :func:`to_json_text`); returns the path."""
    return atomic_write_text(path, to_json_text(obj))


# ------------------------------------------------------------------------------------- run folders
MANIFEST = "manifest.json"
"""The name of a run's manifest inside its output folder."""


def _existing_ancestor(p: Path) -> Path:
    """The nearest of ``p`` and its parents that exists (a path under a file stops at that file)."""
    anc = p
    while not (os.path.lexists(anc) or anc == anc.parent):
        anc = anc.parent
    return anc


def check_out_dir(path: str | Path, what: str = "--out") -> Path:
    """Check, creating nothing, that ``path`` can be the output folder of a run; returns it as a Path.

    The folder may exist (then it must be a writable folder) or not (then its nearest existing parent must
    be a writable folder, so the folder and its missing parents can be created).  Writability is probed by
    creating and removing an empty folder, so a read-only file system is refused for every user.

    Raises
    ------
    InputError
        ``path`` is a file, lies under a file, or its folder is not writable; the message names ``what``
        and the path.
    """
    p = Path(path)
    try:
        if p.exists() and not p.is_dir():
            raise InputError(f"{what}: {p} is not a folder (it is a file)")
        anc = _existing_ancestor(p)
        if not anc.is_dir():
            raise InputError(f"{what}: {p} is not a folder (a file is in its path: {anc})")
    except OSError as exc:
        raise InputError(f"{what}: cannot inspect {p}: {exc.strerror}") from exc
    if not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{what}: the folder {anc} is not writable")
    try:
        os.rmdir(tempfile.mkdtemp(dir=anc, prefix=".crident-probe-"))
    except OSError as exc:
        raise InputError(f"{what}: the folder {anc} is not writable ({exc.strerror})") from exc
    return p


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_manifest(folder: str | Path) -> dict[str, Any] | None:
    """The ``manifest.json`` of a run folder, or ``None`` when there is none or it is not a manifest."""
    try:
        doc = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or not isinstance(doc.get("files"), list):
        return None
    return doc


def _listed(doc: dict[str, Any] | None) -> list[str]:
    """The file names a manifest lists (only relative names inside the folder are trusted)."""
    names = []
    for f in (doc or {}).get("files", []):
        name = f.get("name") if isinstance(f, dict) else None
        if isinstance(name, str) and name and not Path(name).is_absolute() and ".." not in Path(name).parts:
            names.append(name)
    return names


def _runs(doc: dict[str, Any] | None) -> list[dict[str, Any]]:
    """The runs a manifest records (a manifest without ``runs`` is one run)."""
    if doc is None:
        return []
    runs = doc.get("runs")
    if isinstance(runs, list):
        return [r for r in runs if isinstance(r, dict)]
    return [doc]


class _TemporaryFolder:
    """What :class:`RunDir` and :class:`StageDir` share: files are written into ``self.path``, a temporary folder
    that :meth:`commit` (on a normal exit of the ``with`` block) moves into place and :meth:`discard` (on any
    exception, Ctrl-C included) removes, leaving the destination as it was."""

    path: Path
    _open: bool

    def commit(self, partial: bool = False) -> Any:  # pragma: no cover - each subclass defines it
        raise NotImplementedError

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if not self._open:
            return
        if exc_type is None:
            self.commit()
        else:
            self.discard()

    def discard(self) -> None:
        """Remove the temporary folder; the destination is left as it was."""
        shutil.rmtree(self.path, ignore_errors=True)
        self._open = False


class RunDir(_TemporaryFolder):
    """The output folder of one run, written together (use :func:`run_output`).

    Several runs may share a folder when they write different files (``reproduce table1`` and
    ``reproduce table2`` into one ``results``): the manifest lists every run (``runs``) with its files.
    A run that writes any file of an earlier run replaces that run whole: the earlier run's other files
    are removed, so no file of a half-replaced run is left beside the new one (a ``signal.json`` next to
    the ``signals.csv`` of a later ``design``).

    Parameters
    ----------
    out : str or Path
        The final output folder (``--out``); checked with :func:`check_out_dir`.
    command : str, optional
        The command line recorded in the manifest.
    what : str, optional
        The name of ``out`` in the messages (default ``"--out"``).

    Attributes
    ----------
    out : Path
        The final folder.
    path : Path
        The temporary folder the run writes into (beside ``out``), valid inside the context.
    files : list of dict
        After :meth:`commit`: the manifest's entries ``{name, bytes, sha256}``.
    summary : str or None
        After :meth:`commit`: one line saying what of an earlier run was replaced, or ``None``.
    """

    def __init__(self, out: str | Path, command: str = "crident", what: str = "--out") -> None:
        self.out = check_out_dir(out, what)
        self.command = command
        self.what = what
        self.path: Path = Path()
        self.files: list[dict[str, Any]] = []
        self.summary: str | None = None
        self._open = False

    def __truediv__(self, name: str) -> Path:
        """``rd / "signals.csv"``: a path inside the temporary folder."""
        return self.path / name

    def __enter__(self) -> RunDir:
        full = Path(os.path.abspath(self.out))
        prefix = f".{full.name or 'out'}.crident-tmp-"
        try:
            self.path = Path(tempfile.mkdtemp(dir=_existing_ancestor(full.parent), prefix=prefix))
        except OSError:  # the parent is not writable but the existing output folder is: work inside it
            if not self.out.is_dir():
                raise
            self.path = Path(tempfile.mkdtemp(dir=self.out, prefix=prefix))
        _default_mode(self.path, folder=True)
        self._open = True
        return self

    def _written(self) -> list[str]:
        names = sorted(p.relative_to(self.path).as_posix() for p in self.path.rglob("*") if p.is_file())
        if MANIFEST in names:
            raise ValueError(f"{MANIFEST}: a run may not write its own {MANIFEST}")
        return names

    def commit(self, partial: bool = False) -> str | None:
        """Move the run's files into ``out`` with a manifest; returns :attr:`summary`.

        Parameters
        ----------
        partial : bool, optional
            ``True`` for a run stopped early: the files written so far are kept and the manifest says
            ``complete: false``.
        """
        if not self._open:
            raise ValueError("commit: the run folder is not open (already committed or discarded)")
        try:
            names = self._written()
            self.files = [{"name": n, "bytes": (self.path / n).stat().st_size, "sha256": _sha256(self.path / n)}
                          for n in names]
            from crident import __version__

            run = {"command": self.command, "crident": __version__,
                   "time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                   "complete": not partial, "files": self.files}
            self.out.parent.mkdir(parents=True, exist_ok=True)
            if not os.path.lexists(self.out):
                (self.path / MANIFEST).write_text(to_json_text({**run, "runs": [run]}), encoding="utf-8")
                os.rename(self.path, self.out)
                self.summary = None
            else:
                self.summary = self._merge(names, run)
        except BaseException:
            self.discard()
            raise
        self.discard()
        return self.summary

    def _merge(self, names: list[str], run: dict[str, Any]) -> str | None:
        """Move the files into the existing ``out``, remove the files of the earlier runs this run
        replaces (those it shares a file with), manifest last."""
        earlier = _runs(read_manifest(self.out))
        mine = set(names)
        kept = [r for r in earlier if not set(_listed(r)) & mine]
        still = {n for r in kept for n in _listed(r)}
        old = [n for r in earlier if set(_listed(r)) & mine for n in _listed(r)]
        (self.path / MANIFEST).write_text(to_json_text({**run, "runs": [*kept, run]}), encoding="utf-8")
        overwritten = []
        for n in names:
            dest = self.out / n
            if dest.exists():
                overwritten.append(n)
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.path / n, dest)
        stale = []
        for n in dict.fromkeys(old):
            dest = self.out / n
            if n not in mine and n not in still and dest.is_file():
                dest.unlink()
                stale.append(n)
                parent = dest.parent
                while parent != self.out and not any(parent.iterdir()):
                    parent.rmdir()
                    parent = parent.parent
        os.replace(self.path / MANIFEST, self.out / MANIFEST)
        if not overwritten and not stale:
            return None

        def few(xs: list[str]) -> str:
            return ", ".join(xs[:4]) + (f" and {len(xs) - 4} more" if len(xs) > 4 else "")

        parts = ([f"overwrote {few(overwritten)}"] if overwritten else []) + (
            [f"removed the earlier run's {few(stale)}"] if stale else [])
        return f"replaced an earlier run in {self.out}: " + "; ".join(parts)


def run_output(out: str | Path, command: str = "crident", what: str = "--out") -> RunDir:
    """Write one run's files together: ``with run_output(out) as rd: write_json(rd / "x.json", ...)``.

    ``out`` is checked on the call (:func:`check_out_dir`: an :class:`InputError` naming the path before
    anything is created).  On a normal exit the files are moved into ``out`` with ``manifest.json``
    (:meth:`RunDir.commit`); on an exception, ``KeyboardInterrupt`` included, the temporary folder is removed
    and ``out`` is left untouched.  Call ``rd.commit(partial=True)`` inside the context to keep the files
    written so far with ``complete: false``.
    """
    return RunDir(out, command, what)


# --------------------------------------------------------------------------------- session folders
_STAGE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
STATE_FORMAT = "crident-state/1"
"""The ``format`` of a state file written by :func:`write_state`."""
_MISSING: Any = object()


def _fsync_dir(path: Path) -> None:
    """Flush a folder's entries (a rename inside it) to disk where the platform allows it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. a platform without folder descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def check_stage_name(name: Any) -> str:
    """``name`` if it can name a stage folder: letters, digits, ``_``, ``.``, ``-``, starting with a letter or
    digit (no separator, no hidden name); else an :class:`InputError` naming ``stage``."""
    if not isinstance(name, str) or not _STAGE_NAME.fullmatch(name) or name == MANIFEST:
        raise InputError(f"stage must be a folder name of letters, digits, '_', '.' and '-' starting with a letter "
                         f"or digit (not {MANIFEST!r}), got {name!r}")
    return name


class StageDir(_TemporaryFolder):
    """One stage of a :class:`SessionDir`, written together (use :meth:`SessionDir.stage`).

    Inside the context the stage writes into :attr:`path`, a temporary folder inside the session folder;
    on a normal exit :meth:`commit` moves it to ``out/<name>`` by one rename and appends the stage's entry
    to ``out/manifest.json``.  An exception (``KeyboardInterrupt`` included) removes the temporary folder:
    no file of the stage is left and the manifest is not touched.

    Attributes
    ----------
    name : str
        The stage.
    out : Path
        The stage's final folder, ``session.out / name``.
    path : Path
        The temporary folder the stage writes into, valid inside the context.
    files : list of dict
        After :meth:`commit`: the entries ``{name, bytes, sha256}``, names relative to the session folder
        (``"<stage>/<file>"``).
    """

    def __init__(self, session: SessionDir, name: str, command: str, replace: bool) -> None:
        self.session = session
        self.name = name
        self.out = session.out / name
        self.command = command
        self.replace = replace
        self.path: Path = Path()
        self.files: list[dict[str, Any]] = []
        self._open = False

    def __truediv__(self, name: str) -> Path:
        """``st / "result.json"``: a path inside the stage's temporary folder."""
        return self.path / name

    def __enter__(self) -> StageDir:
        root = ensure_dir(self.session.out, self.session.what)
        self.session.recover(self.name)
        self.path = Path(tempfile.mkdtemp(dir=root, prefix=f".{self.name}.crident-tmp-"))
        _default_mode(self.path, folder=True)
        self._open = True
        return self

    def commit(self, partial: bool = False) -> Path:
        """Move the stage's files into ``out/<name>`` and append its manifest entry; returns that folder.

        Parameters
        ----------
        partial : bool, optional
            ``True`` for a stage stopped early: its files are kept and its entry says ``complete: false``.

        Raises
        ------
        InputError
            The stage exists already (written meanwhile by another process) and ``replace`` was not asked.
        """
        if not self._open:
            raise ValueError(f"commit: stage {self.name!r} is not open (already committed or discarded)")
        old: Path | None = None
        try:
            names = sorted(p.relative_to(self.path).as_posix() for p in self.path.rglob("*") if p.is_file())
            self.files = [{"name": f"{self.name}/{n}", "bytes": (self.path / n).stat().st_size,
                           "sha256": _sha256(self.path / n)} for n in names]
            from crident import __version__

            entry = {"stage": self.name, "command": self.command, "crident": __version__,
                     "time": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
                     "complete": not partial, "files": self.files}
            root = self.session.out
            self.session.manifest()  # a corrupted manifest is refused before anything moves
            if os.path.lexists(self.out):
                if not self.replace:
                    raise InputError(f"stage {self.name!r}: {self.out} exists already; pass replace=True to "
                                     "write the stage again")
                old = Path(tempfile.mkdtemp(dir=root, prefix=f".{self.name}.crident-old-"))
                os.rename(self.out, old / self.name)
            try:
                os.rename(self.path, self.out)
            except BaseException:
                if old is not None:
                    os.rename(old / self.name, self.out)
                raise
            self._open = False
            _fsync_dir(root)
            try:
                self.session._append(entry)
            except BaseException:  # the manifest could not be written: the folder goes back as it was
                shutil.rmtree(self.out, ignore_errors=True)
                if old is not None:
                    os.rename(old / self.name, self.out)
                raise
        except BaseException:
            if self._open:
                self.discard()
            raise
        finally:
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        return self.out


class SessionDir:
    """A session folder that grows: stages are appended, each in its own subfolder with its manifest entry.

    ``out/manifest.json`` lists every stage under ``runs`` (each entry has ``stage``, ``command``, ``time``,
    ``complete`` and its ``files``, named relative to ``out``), and every file under ``files``, so
    :func:`read_manifest` reads it and a :class:`RunDir` writing other files into the same folder keeps the
    stages.  Adding a stage never removes an earlier one.

    Parameters
    ----------
    out : str or Path
        The session folder (created on the first stage); checked with :func:`check_out_dir`.
    command : str, optional
        The command recorded for the stages (a stage may give its own).
    what : str, optional
        The name of ``out`` in the messages (default ``"--out"``).

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp()) / "session"
    >>> with SessionDir(out).stage("design") as st:
    ...     _ = write_json(st / "result.json", {"CF": 1.4})
    >>> json.loads(SessionDir(out).read_stage("design")["result.json"].read_text())
    {'CF': 1.4}
    """

    def __init__(self, out: str | Path, command: str = "crident", what: str = "--out") -> None:
        self.out = check_out_dir(out, what)
        self.command = command
        self.what = what

    def manifest(self) -> dict[str, Any] | None:
        """The session's ``manifest.json`` (``None`` when there is none yet).

        Raises
        ------
        InputError
            The file exists but is not a manifest (truncated or corrupted); the message names its path.
        """
        path = self.out / MANIFEST
        if not path.exists():
            return None
        doc = read_manifest(self.out)
        if doc is None:
            raise InputError(f"{path}: not a valid manifest (truncated or corrupted JSON)")
        return doc

    def stages(self) -> list[str]:
        """The stages recorded in the manifest, in the order they were (last) written."""
        return [str(r["stage"]) for r in _runs(self.manifest()) if isinstance(r.get("stage"), str)]

    def entry(self, name: str) -> dict[str, Any]:
        """The manifest entry of stage ``name`` (an :class:`InputError` listing the stages when absent)."""
        check_stage_name(name)
        for r in _runs(self.manifest()):
            if r.get("stage") == name:
                return r
        raise InputError(f"stage {name!r} is not in {self.out / MANIFEST}; stages: {self.stages()}")

    def stage(self, name: str, *, replace: bool = False, command: str | None = None) -> StageDir:
        """A context writing stage ``name`` into ``out/<name>`` (see :class:`StageDir`).

        Parameters
        ----------
        name : str
            The stage (its folder name, :func:`check_stage_name`).
        replace : bool, optional
            Write an existing stage again (its old folder is replaced by the new one at commit, its
            manifest entry moves to the end).  Default: refuse.
        command : str, optional
            The command recorded for this stage (default: the session's).

        Raises
        ------
        InputError
            A bad name, or the stage exists (in the manifest or as a folder) and ``replace`` is False.
        """
        check_stage_name(name)
        require_bool("replace", replace)
        if not replace and (name in self.stages() or os.path.lexists(self.out / name)):
            raise InputError(f"stage {name!r}: {self.out / name} exists already; pass replace=True to write the "
                             "stage again")
        return StageDir(self, name, self.command if command is None else command, replace)

    def read_stage(self, name: str, verify: bool = True) -> dict[str, Path]:
        """The files of stage ``name`` as ``{file name inside the stage: path}``.

        Parameters
        ----------
        name : str
            The stage.
        verify : bool, optional
            Check every file's size and SHA-256 against the manifest (default).

        Raises
        ------
        InputError
            The stage is not recorded, or (``verify``) a file is missing or differs from its entry.
        """
        out: dict[str, Path] = {}
        prefix = f"{name}/"
        for f in self.entry(name).get("files", []):
            rel = f.get("name", "") if isinstance(f, dict) else ""
            if not (isinstance(rel, str) and rel.startswith(prefix) and rel in _listed({"files": [f]})):
                continue
            path = self.out / rel
            if verify:
                if not path.is_file():
                    raise InputError(f"stage {name!r}: {path} is missing")
                if path.stat().st_size != f.get("bytes") or _sha256(path) != f.get("sha256"):
                    raise InputError(f"stage {name!r}: {path} differs from its manifest entry (size or SHA-256)")
            out[rel[len(prefix):]] = path
        return out

    def recover(self, name: str) -> list[str]:
        """Clear what a killed process left of stage ``name``: its temporary folders are removed, and a stage
        folder moved aside by a replacement that did not finish is moved back.  Called when a stage is
        opened (a session folder has one writer at a time); returns the names of what was cleared.

        Parameters
        ----------
        name : str
            The stage.
        """
        check_stage_name(name)
        done = []
        if not self.out.is_dir():
            return done
        for old in sorted(self.out.glob(f".{name}.crident-old-*")):
            if (old / name).is_dir() and not os.path.lexists(self.out / name):
                os.rename(old / name, self.out / name)
            shutil.rmtree(old, ignore_errors=True)
            done.append(old.name)
        for tmp in sorted(self.out.glob(f".{name}.crident-tmp-*")):
            shutil.rmtree(tmp, ignore_errors=True)
            done.append(tmp.name)
        return done

    def _append(self, entry: dict[str, Any]) -> None:
        """Append (or move to the end) a stage's entry; the manifest is rewritten atomically."""
        doc = self.manifest()
        runs = [r for r in _runs(doc) if r.get("stage") != entry["stage"]] + [entry]
        files = [f for r in runs for f in r.get("files", []) if isinstance(f, dict)]
        from crident import __version__

        top = {"session": True, "command": self.command, "crident": __version__, "time": entry["time"],
               "complete": all(bool(r.get("complete", True)) for r in runs), "files": files, "runs": runs}
        atomic_write_text(self.out / MANIFEST, to_json_text(top))
        _fsync_dir(self.out)


def _state_body(state: Any) -> str:
    return json.dumps(state, sort_keys=True, allow_nan=False, separators=(",", ":"))


def write_state(path: str | Path, obj: Any) -> Path:
    """Save a JSON state atomically with a checksum (temporary file, fsync, rename); returns the path.

    The file holds ``{"format": "crident-state/1", "sha256": ..., "state": obj}``, ``obj`` made plain by
    :func:`to_jsonable` (NaN and inf as ``null``, floats repr-exact).  An interrupted write leaves the
    previous state; :func:`read_state` refuses a file whose checksum does not match.

    Parameters
    ----------
    path : str or Path
        The state file (parent folders are created).
    obj : Any
        JSON-able data: dicts with string keys, lists, numbers, strings, numpy arrays and scalars.
    """
    body = json.dumps(to_jsonable(obj), sort_keys=True, allow_nan=False, default=_default, separators=(",", ":"))
    state = json.loads(body)
    doc = {"format": STATE_FORMAT, "sha256": hashlib.sha256(_state_body(state).encode()).hexdigest(), "state": state}
    path = atomic_write_text(path, json.dumps(doc, sort_keys=True, allow_nan=False, indent=1) + "\n")
    _fsync_dir(path.parent)
    return path


def read_state(path: str | Path, default: Any = _MISSING) -> Any:
    """The state saved by :func:`write_state` at ``path``.

    Parameters
    ----------
    path : str or Path
        The state file.
    default : Any, optional
        Returned when the file does not exist (without it, a missing file is an :class:`InputError`).

    Raises
    ------
    InputError
        The file is missing (and no ``default``), truncated, not a state file, or its checksum does not
        match its content; the message names the path.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        if default is not _MISSING:
            return default
        raise InputError(f"state file {path}: does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"state file {path}: cannot be read ({exc})") from exc
    try:
        doc = json.loads(text)
    except ValueError as exc:
        raise InputError(f"state file {path}: truncated or corrupted (not valid JSON: {exc})") from exc
    if not isinstance(doc, dict) or doc.get("format") != STATE_FORMAT or "state" not in doc:
        raise InputError(f"state file {path}: not a crident state file (format {STATE_FORMAT!r} expected)")
    if hashlib.sha256(_state_body(doc["state"]).encode()).hexdigest() != doc.get("sha256"):
        raise InputError(f"state file {path}: corrupted (its SHA-256 does not match its content)")
    return doc["state"]
