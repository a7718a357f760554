"""Notebook use (issue 22): every public plot function draws into given axes and returns their figure; the HTML
views of a solver Result, a FrequencyResponse, an ExperimentRecord, a monitoring Session, LoopshapingBounds and a
CycleAnalysis.

The plot functions are found by introspection (every public function or method named ``plot``, ``plot_*`` or
``*_figure`` in the library's modules, and every public function that builds subplots): each must take ``ax`` or
``axes`` and have a case in :data:`CASES` (or be a named exception), so a new plot function without them fails here.
"""

from __future__ import annotations

import html
import importlib
import inspect
import re
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Callable
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from crident.errors import InputError  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"crident": "crident", "formulations": "crident.formulations", "solvers": "crident.solvers",
           "plants": "crident.plants"}
PLOT_NAME = re.compile(r"^plot($|_)|_figure$")
NOT_PLOTS = {
    "crident.io.save_figure": "writes a figure it is given; draws nothing",
    "crident.monitoring.analysis.CycleAnalysis.plot": "writes three files into a folder through plot_etfe, "
                                                      "plot_robustness and LoopshapingBounds.plot (tested here)",
    "crident.reproduce.chapter3.plot_all": "writes Figures 46-54 into a folder through the plot_* tested here",
    "crident.reproduce.fig35.plot_all": "writes a folder of figures through the reproduction's private helpers",
    "crident.reproduce.weyl_model0.write_pareto": "writes pareto.json, .csv and .png into a folder (the figure is "
                                                  "drawn inline; the Weyl reproduction is edited elsewhere)",
}
"""Public names that match but are writers of files or folders, each with the reason."""
HOSTILE = '<script>alert("x")</script> & <b>'
HOSTILE_NAME = "<script>alert(1)</script> & <b>"
"""A hostile name where quotes are not allowed (channel names and units)."""


def _modules() -> list[str]:
    out = []
    for folder, package in FOLDERS.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            parts = [p for p in path.relative_to(ROOT / folder).with_suffix("").parts if p != "__init__"]
            if any(p.startswith("_") for p in parts):  # private modules (__main__, the plumbing of _figures)
                continue
            out.append(".".join([package, *parts]))
    return out


def plot_functions() -> dict[str, Callable[..., Any]]:
    """Every public plot function and method of the library, by qualified name."""
    found: dict[str, Callable[..., Any]] = {}
    for name in _modules():
        mod = importlib.import_module(name)
        for n, obj in vars(mod).items():
            if n.startswith("_"):
                continue
            if inspect.isfunction(obj) and obj.__module__ == name:
                src = inspect.getsource(obj)
                if PLOT_NAME.search(n) or "subplots(" in src or "panels(" in src:
                    found[f"{name}.{n}"] = obj
            elif inspect.isclass(obj) and obj.__module__ == name:
                for m, f in vars(obj).items():
                    if not m.startswith("_") and inspect.isfunction(f) and PLOT_NAME.search(m):
                        found[f"{name}.{obj.__qualname__}.{m}"] = f
    return found


# ------------------------------------------------------------------------------------------------ fixtures
def _signals() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"u": rng.normal(size=(40, 2)), "y": rng.normal(size=(40, 2))}


def _response(method: str = "etfe") -> Any:
    from crident.plants import model0

    from crident.frequency.response import FrequencyResponse

    idx, Ns, T = np.array([1, 2, 3, 5, 8, 13, 21, 34, 55, 89, 120, 140]), 300, 1.0
    G = model0().line_response(idx, Ns, T)
    defined = np.ones(G.shape, bool)
    defined[4, 0, 1] = False
    return FrequencyResponse(G, idx, Ns, T, defined, method=method)


@pytest.fixture(scope="module")
def bounds() -> Any:
    from crident.robust.loopshaping import loopshaping_bounds

    F = _response()
    L = F.shape[0]
    G = F.response.copy()
    G[4, 0, 1] = 0.0
    R = np.full((L, 2, 2), 0.05)
    Wp = np.full(L, 0.5 + 0j)
    return loopshaping_bounds(G, R, Wp, frequencies=F.frequencies, rtol=1e-3)


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Any:
    from monitoring_specs import SISO

    from crident.monitoring import Session, SessionSpec

    doc = tomllib.loads(SISO)
    s = Session(SessionSpec.from_dict(doc), tmp_path_factory.mktemp("nb") / "session")
    s.run(cycles=3)
    assert s.last_analysis is not None
    return s


@pytest.fixture(scope="module")
def loop() -> Any:
    from crident.plants import named

    from crident.control import pi_controller
    from crident.control.simulate import simulate_loop

    P = named.get_plant("model0")
    return simulate_loop(P, pi_controller(P), [1.0, 0.0], T=15.0, N=40, noise=0.01, seed=1)


@pytest.fixture(scope="module")
def column() -> Any:
    from crident.plants.column import weischedel_mcavoy

    return weischedel_mcavoy()


@pytest.fixture(scope="module")
def c3() -> tuple[Any, Any, dict[str, Any]]:
    from crident.reproduce import chapter3

    ex = chapter3.experiment_design()
    run = chapter3.run_condition(ex, "noise-free", None, True)
    assert all(f["ok"] for f in run["fits"].values())
    return chapter3, ex, run


def _stage_designs() -> dict[str, Any]:
    from crident.monitoring.designs import StageDesign
    from crident.signals import layouts, synthesize

    out = {}
    for k, Ns in zip(("1", "2", "3"), (30, 24, 24), strict=True):
        lay = layouts.flat(Ns, 2.0, 3)
        out[k] = StageDesign(k, "open", 2.0, Ns, synthesize(lay), lay, np.ones(1))
    return out


def _table11_doc() -> dict[str, Any]:
    def stage(k: str, v: float) -> dict[str, Any]:
        return {"stage": k, "session_sigma_min_gain": v, "mfd": {"weighted": {"sigma_min_gain": 2 * v},
                                                                 "unweighted": {"sigma_min_gain": 3 * v}}}

    runs = [{"open": {"stages": [stage(k, 0.1 * (i + 1)) for i, k in enumerate(("1", "2", "3a"))]},
             "closed": {"stages": [stage("3b", 0.5)]}}]
    return {"runs": runs, "true_sigma_min": 0.2}


def _bench_rows() -> list[dict[str, Any]]:
    return [{"accepted": True, "solver": s, "ok": ok, "Ns": Ns, "wall_seconds": w}
            for s, ok, Ns, w in (("ipopt", True, 210, 1.5), ("ipopt", False, 1024, 9.0), ("polya", True, 210, 0.2))]


# (request) -> (draw(path=None, **{kw: axes}), kw, number of panels)
Case = Callable[[pytest.FixtureRequest], tuple[Callable[..., Any], str, int]]
CASES: dict[str, Case] = {
    "crident.signals.plots.signals_figure": lambda r: (
        lambda path=None, **kw: _no_path(path) or importlib.import_module("crident.signals.plots").signals_figure(
            1.0, _signals(), "t", **kw), "axes", 4),
    "crident.reproduce.common.plot_case": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.reproduce.common").plot_case(
            path, 1.0, _signals(), "t", **kw), "axes", 4),
    "crident.reproduce.common.plot_state_space": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.reproduce.common").plot_state_space(
            path, {"a": _signals()["y"]}, "t", **kw), "ax", 1),
    "crident.reproduce.table2.plot_signals": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.reproduce.table2").plot_signals(
            path, 1.0, _signals(), "t", **kw), "axes", 4),
    "crident.frequency.response.FrequencyResponse.plot_magnitude": lambda r: (
        lambda path=None, **kw: _response().plot_magnitude(path, truth=_response().response, **kw), "axes", 4),
    "crident.frequency.response.FrequencyResponse.plot_phase": lambda r: (
        lambda path=None, **kw: _response().plot_phase(path, truth=_response().response, **kw), "axes", 4),
    "crident.frequency.response.FrequencyResponse.plot_singular_values": lambda r: (
        lambda path=None, **kw: _response().plot_singular_values(path, **kw), "ax", 1),
    "crident.robust.plots.plot_loopshaping": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.robust.plots").plot_loopshaping(
            r.getfixturevalue("bounds"), path, sigma={"S": np.full(12, 0.3)}, title="t", **kw), "axes", 3),
    "crident.robust.loopshaping.LoopshapingBounds.plot": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("bounds").plot(path, title="t", **kw), "axes", 3),
    "crident.monitoring.plots.plot_etfe": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.monitoring.plots").plot_etfe(
            r.getfixturevalue("session").last_analysis, path, "t", **kw), "axes", 1),
    "crident.monitoring.plots.plot_robustness": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.monitoring.plots").plot_robustness(
            r.getfixturevalue("session").last_analysis, path, "t", **kw), "ax", 1),
    "crident.control.simulate.LoopResult.plot": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("loop").plot(path, "t", **kw), "axes", 3),
    "crident.plants.column.DistillationColumn.plot_step_responses": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("column").plot_step_responses(path, N=4, **kw), "axes", 4),
    "crident.reproduce.bench.plot": lambda r: (
        lambda path=None, **kw: _no_path(path) or importlib.import_module("crident.reproduce.bench").plot(
            _bench_rows(), **kw), "ax", 1),
    "crident.reproduce.table10.plot_stages": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.reproduce.table10").plot_stages(
            path, _stage_designs(), **kw), "axes", 2),
    "crident.reproduce.table11.plot_sigma_min": lambda r: (
        lambda path=None, **kw: importlib.import_module("crident.reproduce.table11").plot_sigma_min(
            path, _table11_doc(), **kw), "ax", 1),
    "crident.reproduce.chapter3.plot_experiment": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("c3")[0].plot_experiment(
            path, r.getfixturevalue("c3")[1], r.getfixturevalue("c3")[2], None, **kw), "axes", 5),
    "crident.reproduce.chapter3.plot_fit": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("c3")[0].plot_fit(
            path, r.getfixturevalue("c3")[1], r.getfixturevalue("c3")[2], "t", **kw), "axes", 8),
    "crident.reproduce.chapter3.plot_steps": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("c3")[0].plot_steps(path, r.getfixturevalue("c3")[2], "t", **kw),
        "axes", 4),
    "crident.reproduce.chapter3.plot_tracking": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("c3")[0].plot_tracking(
            path, [r.getfixturevalue("c3")[2]], "t", **kw), "axes", 4),
    "crident.reproduce.chapter3.plot_weights": lambda r: (
        lambda path=None, **kw: r.getfixturevalue("c3")[0].plot_weights(
            path, r.getfixturevalue("c3")[1], r.getfixturevalue("c3")[2], "t", **kw), "axes", 3),
}
NO_PATH = {"crident.signals.plots.signals_figure", "crident.reproduce.bench.plot"}
"""Plot functions without a ``path`` (they return the figure only)."""


def _no_path(path: Any) -> None:
    assert path is None, "this plot function takes no path"


def _artists(ax: Any) -> int:
    return len(ax.lines) + len(ax.collections) + len(ax.patches) + len(ax.containers) + len(ax.images)


# --------------------------------------------------------------------------------------------- introspection
def test_every_public_plot_function_takes_ax_or_axes_and_has_a_case() -> None:
    found = plot_functions()
    plots = {k: f for k, f in found.items() if k not in NOT_PLOTS}
    assert set(NOT_PLOTS) <= set(found), f"stale exceptions: {sorted(set(NOT_PLOTS) - set(found))}"
    missing = [k for k, f in plots.items() if not {"ax", "axes"} & set(inspect.signature(f).parameters)]
    assert not missing, f"plot functions without ax/axes: {missing}"
    assert set(plots) == set(CASES), (f"without a case here: {sorted(set(plots) - set(CASES))}; "
                                      f"cases of no plot function: {sorted(set(CASES) - set(plots))}")
    for k, f in plots.items():  # documented, and typed to return the figure
        doc = inspect.getdoc(f) or ""
        kw = "ax" if "ax" in inspect.signature(f).parameters else "axes"
        assert re.search(rf"^{kw} : ", doc, re.M), f"{k}: '{kw}' is not documented"
        assert "matplotlib.figure.Figure" in doc, f"{k}: the returned Figure is not documented"


@pytest.mark.parametrize("name", sorted(CASES))
def test_draws_into_the_given_axes_and_returns_their_figure(name: str, request: pytest.FixtureRequest,
                                                          tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    draw, kw, n = CASES[name](request)
    monkeypatch.chdir(tmp_path)
    fig, axs = plt.subplots(n, 1, squeeze=False)
    extra = fig.add_subplot(111, label="extra")
    other = plt.figure()
    try:
        given = axs[0, 0] if kw == "ax" else list(axs[:, 0])
        before = plt.get_fignums()
        out = draw(**{kw: given})
        assert out is fig and isinstance(out, Figure)
        assert plt.get_fignums() == before  # no figure created
        assert all(_artists(ax) > 0 for ax in axs[:, 0]), [_artists(ax) for ax in axs[:, 0]]
        assert _artists(extra) == 0 and not other.axes
        assert list(tmp_path.iterdir()) == []  # no file written
        # the wrong count, Axes of two figures, a path beside the axes: refused, naming the parameter
        wrong = [*axs[:, 0], extra]
        rule = "one matplotlib Axes" if kw == "ax" else f"a sequence of {n} matplotlib Axes"
        with pytest.raises(InputError, match=rf"^{kw} must be {rule}"):
            draw(**{kw: wrong})
        with pytest.raises(InputError, match=rf"^{kw} must be"):
            draw(**{kw: "not axes"})
        if n > 1:
            mixed = [*axs[:-1, 0], other.add_subplot(111)]
            with pytest.raises(InputError, match=rf"^{kw}: every Axes must belong to one figure"):
                draw(**{kw: mixed})
        if name not in NO_PATH:
            with pytest.raises(InputError, match=rf"^path: with {kw} given"):
                draw(path=tmp_path / "x.png", **{kw: given})
            assert not (tmp_path / "x.png").exists()
    finally:
        plt.close(fig)
        plt.close(other)


def test_without_axes_a_new_bare_figure_written_to_the_path(tmp_path: Path) -> None:
    F = _response()
    before = plt.get_fignums()
    fig = F.plot_magnitude()
    assert isinstance(fig, Figure) and len(fig.axes) == 4 and plt.get_fignums() == before  # not through pyplot
    assert fig.texts and fig.texts[0].get_text() == "etfe: magnitude"  # its own figure gets the title
    path = tmp_path / "sub" / "m.png"
    fig2 = F.plot_magnitude(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and len(fig2.axes) == 4
    np.testing.assert_allclose(fig2.axes[0].lines[0].get_ydata(), np.abs(F.response[:, 0, 0]))
    assert plt.get_fignums() == before


# ------------------------------------------------------------------------------------------------ HTML views
class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[str] = []
        self.text: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        for k, v in attrs:
            assert not k.startswith("on") and k not in ("src", "href"), (k, v)  # no script, no external resource

    def handle_data(self, data: str) -> None:
        self.text.append(data)


def _check_fragment(frag: str, hostile: str | None = None) -> str:
    """Well-formed (one root element, XML-parseable), no script or resource; returns the visible text."""
    root = ET.fromstring(frag)
    assert root.tag == "div"
    p = _Tags()
    p.feed(frag)
    p.close()
    assert "script" not in p.tags and "img" not in p.tags and "link" not in p.tags and "style" not in p.tags
    text = "".join(p.text)
    if hostile is not None:
        assert hostile in text and html.escape(hostile) in frag  # shown as text, escaped in the markup
    return text


def _g(x: float, digits: int = 6) -> str:
    return f"{x:.{digits}g}"


def test_result_html_and_repr() -> None:
    from crident.formulations import min_cf_y
    from crident.plants import model0
    from crident.solvers import solve

    from crident.signals.layouts import zippered

    f = min_cf_y(zippered(2, 32, 1.0, 4, na=1, hf=0.3), model0(), max_du=2.0, max_abs_u=2.4, max_abs_y=9.0,
                 lift=False)
    r = solve(f, "ipopt", starts=2, seed=0)
    assert r.ok
    r.message = HOSTILE
    text = _check_fragment(r._repr_html_(), HOSTILE)
    assert _g(r.objective) in text and _g(r.max_residual) in text and r.status in text
    for k, v in r.residuals.items():
        assert k in text and _g(float(v)) in text
    u1 = r.signals["u"][:, 0]
    cf = np.abs(u1).max() / np.sqrt(np.mean(u1 ** 2))  # the crest factor, by hand
    assert _g(cf) in text
    assert f"<th>starts</th><td>{len(r.starts)}</td>" in r._repr_html_()
    iters = sum(st["iterations"] for st in r.starts)
    assert f"<td>{iters}</td>" in r._repr_html_()
    rep = repr(r)
    assert rep.startswith("Result(status=") and len(rep) < 400 and "ok=True" in rep and "array" not in rep


def test_frequency_response_html_and_repr() -> None:
    F = _response(HOSTILE)
    frag = F._repr_html_()
    text = _check_fragment(frag, HOSTILE)
    w = F.frequencies
    assert f"{_g(w.min(), 4)} .. {_g(w.max(), 4)}" in text
    assert _g(abs(F.response[0, 0, 0])) in text and _g(abs(F.response[-1, 1, 1])) in text
    assert frag.count("<tr>") == 9 + 1 + 11  # the fields, the header, first 5 + "..." + last 5 lines
    assert "47 of 48" in text
    rep = repr(F)
    assert rep.startswith("FrequencyResponse(") and "lines=12" in rep and "defined=47/48" in rep and len(rep) < 300


def test_record_html() -> None:
    from crident.record import ExperimentRecord

    rng = np.random.default_rng(1)
    u, y = rng.normal(size=(60, 2)), rng.normal(size=(60, 1))
    rec = ExperimentRecord(u, y, 2.0, period=20, inputs=["<u>&1", "u2"], input_units=[HOSTILE_NAME, None],
                           u_op=[1.5, -2.0], extra={"r": np.zeros((60, 1))})
    frag = rec._repr_html_()
    text = _check_fragment(frag, HOSTILE_NAME)
    assert "<u>&1" in text and "&lt;u&gt;&amp;1" in frag
    assert "<td>1.5</td>" in frag and "<td>-2</td>" in frag  # the operating points
    assert _g(float(np.sqrt(np.mean(u[:, 0] ** 2)))) in text and _g(float(y.max())) in text
    assert "<th>whole cycles</th><td>3</td>" in frag and "r (1)" in text  # three cycles, the extra signal


def test_session_html_and_repr(session: Any) -> None:
    summ = session.summary()
    frag = session._repr_html_()
    text = _check_fragment(frag)
    assert summ["name"] in text and str(summ["cycles"]) in text
    decisions = [d for st in summ["stages"] for d in st["decisions"]]
    assert len(decisions) == 3 and frag.count("<tr>") >= 3 + len(summ["stages"])
    for d in decisions:
        assert d["action"] in text
        for k, lines in d["failed"].items():
            assert k in text and (not lines or f"{k} ({len(lines)} lines: {lines[0]}" in text)
    rep = repr(session)
    assert rep.startswith(f"Session({summ['name']!r}") and "cycles=3" in rep


def test_session_html_escapes_its_name(tmp_path: Path) -> None:
    from monitoring_specs import SISO

    from crident.monitoring import Session, SessionSpec

    doc = tomllib.loads(SISO)
    doc["session"]["name"] = HOSTILE
    s = Session(SessionSpec.from_dict(doc), tmp_path / "session")
    text = _check_fragment(s._repr_html_(), HOSTILE)
    assert "no cycle run yet" in text and "s1 cycle 1" in text


def test_loopshaping_bounds_html_and_repr(bounds: Any) -> None:
    from crident.robust.loopshaping import STATUSES

    frag = bounds._repr_html_()
    text = _check_fragment(frag)
    L = bounds.c["S"].shape[0]
    for k in bounds.which:
        st = bounds.status[k]
        counts = "".join(f"<td>{int((st == s).sum())}</td>" for s in STATUSES)
        assert f"<tr><td>{k}</td>{counts}" in frag  # the status counts, by hand
        av = st == "available"
        assert av.any()
        assert _g(float(bounds.c[k][av].min())) in text  # the smallest available c_T
        assert _g(float(bounds.c[k][L - 1])) in text and _g(float(bounds.c[k][0])) in text  # first and last lines
    assert frag.count("<tr>") == 5 + (1 + len(bounds.which)) + (1 + 11)  # fields, per-T table, 5 + ... + 5 lines
    rep = repr(bounds)
    assert rep.startswith("LoopshapingBounds(on='data'") and f"lines={L}" in rep and "array" not in rep


def test_cycle_analysis_html_and_repr(session: Any) -> None:
    a = session.last_analysis
    frag = a._repr_html_()
    text = _check_fragment(frag)
    rho = a.rho[np.isfinite(a.rho)]
    assert _g(float(rho.max())) in text
    assert f"<th>lines with rho &gt;= 1</th><td>{int((rho >= 1).sum())} of {a.rho.size}</td>" in frag
    assert f"<th>lines analysed</th><td>{a.lines.size}</td>" in frag and type(a.model).__name__ in text
    shown = a.lines.size if a.lines.size <= 10 else 11
    assert frag.count("<tr>") == 9 + len(a.loopshaping.which) + 1 + shown
    assert f"<td>{int(a.lines[-1])}</td>" in frag and _g(float(a.sigma_S[-1])) in text
    rep = repr(a)
    assert rep.startswith(f"CycleAnalysis(cycles={a.cycles}") and "array" not in rep
