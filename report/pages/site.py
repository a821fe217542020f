"""The pages every report links: the index of all reports and the glossary, written in
the folder that holds the report folders (``report/reference/`` for the committed ones).

Each metric is defined once, here; the pages link the glossary instead of restating it.
Both pages are rewritten after each report is built, so the index lists what is there.
A folder's existing index or glossary is replaced only when this project wrote it, and the
index lists report pages only (those that name their kind).
"""
from __future__ import annotations

import html
import re
from pathlib import Path

from idto_study.report.text.page import SITE_CSS, anchor
from idto_study.report.text.writers import md_cell

__all__ = ["GLOSSARY", "MARK_MD", "write_site"]

#: Term -> definition (docs/formulation.md is the definitive source of each).
GLOSSARY: dict[str, str] = {
    "success": "A run succeeds when its returned design is feasible: every constraint "
               "within 1e-3 at the problem's nodes and the design within its bounds. "
               "Success rate = successful runs / all runs, with a Wilson 95 % interval.",
    "t_calc": "Wall-clock time of one planning call, from scenario and initial guess to a "
              "returned design, everything included (program construction too), in s. "
              "Its mean μ and CV are over successful runs.",
    "nFval": "Evaluations of the trajectory model. With exact gradients a value-and-"
             "gradient evaluation counts once; with finite differences each perturbed "
             "evaluation counts. Mean μ and CV over successful runs.",
    "CV": "Coefficient of variation σ / μ (σ with ddof = 1) over successful runs: "
          "nFval CV 0 means every run used the same number of evaluations.",
    "t_f": "The planned flight's duration, in s (a design variable); its mean over "
           "successful runs.",
    "suitability": "The percentage of successful runs whose planning time is shorter than "
                   "the flight it plans (t_calc < t_f): a plan that could be used in flight. "
                   "It depends on the machine (ours against the paper's 2015 laptop).",
    "F*": "The reference optimum of a problem: the lowest objective of any design known to "
          "be feasible at its nodes and between them (on 2000 points), found by a documented "
          "multistart on the padded problem and certified locally; best known, not proven "
          "global (study/data/optima.json). A run feasible at the nodes only can lie below it.",
    "dense-feasible": "A design whose path is feasible on 2000 equally spaced points, not "
                      "only at the problem's nodes (between two nodes a path can cut into a "
                      "sphere or dip below a thrust limit): strict at 1e-3, engineering at "
                      "1e-2. Every run records it (its dense judge).",
    "padding": "Each sampled constraint raised by what a curve can do between two nodes, "
               "max(0, -(c_n+1 - 2 c_n + c_n-1)) / 8, so that a design feasible at the "
               "nodes holds between them (padding = \"spacing\"; the planners and the "
               "reference optima use it, the paper presets do not).",
    "gap": "(F - F*) / |F*| of a run's returned design, in %; 0 % is the reference "
           "optimum, and a negative gap beat it.",
    "within 1 %": "Feasible and gap ≤ 1 %, as a share of all runs (Wilson 95 % interval): "
                  "the headline measure of quality.",
    "time to 1 %": "The first time a run's anytime trace (best feasible objective so far) "
                   "is within 1 % of F*; ∞ for a run that never gets there.",
    "interval": "Every [low, high] of a table is a 95 % interval: Wilson for rates, BCa "
                "bootstrap for means and medians, the distribution-free order-statistic "
                "interval for a median time to 1 %. Not printed for fewer than 10 runs. A "
                "verdict's difference to the paper has a 90 % interval (two one-sided tests).",
    "rank": "One more than the number of configurations whose 95 % interval lies wholly "
            "on the better side of this one's: configurations that no interval separates "
            "share a rank (marked \"=\"), so a rank is a claim the data can back.",
    "verdict": "A claim's judgement against the paper's figure, with a margin fixed before "
               "the runs (report/data/margins.toml): reproduced when the 90 % interval of "
               "ours minus the paper's lies inside it, from 10 runs a side or more; "
               "inconclusive when the interval is too wide to tell (or fewer than 10 runs); "
               "direction only: an ordering that holds at another size; not reproduced: "
               "wholly outside the margin; reversed: an ordering on the other side; not "
               "testable: too few runs; not comparable: a time claim from runs of more than "
               "one batch (docs/results.md, \"Verdicts\").",
    "fitted": "A claim the paper presets were chosen by (the fingerprint's terms: IP's "
              "figures): calibration, not evidence, counted apart.",
    "stable": "A verdict that is the same on the held-out starts (another LHS seed); the "
              "headline counts are of stable, independent claims.",
    "cause": "A named reason a claim is not reproduced, with a test that judges it again "
             "with its correction applied: explained when that makes it reproduced or "
             "inconclusive (report/stats/causes.py).",
    "distance": "Fingerprint distance to the paper's IP: sqrt(mean z²) over the terms with "
                "runs; z = ln(ours / paper) for t_f, nFval and the replanning ratios, "
                "Cohen's h for success rates.",
}

#: The first line of the site's Markdown pages: what marks them as written here.
MARK_MD = "<!-- written by idto-study: report.site -->"


def _ours(path: Path) -> bool:
    """Absent, or written by this project (an HTML page's generator meta, a Markdown
    page's first line)."""
    if not path.exists():
        return True
    text = path.read_text(encoding="utf-8", errors="replace")
    return text.startswith(MARK_MD) if path.suffix == ".md" else "content='idto-study'" in text


def _meta(page: Path, name: str) -> str:
    text = page.read_text(encoding="utf-8", errors="replace")
    m = (re.search(r"<title>(.*?)</title>", text, re.S) if name == "title" else
         re.search(r"<meta name='description' content='(.*?)'>", text, re.S))
    return html.unescape(m.group(1)).strip() if m else ""


def write_site(root: str | Path) -> list[Path]:
    """Write ``index.{html,md}`` (one row per report folder under ``root``) and
    ``glossary.{html,md}`` into ``root``; returns the files written (none when ``root``
    already has an index this project did not write)."""
    root = Path(root)
    names = ("index.html", "index.md", "glossary.html", "glossary.md")
    if not all(_ours(root / n) for n in names):
        return []
    esc = html.escape
    # report pages only (they carry their kind), not another site's index
    pages = sorted(p for p in root.glob("*/index.html")
                   if "<meta name='idto-kind'" in p.read_text(encoding="utf-8",
                                                              errors="replace"))
    rows = [(p.parent.name, _meta(p, "title"), _meta(p, "description")) for p in pages]
    head = ("<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            "<meta name='generator' content='idto-study'>")
    index = [head, f"<title>IDTO study reports</title><style>{SITE_CSS}</style></head><body>",
             "<h1>IDTO study reports</h1><p>Each report opens with its verdict or findings. "
             "Terms: <a href='glossary.html'>glossary</a>.</p><table><tr><th>Report</th>"
             "<th>What it opens with</th></tr>"]
    index += [f"<tr><td><a href='{esc(name)}/index.html'>{esc(name)}</a></td>"
              f"<td>{esc(desc or title)}</td></tr>" for name, title, desc in rows]
    index.append("</table></body></html>")
    md = [MARK_MD, "# IDTO study reports", "", "Each report opens with its verdict or findings. Terms: "
          "[glossary](glossary.md).", "", "| Report | What it opens with |", "|:---|:---|"]
    md += [f"| [{md_cell(name)}]({name}/report.md) | {md_cell(desc or title)} |"
           for name, title, desc in rows]
    gloss = [head, f"<title>Glossary</title><style>{SITE_CSS}</style></head><body>",
             "<h1>Glossary</h1><p><a href='index.html'>All reports</a></p><dl>"]
    gloss += [f"<dt id='{esc(anchor(t))}'>{esc(t)}</dt><dd>{esc(d)}</dd>"
              for t, d in GLOSSARY.items()]
    gloss.append("</dl></body></html>")
    gloss_md = [MARK_MD, "# Glossary", "", "[All reports](index.md)", ""]
    gloss_md += [f"- **{t}**: {d}" for t, d in GLOSSARY.items()]
    files = {"index.html": "\n".join(index), "index.md": "\n".join(md) + "\n",
             "glossary.html": "\n".join(gloss), "glossary.md": "\n".join(gloss_md) + "\n"}
    for name, text in files.items():
        (root / name).write_text(text, encoding="utf-8")
    return [root / n for n in files]
