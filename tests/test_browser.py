"""The committed report pages, rendered in a real browser (Debian's headless Chromium).

Each ``report/reference/*/index.html`` (and the site index and glossary next to them, where
they exist) is opened at a 1400 px wide viewport, the width of a laptop screen, and checked:

* no table is wider than its container: a table that only fits by scrolling sideways (in an
  ``overflow-x: auto`` box) counts as overflowing, since its right-hand columns are hidden;
* every image has loaded (``complete`` and a natural width);
* no link is broken: a relative link names an existing file, and a ``#fragment`` an existing
  ``id`` (or ``<a name>``) of its page; http(s) links are only checked to be well-formed (no
  network here).

The committed files are never touched: a copy of the page in ``tmp_path`` carries a
``<base href>`` to the page's own folder (so its images resolve exactly as in the original)
and a script, run after ``load``, that measures the layout and writes its findings as JSON
into the DOM, which ``chromium --dump-dom`` prints. One Chromium run per page. A self-test
shows the checker catches a too-wide table, a broken image and a broken link.
"""
from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
from functools import cache
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest

REFERENCE = Path(__file__).resolve().parents[1] / "report" / "reference"
PAGES = sorted(REFERENCE.glob("*/index.html")) + [
    p for p in (REFERENCE / "index.html", REFERENCE / "glossary.html") if p.is_file()]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
WIDTH = 1400

# Runs in the page after load; appends <pre id="browser-check">{json}</pre> to the body.
CHECK_JS = """<script>addEventListener('load', () => {
  const heads = [...document.querySelectorAll('h1,h2,h3,h4,h5,h6')];
  const label = t => {  // the table's caption, else the nearest heading before it
    const c = t.querySelector('caption'); if (c) return c.textContent.trim().slice(0, 90);
    let l = '(before any heading)';
    for (const h of heads) if (h.compareDocumentPosition(t) & Node.DOCUMENT_POSITION_FOLLOWING)
      l = 'under "' + h.textContent.trim().slice(0, 80) + '"';
    return l; };
  const box = e => {  // the nearest block-level ancestor: the table's container
    let p = e.parentElement;
    while (p.parentElement && getComputedStyle(p).display.startsWith('inline')) p = p.parentElement;
    return p; };
  const room = p => { const s = getComputedStyle(p);
    return p.clientWidth - parseFloat(s.paddingLeft) - parseFloat(s.paddingRight); };
  const tables = [...document.querySelectorAll('table')].map((t, i) => ({index: i + 1,
    label: label(t), width: Math.max(t.getBoundingClientRect().width, t.scrollWidth),
    room: room(box(t))}));
  const images = [...document.images].map(im => ({src: im.getAttribute('src') || '',
    alt: im.alt, ok: im.complete && im.naturalWidth > 0}));
  const links = [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href'));
  const de = document.documentElement;
  const out = document.createElement('pre'); out.id = 'browser-check';
  out.textContent = JSON.stringify({viewport: innerWidth, page: de.scrollWidth,
    room: de.clientWidth, tables, images, links});
  document.body.appendChild(out); });</script>"""


def need_chromium() -> str:
    """The Chromium binary, else skip (or fail, in CI, where .ci/run installs it)."""
    if CHROMIUM is None:
        if os.environ.get("CI"):
            pytest.fail("CI needs Chromium for the report browser check (.ci/run installs it)")
        pytest.skip("no Chromium here: the committed report pages are not checked in a browser "
                    "(install: apt-get install chromium)")
    return CHROMIUM


def render(page: Path, work: Path) -> dict:
    """Open a probed copy of ``page`` at WIDTH px; the measurements of CHECK_JS."""
    text = page.read_text(encoding="utf-8")
    base = f'<base href="{page.parent.as_uri()}/">'
    text, n = re.subn(r"<head(\s[^>]*)?>", lambda m: m.group(0) + base, text, count=1, flags=re.I)
    text = text if n else base + text  # no <head>: the <base> goes first
    cut = text.lower().rfind("</body>")
    text = text[:cut] + CHECK_JS + text[cut:] if cut >= 0 else text + CHECK_JS
    probe = work / "probe.html"
    probe.write_text(text, encoding="utf-8")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--hide-scrollbars", f"--user-data-dir={work / 'chromium'}",
             "--virtual-time-budget=5000", f"--window-size={WIDTH},1000"]
    r = subprocess.run([need_chromium(), *flags, "--dump-dom", probe.as_uri()],
                       capture_output=True, text=True, timeout=120)
    m = re.search(r'<pre id="browser-check">(.*?)</pre>', r.stdout, re.S)
    assert m, f"the check script did not run in {page}: {r.stderr[-2000:]}"
    return json.loads(html.unescape(m.group(1)))


class Anchors(HTMLParser):
    """The fragment targets of a page: every ``id`` and every ``<a name>``."""

    def __init__(self) -> None:
        super().__init__()
        self.names: set[str] = set()

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for k, v in attrs:
            if v and (k == "id" or (tag == "a" and k == "name")):
                self.names.add(v)


@cache
def anchors(page: Path) -> frozenset[str]:
    parser = Anchors()
    parser.feed(page.read_text(encoding="utf-8", errors="replace"))
    return frozenset(parser.names)


def link_problems(page: Path, hrefs: list[str]) -> list[str]:
    """Broken links of ``page``, resolved against its own (original) folder."""
    bad = []
    for href in dict.fromkeys(hrefs):  # each distinct link once, in page order
        parts = urlsplit(href.strip())
        if parts.scheme in ("mailto", "data"):
            continue
        if parts.scheme in ("http", "https"):  # no network: well-formed is all we can ask
            if not parts.netloc or re.search(r"\s", href.strip()):
                bad.append(f"malformed external link {href!r}")
            continue
        if parts.scheme or parts.netloc or parts.path.startswith("/"):
            bad.append(f"link {href!r} does not work in a copied report (use a relative link)")
            continue
        target = (page.parent / unquote(parts.path)).resolve() if parts.path else page
        if target.is_dir():
            target = target / "index.html"
        if not target.is_file():
            bad.append(f"broken link {href!r}: no file {target}")
        elif parts.fragment and target.suffix in (".html", ".htm") \
                and unquote(parts.fragment) not in anchors(target):
            bad.append(f"broken link {href!r}: no id {parts.fragment!r} in {target.name}")
    return bad


def page_problems(page: Path, work: Path) -> list[str]:
    """Everything wrong with ``page`` at WIDTH px, one readable line each."""
    res = render(page, work)
    bad = [f"viewport is {res['viewport']} px, not {WIDTH}"] if res["viewport"] != WIDTH else []
    if res["page"] > res["room"] + 1:
        bad.append(f"the page scrolls sideways: {res['page']} px wide in {res['room']} px")
    bad += [f"table {t['index']} ({t['label']}) overflows: {t['width']:.0f} px in "
            f"{t['room']:.0f} px" for t in res["tables"] if t["width"] > t["room"] + 1]
    bad += [f"image did not load: {i['alt'] or '(no alt)'} src={i['src'][:80]!r}"
            for i in res["images"] if not i["ok"]]
    return bad + link_problems(page, res["links"])


@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(REFERENCE)) for p in PAGES])
def test_report_page_renders_cleanly_at_1400px(page: Path, tmp_path: Path) -> None:
    problems = page_problems(page, tmp_path)
    assert not problems, f"{page.relative_to(REFERENCE)}:\n  " + "\n  ".join(problems)


def test_some_report_pages_are_checked() -> None:
    assert any(p.parent != REFERENCE for p in PAGES), f"no report page under {REFERENCE}"


def test_the_checker_catches_a_wide_table_a_broken_image_and_a_broken_link(tmp_path: Path) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "other.html").write_text("<html><body><h2 id='there'>There</h2></body></html>")
    cells = "".join(f"<td>column-{i}-with-a-long-value</td>" for i in range(60))
    page = site / "index.html"
    page.write_text(
        "<!DOCTYPE html><html><head><title>t</title></head><body><h2 id='top'>Good</h2>"
        "<table><tr><td>fits</td></tr></table><img alt='dot' src='data:image/png;base64,"
        "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNk+M9QDwADhgGAWjR9awAAAABJRU5ErkJggg=='>"
        "<a href='other.html#there'>ok</a><a href='#top'>ok</a><a href='https://example.org/'>ok</a>"
        "<a href='mailto:a@b.c'>ok</a><h2>Bad</h2><div style='overflow-x:auto'><table><tr>"
        f"{cells}</tr></table></div><img alt='gone' src='missing.png'>"
        "<a href='nowhere.html'>x</a><a href='other.html#gone'>x</a><a href='#nope'>x</a>"
        "<a href='https://'>x</a></body></html>")
    (tmp_path / "work").mkdir()
    problems = page_problems(page, tmp_path / "work")
    assert len(problems) == 6, problems  # and the good table, image and links pass
    assert re.match(r'table 2 \(under "Bad"\) overflows: \d+ px in \d+ px', problems[0]), problems
    assert "image did not load: gone src='missing.png'" in problems[1]
    assert [p.split(":")[0] for p in problems[2:]] == [
        "broken link 'nowhere.html'", "broken link 'other.html#gone'", "broken link '#nope'",
        "malformed external link 'https"]
