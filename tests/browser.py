"""Render a static page in headless Chromium (Debian's ``chromium``) and report what the browser saw.

:func:`render` loads a copy of the page with a small probe script appended (beside the page, so every relative
path resolves as in the page itself), lets the page load (``--virtual-time-budget``), and reads back from the
dumped DOM: every image's ``naturalWidth``, every table's row count, every link as the browser resolved it and
the page's element ids.  :func:`screenshot` writes a PNG of the page itself.
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

import pytest

PROBE = """<script>
window.addEventListener("load", function () {
  var r = {images: [], tables: [], links: [], ids: []};
  document.querySelectorAll("img").forEach(function (i) {
    r.images.push({src: i.getAttribute("src"), naturalWidth: i.naturalWidth, complete: i.complete}); });
  document.querySelectorAll("table").forEach(function (t) {
    r.tables.push({rows: t.querySelectorAll("tr").length, header: t.querySelectorAll("th").length}); });
  document.querySelectorAll("a[href]").forEach(function (a) { r.links.push(a.href); });
  document.querySelectorAll("[id]").forEach(function (e) { r.ids.push(e.id); });
  var p = document.createElement("pre"); p.id = "crident-probe"; p.textContent = JSON.stringify(r);
  document.body.appendChild(p);
});
</script>
"""

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions")


def chromium() -> str:
    """The chromium executable; the test is skipped when there is none, except in CI (``CI`` set), where it
    fails."""
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (CI installs Debian's chromium package: .ci/run)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return exe


def _run(args: list[str], timeout: float = 120.0) -> str:
    with tempfile.TemporaryDirectory(prefix="crident-chromium-") as profile:
        proc = subprocess.run([chromium(), *FLAGS, f"--user-data-dir={profile}", *args], capture_output=True,
                              text=True, timeout=timeout, check=False)
    if proc.returncode != 0:
        raise AssertionError(f"chromium exited {proc.returncode}: {proc.stderr[-2000:]}")
    return proc.stdout


def render(page: Path) -> dict[str, Any]:
    """Load ``page`` in the browser; returns ``images`` ({src, naturalWidth, complete}), ``tables`` ({rows,
    header}), ``links`` (absolute URLs as resolved) and ``ids``, with ``probe`` the URL of the loaded copy."""
    page = Path(page).resolve()
    probe = page.with_name(f".probe-{page.name}")
    text = page.read_text(encoding="utf-8")
    assert "</body>" in text, f"{page}: no </body>"
    probe.write_text(text.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    try:
        dom = _run(["--run-all-compositor-stages-before-draw", "--virtual-time-budget=10000", "--dump-dom",
                    probe.as_uri()])
    finally:
        probe.unlink()
    m = re.search(r'<pre id="crident-probe">(.*?)</pre>', dom, re.S)
    assert m, f"{page}: the probe did not run (no load event?)"
    out = json.loads(html.unescape(m.group(1)))
    out["probe"] = probe.as_uri()
    return out


def broken_links(seen: dict[str, Any], page: Path) -> list[str]:
    """The links of a rendered page that lead nowhere: a ``file:`` URL to no file, an anchor to no id of the
    page, or any other scheme (the pages link only files of the run)."""
    bad = []
    for href in seen["links"]:
        u = urlparse(href)
        if u.scheme != "file":
            bad.append(href)
            continue
        target = Path(unquote(u.path))
        if href.split("#")[0] == seen["probe"]:
            if u.fragment and u.fragment not in seen["ids"]:
                bad.append(href)
            continue
        if not target.is_file():
            bad.append(href)
    return bad


def screenshot(page: Path, dest: Path, width: int = 1200, height: int = 3000) -> Path:
    """A PNG of ``page`` as the browser draws it, written to ``dest``."""
    _run([f"--window-size={width},{height}", f"--screenshot={Path(dest).resolve()}", Path(page).resolve().as_uri()])
    return Path(dest)
