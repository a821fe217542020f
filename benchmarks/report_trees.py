"""Compare two trees of reports built from the same stores (by two versions of the code):
which files differ once what must differ is set aside, and how.

A refactor that claims "results unchanged" rebuilds every report with the old code and
with the new and runs this: the provenance section (commit, date, machine), a PDF's
creation date and the figures embedded in a page (compared as their PNG files) are set
aside; every other difference is listed, the text ones as the distinct lines that
changed, each with the number of files it changed in. Usage::

    python benchmarks/report_trees.py OLD_TREE NEW_TREE [--most 30] [--seconds 300]

Exit 0 when the trees agree, 1 when they differ (the listing says how). Reads only.
"""
from __future__ import annotations

import argparse
import difflib
import filecmp
import re
import signal
import sys
from collections import Counter
from pathlib import Path

_PROVENANCE_MD = re.compile(r"## Provenance\n.*?(?=\n## |\Z)", re.S)
_PROVENANCE_HTML = re.compile(r"<h2 id='provenance'>Provenance</h2><table class='env'>.*?</table>", re.S)
_EMBEDDED = re.compile(r"data:image/png;base64,[A-Za-z0-9+/=]+")
_PDF_DATE = re.compile(rb"/CreationDate \(D:\d+Z\)")
_TEXT = (".md", ".html", ".tex", ".csv", ".json")


def comparable_text(text: str) -> str:
    """A page's text without what a rebuild must change (provenance, embedded images)."""
    text = _PROVENANCE_MD.sub("## Provenance\n", text)
    text = _PROVENANCE_HTML.sub("PROVENANCE", text)
    return _EMBEDDED.sub("IMAGE", text)


def same_file(a: Path, b: Path) -> bool:
    """Whether two report files agree once the rebuild-only parts are set aside."""
    if a.suffix in _TEXT:
        return comparable_text(a.read_text(errors="replace")) == comparable_text(
            b.read_text(errors="replace"))
    if a.suffix == ".pdf":
        return _PDF_DATE.sub(b"", a.read_bytes()) == _PDF_DATE.sub(b"", b.read_bytes())
    return filecmp.cmp(a, b, shallow=False)


def line_changes(a: Path, b: Path) -> list[tuple[str, str]]:
    """The (old, new) line pairs that differ between two text files, in order."""
    old = comparable_text(a.read_text(errors="replace")).splitlines()
    new = comparable_text(b.read_text(errors="replace")).splitlines()
    pairs = []
    for op, i1, i2, j1, j2 in difflib.SequenceMatcher(None, old, new, autojunk=False).get_opcodes():
        if op != "equal":
            pairs += [(o, n) for o, n in zip(old[i1:i2] + [""] * (j2 - j1 - (i2 - i1)),
                                             new[j1:j2] + [""] * (i2 - i1 - (j2 - j1)))]
    return pairs


def compare(old: Path, new: Path) -> tuple[list[str], list[str], Counter]:
    """Files only in one tree, files that differ, and the changed line pairs (text files)
    counted by the number of files each changed in."""
    a = {p.relative_to(old) for p in old.rglob("*") if p.is_file()}
    b = {p.relative_to(new) for p in new.rglob("*") if p.is_file()}
    only = [f"only in {'old' if p in a else 'new'}: {p}" for p in sorted(a ^ b)]
    differ, lines = [], Counter()
    for p in sorted(a & b):
        if not same_file(old / p, new / p):
            differ.append(str(p))
            if p.suffix in _TEXT:
                lines.update(set(line_changes(old / p, new / p)))
    return only, differ, lines


def _clip(text: str, width: int = 150) -> str:
    return text if len(text) <= width else text[:width - 1] + "…"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("old", type=Path)
    ap.add_argument("new", type=Path)
    ap.add_argument("--most", type=int, default=30, help="changed lines to list at most")
    ap.add_argument("--seconds", type=int, default=300, help="hard time limit")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGALRM, lambda *_: sys.exit("report_trees: time limit reached"))
    signal.alarm(args.seconds)
    only, differ, lines = compare(args.old, args.new)
    print(f"{len(differ)} files differ, {len(only)} in one tree only")
    for line in only:
        print(" ", line)
    kinds = Counter(Path(p).suffix for p in differ)
    print("differing files by kind:", dict(sorted(kinds.items())))
    for p in differ:
        if Path(p).suffix not in _TEXT:
            print("  binary:", p)
    print(f"{len(lines)} distinct changed lines; the {min(args.most, len(lines))} in most files:")
    for (o, n), k in lines.most_common(args.most):
        print(f"  [{k} files]\n    - {_clip(o)}\n    + {_clip(n)}")
    return 0 if not (only or differ) else 1


if __name__ == "__main__":
    sys.exit(main())
