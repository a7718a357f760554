"""``crident.io.save_figure``: the library's one ``savefig``, atomic (temporary file, ``os.replace``).

A figure that fails (an unknown format, an artist that raises while drawn) leaves no file and no temporary file,
and an existing file as it was; the figure is closed in every case; the written PNG has the requested dpi."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.artist  # noqa: E402
import matplotlib.image  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from crident.errors import InputError  # noqa: E402
from crident.io import save_figure  # noqa: E402


class _Broken(matplotlib.artist.Artist):
    """An artist whose drawing fails halfway through a savefig."""

    def draw(self, renderer: object) -> None:
        raise RuntimeError("this artist cannot be drawn")


def _figure() -> plt.Figure:
    fig, ax = plt.subplots(figsize=(3.0, 2.0))
    ax.plot([0, 1, 2], [0, 1, 0])
    return fig


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_writes_the_figure_in_new_folders_and_closes_it(tmp_path: Path) -> None:
    fig = _figure()
    out = save_figure(fig, tmp_path / "a" / "b" / "plot.png", dpi=50)
    assert out == tmp_path / "a" / "b" / "plot.png"
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert matplotlib.image.imread(out).shape[:2] == (100, 150)  # 2 x 3 inches at 50 dpi
    assert _listing(out.parent) == ["plot.png"]  # no temporary file left
    assert not plt.fignum_exists(fig.number)
    pdf = save_figure(_figure(), tmp_path / "plot.pdf")  # the suffix names the format
    assert pdf.read_bytes()[:5] == b"%PDF-"


def test_an_unknown_format_writes_nothing(tmp_path: Path) -> None:
    fig = _figure()
    with pytest.raises(InputError, match=r"path: the figure format is the file's suffix, one of .*'png'.*plot\.nope"):
        save_figure(fig, tmp_path / "sub" / "plot.nope")
    assert _listing(tmp_path) == []  # not even the folder
    assert not plt.fignum_exists(fig.number)
    with pytest.raises(InputError, match="path: .*got 'plot'"):
        save_figure(_figure(), tmp_path / "plot")
    with pytest.raises(InputError, match="dpi"):
        save_figure(_figure(), tmp_path / "plot.png", dpi=0)
    assert _listing(tmp_path) == []


@pytest.mark.parametrize("suffix", ["png", "pdf"])
def test_a_figure_that_fails_to_draw_leaves_the_old_file(tmp_path: Path, suffix: str) -> None:
    # a plain fig.savefig(path) of a PDF opens (truncates) the file before drawing: the old file would be lost
    old = tmp_path / f"plot.{suffix}"
    old.write_bytes(b"the previous figure")
    fig = _figure()
    fig.axes[0].add_artist(_Broken())
    with pytest.raises(RuntimeError, match="cannot be drawn"):
        save_figure(fig, old, dpi=40)
    assert old.read_bytes() == b"the previous figure"
    assert _listing(tmp_path) == [old.name]  # the temporary file is gone
    assert not plt.fignum_exists(fig.number)
    fresh = tmp_path / f"new.{suffix}"
    fig2 = _figure()
    fig2.add_artist(_Broken())
    with pytest.raises(RuntimeError):
        save_figure(fig2, fresh)
    assert _listing(tmp_path) == [old.name]
