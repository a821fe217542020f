"""One page template per study kind, from shared parts: every report page is a
:class:`Page`, written as ``index.html`` and ``report.md``.

Order, for every kind: the verdict (paper-like, comparison, peers) or the findings
(ablation, fingerprint, mission) in three to seven sentences, then the tables, then the
figures with their captions, then notes, then provenance. A section with nothing in it is
left out. Every page links its sibling files and the index of all reports and the
glossary (:mod:`report.pages.site`), one folder up.
"""
from __future__ import annotations

import base64
import html
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from idto_study.report.text.tables import TextTable
from idto_study.report.text.writers import md_row, md_text, to_html, to_markdown

__all__ = ["KINDS", "Figure", "Section", "Page", "sibling_links", "anchor", "CSS", "SITE_CSS"]

#: Study kind -> the title of the section that opens its page.
KINDS: dict[str, str] = {"paper": "Verdict", "comparison": "Verdict", "peers": "Verdict",
                         "ablation": "Findings", "fingerprint": "Findings",
                         "mission": "Findings", "suite": "Verdict"}
#: Section roles, in page order (between the opening summary and the provenance).
_ROLES = ("table", "figure", "notes")
#: The site's shared pages, one folder up from every report (:mod:`report.pages.site`).
INDEX, GLOSSARY = "../index.html", "../glossary.html"

CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:20px auto;
max-width:1320px;padding:0 16px;color:#222;line-height:1.45}
h1{font-size:1.55em;margin-bottom:.2em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;
margin-top:1.6em} h3{margin-bottom:.3em}
nav.links{font-size:13px;background:#f4f6f9;padding:6px 10px;border-radius:4px}
nav.links a{margin-right:.6em} .summary li{margin-bottom:.35em;overflow-wrap:anywhere}
table.results,table.env{border-collapse:collapse;margin:.4em 0 .4em 0;font-size:13px}
table.results th,table.results td,table.env td,table.env th{border:1px solid #d0d0d0;
padding:3px 6px} table.results th{background:#f0f3f7;font-weight:600;vertical-align:bottom}
table.results th.group{background:#dfe7f1}
table.results td{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
table.results td.metric,table.results td.txt{text-align:left;white-space:normal;
overflow-wrap:anywhere}
table.results td.paper{color:#555;background:#fafafa}
table.results tbody tr:nth-child(even) td{background-color:#f9fbfd}
p.caption{font-size:13px;color:#444;margin:.2em 0 1.4em 0;max-width:1100px}
figure{margin:1em 0 2em 0} figure img{max-width:100%;border:1px solid #e3e3e3}
figcaption{font-size:13px;color:#444;max-width:1100px} .meta{color:#555;font-size:13px}
"""
#: The site's own pages (index, glossary: :mod:`report.pages.site`): one table or list.
SITE_CSS = ("body{font-family:-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;max-width:"
            "1000px;margin:20px auto;padding:0 16px;line-height:1.45;color:#222}"
            "dt{font-weight:600;margin-top:.8em} table{border-collapse:collapse}"
            "td,th{border:1px solid #d0d0d0;padding:4px 8px;text-align:left;overflow-wrap:anywhere}")


@dataclass
class Figure:
    """A PNG (with its PDF beside it) and the caption that says what to look at."""

    png: Path
    caption: str


@dataclass
class Section:
    """A titled part of a page: paragraphs, bullets, tables (each with its caption) or
    figures; ``role`` places it (:data:`_ROLES`)."""

    title: str
    role: str = "table"
    paragraphs: list[str] = field(default_factory=list)
    bullets: list[str] = field(default_factory=list)
    tables: list[TextTable] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)

    def empty(self) -> bool:
        return not (self.paragraphs or self.bullets or self.tables or self.figures)


def sibling_links(folder: Path, names: Sequence[str]) -> list[tuple[str, str]]:
    """(label, href) for the files of a report folder, grouped by stem: "table2 (csv, md,
    tex)" becomes three links; the page's own index.html and report.md are left out."""
    stems: dict[str, list[str]] = {}
    for name in sorted(names):
        if name in ("index.html", "report.md"):
            continue
        p = Path(name)
        stems.setdefault(p.stem, []).append(p.suffix.lstrip("."))
    return [(f"{stem}.{ext}", f"{stem}.{ext}") for stem, exts in stems.items() for ext in exts]


@dataclass
class Page:
    """A report page of one study ``kind`` (:data:`KINDS`)."""

    kind: str
    title: str
    intro: str
    summary: list[str]
    sections: list[Section] = field(default_factory=list)
    links: list[tuple[str, str]] = field(default_factory=list)
    provenance: list[tuple[str, str]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown page kind {self.kind!r}: one of {sorted(KINDS)}")

    def ordered(self) -> list[Section]:
        """The non-empty sections in page order (stable within a role)."""
        return sorted((s for s in self.sections if not s.empty()),
                      key=lambda s: _ROLES.index(s.role))

    # ----------------------------------------------------------------- markdown
    def markdown(self) -> str:
        """``report.md``: every text escaped for Markdown (:func:`report.text.writers.md_text`;
        names and descriptions come from the store)."""
        esc = md_text
        md = [f"# {esc(self.title)}", "", esc(self.intro), "",
              f"[All reports]({INDEX.replace('.html', '.md')}) · "
              f"[Glossary]({GLOSSARY.replace('.html', '.md')})", ""]
        if self.summary:
            md += [f"## {KINDS[self.kind]}", ""] + [f"- {esc(s)}" for s in self.summary] + [""]
        for s in self.ordered():
            md += [f"## {esc(s.title)}", ""]
            md += [esc(p) + "\n" for p in s.paragraphs]
            md += [f"- {esc(b)}" for b in s.bullets] + ([""] if s.bullets else [])
            for t in s.tables:
                md.append(to_markdown(t))
            for f in s.figures:
                md += [f"![{f.png.stem}]({f.png.name})", "",
                       f"*{esc(f.caption)}* ([PDF]({f.png.with_suffix('.pdf').name}))", ""]
        if self.links:
            md += ["## Files", "", " · ".join(f"[{esc(lab)}]({_as_markdown(href)})"
                                              for lab, href in self.links), ""]
        if self.provenance:
            md += ["## Provenance", "", "| Item | Value |", "|:---|:---|"]
            md += [md_row([k, v]) for k, v in self.provenance] + [""]
        return "\n".join(md)

    # ----------------------------------------------------------------- HTML
    def html(self) -> str:
        """A self-contained page: the figures are embedded, the files linked."""
        esc = html.escape
        first = self.summary[0] if self.summary else self.intro
        out = ["<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
               "<meta name='generator' content='idto-study'>",
               f"<meta name='idto-kind' content='{self.kind}'>",
               f"<meta name='description' content='{esc(first)}'>",
               f"<title>{esc(self.title)}</title><style>{CSS}</style></head><body>",
               f"<h1>{esc(self.title)}</h1><p class='meta'>{esc(self.intro)}</p>",
               f"<nav class='links'><a href='{INDEX}'>All reports</a> "
               f"<a href='{GLOSSARY}'>Glossary</a> <a href='report.md'>This page as "
               "Markdown</a>" + ("".join(f" <a href='#{anchor(s.title)}'>{esc(s.title)}</a>"
                                        for s in self.ordered())) + "</nav>"]
        if self.summary:
            out.append(f"<h2 id='summary'>{KINDS[self.kind]}</h2><ul class='summary'>"
                       + "".join(f"<li>{esc(s)}</li>" for s in self.summary) + "</ul>")
        for s in self.ordered():
            out.append(f"<h2 id='{anchor(s.title)}'>{esc(s.title)}</h2>")
            out += [f"<p>{esc(p)}</p>" for p in s.paragraphs]
            if s.bullets:
                out.append("<ul>" + "".join(f"<li>{esc(b)}</li>" for b in s.bullets) + "</ul>")
            for t in s.tables:
                caption = t.caption
                t = TextTable(t.title, t.header, t.rows, t.groups, "", t.latex_first,
                              t.short_header)
                out.append(to_html(t) + (f"<p class='caption'>{esc(caption)}</p>"
                                         if caption else ""))
            for f in s.figures:
                data = base64.b64encode(f.png.read_bytes()).decode("ascii")
                pdf = f.png.with_suffix(".pdf").name
                out.append(f"<figure><img alt='{esc(f.png.stem)}' "
                           f"src='data:image/png;base64,{data}'><figcaption>{esc(f.caption)} "
                           f"(<a href='{esc(f.png.name)}'>PNG</a>, <a href='{esc(pdf)}'>PDF"
                           "</a>)</figcaption></figure>")
        if self.links:
            out.append("<h2 id='files'>Files</h2><p class='meta'>" + " · ".join(
                f"<a href='{esc(href)}'>{esc(lab)}</a>" for lab, href in self.links) + "</p>")
        if self.provenance:
            out.append("<h2 id='provenance'>Provenance</h2><table class='env'>" + "".join(
                f"<tr><th>{esc(k)}</th><td>{esc(str(v))}</td></tr>"
                for k, v in self.provenance) + "</table>")
        out.append("</body></html>")
        return "\n".join(out)

    def write(self, folder: Path) -> tuple[Path, Path]:
        """Write ``report.md`` and ``index.html`` into ``folder``."""
        md, page = folder / "report.md", folder / "index.html"
        md.write_text(self.markdown(), encoding="utf-8")
        page.write_text(self.html(), encoding="utf-8")
        return md, page


def _as_markdown(href: str) -> str:
    """Another report's page is read as its Markdown from a Markdown page."""
    return href.removesuffix("index.html") + "report.md" if href.endswith("/index.html") else href


def anchor(title: str) -> str:
    """The HTML id of a section or glossary term: its lower-case letters and digits."""
    return "".join(ch if ch.isalnum() else "-" for ch in title.lower()).strip("-")
