"""Every figure the docs quote that the tool has computed is checked against its data.

Three kinds of figures, three sources:

- the reference optima (the tables of docs/results.md and docs/formulation.md, and any
  "F* = ... g" in README.md or docs/) against ``study/data/optima.json``, to the digits printed;
- the benchmark figures (medians, ratios, intervals) against the committed
  ``benchmarks/*-result.json``: each quoted passage is written below as a template whose
  fields name the value in its result file, so a re-run benchmark or an edited sentence
  that no longer agree fail here, with the sentence as it should read;
- the verdict counts: generated from the committed verdict.csv files and checked in
  tests/test_readme.py (README.md and docs/results.md alike).

And the install hints: every extra a message or a doc names is one of pyproject's, in
the one form the docs use (``pip install -e ".[dask]"``: the package is not on an index).
"""
from __future__ import annotations

import json
import math
import re
import string
import tomllib
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parent.parent
DOCS = ("README.md", *(f"docs/{p.name}" for p in sorted((REPO / "docs").glob("*.md"))))


def flat(doc: str) -> str:
    """A doc's text with every run of whitespace one space (quotes may wrap lines)."""
    return " ".join((REPO / doc).read_text(encoding="utf-8").split())


# ------------------------------------------------------------------ reference optima
def optima() -> dict[tuple[str, str], dict[str, Any]]:
    """The packaged optima at the default node count, by (scenario, objective)."""
    doc = json.loads((REPO / "study" / "data" / "optima.json").read_text(encoding="utf-8"))
    return {(o["scenario"], o["objective_name"]): o for o in doc["optima"] if o["n_nodes"] == 400}


def as_printed(value: float, printed: str) -> str:
    """``value`` rounded to the decimals of ``printed`` (a Unicode minus read as '-')."""
    decimals = len(printed.partition(".")[2])
    return f"{value:.{decimals}f}"


def significant(printed: str) -> int:
    return len(printed.lstrip("-−").replace(".", "").lstrip("0"))


#: A row of an optima table: | Exp N | F* (t_f s) | F* (t_f s) |, Eq. 2 then fuel.
OPTIMA_ROW = re.compile(r"^\| Exp (\d)(?: \(and Exp 4\))? \| ([-−\d.]+) \(([\d.]+) s\) \| "
                        r"([-−\d.]+) \(([\d.]+) s\) \|$", re.M)


@pytest.mark.parametrize("doc", ["docs/results.md", "docs/formulation.md"])
def test_the_optima_tables_print_the_optima_file(doc):
    text = (REPO / doc).read_text(encoding="utf-8")
    rows = OPTIMA_ROW.findall(text)
    assert [r[0] for r in rows] == ["1", "2", "3"], f"{doc}: no optima table found"
    header = text[:text.index(rows[0][1])].splitlines()[-3]
    assert re.search(r"(Eq\. 2|`paper`).*fuel", header), (doc, header)  # the column order
    ref = optima()
    for exp, *cells in rows:
        for objective, f, t_f in (("paper", *cells[:2]), ("fuel", *cells[2:])):
            o = ref[(f"exp{exp}", objective)]
            # enough digits to tell a re-found optimum from the last (the stale Eq. 2 ones
            # differed at the 3rd, the fuel ones at the 6th)
            assert significant(f) >= 5 and significant(t_f) >= 3, (doc, exp, f, t_f)
            assert as_printed(o["objective"], f) == f.replace("−", "-"), (
                f"{doc}, Exp {exp} {objective}: prints {f}, study/data/optima.json holds "
                f"{as_printed(o['objective'], f)}")
            assert as_printed(o["design"][6], t_f) == t_f, (doc, exp, objective, "t_f", t_f)


def test_every_fuel_optimum_quoted_in_grams_is_one_of_the_optima_file():
    """"F* = 8.18 g" anywhere in README.md or docs/ is a fuel optimum, to its digits."""
    grams = [1e3 * o["objective"] for (_, obj), o in optima().items() if obj == "fuel"]
    quoted = [(doc, g) for doc in DOCS for g in re.findall(r"F\\?\* = (\d+\.\d+) g", flat(doc))]
    assert quoted
    for doc, g in quoted:
        assert any(as_printed(v, g) == g for v in grams), (doc, g, grams)


# ------------------------------------------------------------------ quoted figures
def sources() -> dict[str, Any]:
    """The data the docs quote, by the name a template's path starts with.

    ``optima|exp1|paper|objective``: ``study/data/optima.json``; each benchmarks/NAME-result.json
    as NAME (``model``, ``workers``, ...), and its lists of rows by what names a row:
    ``rt|PLANNER@GROUP`` (realtime's table), ``rr|CONFIGURATION@GROUP`` (its rows, the
    held-out ones as group ``held-out``), ``agg|PRESET@OBJECTIVE`` (aggregation's cases),
    ``sol|PRESET@OBJECTIVE`` (solvers), ``tr|OBJECTIVE`` (traces), ``pce|NAME`` (model's
    counted evaluations), ``ex`` and ``ex10`` (the executors, whole study and 10 starts),
    ``dl|OBJECTIVE@GROUP@DEADLINE`` (deadlines' rows; ``none``, ``2``, ...), floor's
    ``kernel|EXP|evaluate/value, 8`` (its ``kernel_us`` items, the colon a slash);
    under ``derived`` the few figures a doc computes from a result file.
    """
    bench = REPO / "benchmarks"
    out: dict[str, Any] = {p.name.removesuffix("-result.json"): json.loads(p.read_text())
                           for p in sorted(bench.glob("*-result.json"))}
    out["ex"] = out.pop("executors")
    out["ex10"] = json.loads((bench / "executors-result-10starts.json").read_text())
    rt = out["realtime"]
    out["rt"] = {f"{r['planner']}@{r['group']}": r for r in rt["table"]}
    out["rr"] = {f"{r['configuration']}@{r['group']}": r for r in rt["rows"] + rt["held_out"]["rows"]}
    rt["derived"] = {"layouts": len(rt["held_out"]["layouts"])}
    fl = out["floor"]  # its cost items read "evaluate: value, 8": no colon in a template field
    fl["kernel"] = {e: {k.replace(": ", "/"): v for k, v in d.items()} for e, d in fl["kernel_us"].items()}
    out["dl"] = {f"{r['objective']}@{r['group']}@{_deadline(r['deadline_ms'])}": r
                 for r in out["deadlines"]["rows"]}
    out["agg"] = {f"{c['preset']}@{c['objective']}": c for c in out["aggregation"]["cases"]}
    out["sol"] = {f"{r['preset']}@{r['objective']}": r for r in out["solvers"]}
    out["tr"] = {r["objective"]: r for r in out["traces"]}
    out["pce"] = out["model"]["per_counted_evaluation"]
    for d in (out["ex"], out["ex10"]):
        # the runs' own time: total x workers less every run's overhead (docs/batch.md)
        own = {ex: m["total_s"] * d["workers"] - m["overhead_ms_per_run"] * d["runs_per_executor"] / 1e3
               for ex, m in d["median"].items()}
        d["derived"] = dict(own_s=own, own_ratio=own["dask"] / own["process"],
                            overhead_ratio=d["median"]["dask"]["overhead_ms_per_run"]
                            / d["median"]["process"]["overhead_ms_per_run"])
    m = out["model"]["median_us"]
    out["model"]["derived"]["padded_over_unpadded"] = m["value+gradient, padded"] / m["value+gradient"]
    ref = optima()
    dense = [o["certification"]["dense_max_violation"] for o in ref.values()]
    out["optima"] = {"dense_min": min(dense), "dense_max": max(dense)}
    for (scenario, objective), o in ref.items():
        out["optima"].setdefault(scenario, {})[objective] = o
    return out


def _deadline(ms: float | None) -> str:
    return "none" if ms is None else format(ms, "g")


#: docs/results.md's real-time planner section (issue 41) as a template: every paragraph
#: and table row with a figure must read as its result files give it.
REALTIME_SECTION = (REPO / "tests" / "data" / "results_realtime.md.tmpl").read_text(encoding="utf-8")


class Figures(string.Formatter):
    """``{model|median_us|value:.0f}``: a value found by its ``|``-separated path in
    :func:`sources` (a number indexes a list). Conversions: ``!p`` x100 (a fraction as
    %, m as cm), ``!m`` /1000 (us as ms, ms as s), ``!k`` x1000. Exponents print as the
    docs write them (``9.4e-8``, not ``9.4e-08``).
    """

    def __init__(self, data: dict[str, Any]) -> None:
        self.data = data

    def get_field(self, field_name: str, args: Any, kwargs: Any) -> tuple[Any, str]:
        value: Any = self.data
        for seg in field_name.split("|"):
            value = value[int(seg)] if isinstance(value, list) else value[seg]
        return value, field_name

    def convert_field(self, value: Any, conversion: str | None) -> Any:
        scale = {"p": 100.0, "m": 1e-3, "k": 1e3}
        return value * scale[conversion] if conversion in scale else super().convert_field(value, conversion)

    def format_field(self, value: Any, format_spec: str) -> str:
        return re.sub(r"e\+?(-?)0*(\d)", r"e\1\2", format(value, format_spec))


def _agg_row(label: str, case: str) -> str:
    """A row of docs/results.md's per-node aggregation table from ``agg|PRESET@OBJECTIVE``."""
    c = f"agg|{case}"
    return (f"| {label} | {{{c}|max|t_calc_median_s:.3g}} ({{{c}|max|t_calc_p95_s:.3g}}) | "
            f"{{{c}|nodes|t_calc_median_s:.3g}} ({{{c}|nodes|t_calc_p95_s:.3g}}) | "
            f"{{{c}|nodes_over_max|median_ratio:.1f}} [{{{c}|nodes_over_max|geometric_mean_ratio:.1f}}, "
            f"{{{c}|nodes_over_max|ci|0:.1f}}-{{{c}|nodes_over_max|ci|1:.1f}}] | "
            f"{{{c}|max|within_1pct_pct:.0f}} % / {{{c}|nodes|within_1pct_pct:.0f}} % | "
            f"{{{c}|max|nfval_median:.0f}} / {{{c}|nodes|nfval_median:.0f}} | "
            f"{{{c}|max|ms_per_evaluation_median:.2f}} / {{{c}|nodes|ms_per_evaluation_median:.2f}} |")


def _ex_row(label: str, d: str, ex: str, spread: bool) -> str:
    """A row of docs/batch.md's executor table from ``ex`` or ``ex10``."""
    m = f"{d}|median|{ex}"
    rng = f" ({{{m}|total_s_range|0:.1f}}-{{{m}|total_s_range|1:.1f}})" if spread else ""
    own = ":,.1f" if d == "ex" else ":.1f"
    return (f"| {label} | {{{m}|total_s:.1f}} s{rng} | {{{m}|overhead_ms_per_run:.1f}} ms | "
            f"{{{d}|derived|own_s|{ex}{own}}} s |")


def _paired(clock: str, suffix: str = "") -> str:
    """A second worker's ratio of ``clock`` (t_calc or t_cpu) with its interval."""
    w = f"workers|{clock}_two_over_one"
    return f"{{{w}|ratio:.2f}}{suffix} [{{{w}|ci|0:.2f}}, {{{w}|ci|1:.2f}}]"


#: (doc, the passage as it must read): every benchmark figure a doc quotes.
QUOTES: list[tuple[str, str]] = [
    *(("docs/results.md", " ".join(line.split()))
      for block in REALTIME_SECTION.split("\n\n")
      for line in (block.splitlines() if block.startswith("|") else [block]) if "{" in line),
    # docs/batch.md: Dask against the process pool
    ("docs/batch.md", "the whole paper-fuel study ({ex|runs_per_executor:,} runs, `--starts {ex|starts} "
     "--repeat {ex|repeat}`"),
    ("docs/batch.md", "its first {ex10|starts} starts ({ex10|runs_per_executor} runs, {ex10|repeat} rounds"),
    ("docs/batch.md", _ex_row("process pool, whole study", "ex", "process", False) + " - |"),
    ("docs/batch.md", _ex_row("Dask LocalCluster, whole study", "ex", "dask", False)),
    ("docs/batch.md", "| ratio Dask / pool, whole study | **{ex|total_ratio_dask_over_pool:.3f}** | "
     "{ex|derived|overhead_ratio:.2f} | {ex|derived|own_ratio:.3f} | |"),
    ("docs/batch.md", _ex_row("process pool, 10 starts (median of 2)", "ex10", "process", True) + " - |"),
    ("docs/batch.md", _ex_row("Dask LocalCluster, 10 starts (median of 2)", "ex10", "dask", True)),
    ("docs/batch.md", "| ratio Dask / pool, 10 starts | **{ex10|total_ratio_dask_over_pool:.3f}** "
     "({ex10|total_ratio_range|0:.3f}-{ex10|total_ratio_range|1:.3f}) | "
     "{ex10|derived|overhead_ratio:.2f} | {ex10|derived|own_ratio:.2f} | |"),
    # docs/choices.md
    ("docs/choices.md", "at a median {stop_test|nfval_ratio_median!p:.0f} % of Ipopt's nFval "
     "({stop_test|nfval_median_ours:g} against {stop_test|nfval_median_ipopt:g}), first on "
     "{stop_test|ours_stops_first_pct:.0f} % of the starts, with a median gap of "
     "{stop_test|gap_median_ours_pct:.0f} % against Ipopt's {stop_test|gap_median_ipopt_pct:.0f} %"),
    ("docs/choices.md", "{agg|fast-ip@fuel|before_over_now|median_ratio:.1f} times faster in median t_calc"),
    ("docs/choices.md", "a padded value + gradient costs about {model|derived|padded_over_unpadded:.1f}x an "
     "unpadded one (`benchmarks/model-result.json`)"),
    ("docs/choices.md", "twice the model's {model|median_us|value+gradient!m:.2f} ms"),
    ("docs/choices.md", "(`benchmarks/workers-result.json`, {workers|t_calc_two_over_one|runs} paired runs) "
     f"t_calc is {_paired('t_calc')} times and t_cpu {_paired('t_cpu')} times"),
    # docs/results.md: the reference optima, in words
    ("docs/results.md", "-> {optima|exp1|paper|objective:.2f} (Exp 1) and -693.47 -> "
     "{optima|exp2|paper|objective:.2f} (Exp 2-3)"),
    ("docs/results.md", "reaches designs "
     "{optima|exp1|paper|certification|refuted_by|relative_improvement:.0e} "
     "(Exp 1) and {optima|exp2|paper|certification|refuted_by|relative_improvement:.1e} (Exp 2-3) lower"),
    ("docs/results.md", "(largest dense violation {optima|dense_min!k:.2f}-{optima|dense_max!k:.2f}e-3)"),
    # docs/results.md: per-node aggregation
    ("docs/results.md", "(`benchmarks/aggregation.py`, Exp 3, Ipopt, {aggregation|starts} starts, both forms "
     "in the same run, `benchmarks/aggregation-result.json`)"),
    ("docs/results.md", _agg_row("paper-ip, Eq. 2", "paper-ip@paper")),
    ("docs/results.md", _agg_row("paper-ip, fuel", "paper-ip@fuel")),
    ("docs/results.md", _agg_row("fast-ip, fuel", "fast-ip@fuel")),
    ("docs/results.md", _agg_row("converged-ip, fuel", "converged-ip@fuel")),
    ("docs/results.md", "takes {agg|paper-ip@paper|nodes_over_max|median_ratio:.1f} times the median "
     "t_calc of the max form (geometric mean of the paired ratios "
     "{agg|paper-ip@paper|nodes_over_max|geometric_mean_ratio:.1f}, 95 % CI "
     "{agg|paper-ip@paper|nodes_over_max|ci|0:.1f}-{agg|paper-ip@paper|nodes_over_max|ci|1:.1f}); "
     "with converged-ip on fuel {agg|converged-ip@fuel|nodes_over_max|median_ratio:.1f} times "
     "({agg|converged-ip@fuel|nodes_over_max|geometric_mean_ratio:.1f}, CI "
     "{agg|converged-ip@fuel|nodes_over_max|ci|0:.1f}-{agg|converged-ip@fuel|nodes_over_max|ci|1:.0f})"),
    ("docs/results.md", "paper-ip per node takes {agg|paper-ip@fuel|nodes_over_max|median_ratio:.0f} "
     "times the max form's median (fast-ip: {agg|fast-ip@fuel|nodes_over_max|median_ratio:.0f} times)"),
    # docs/results.md: the autopilot
    ("docs/results.md", "the goal miss is {autopilot|targets|1 m/s steady|miss_median:.3f} m in a 1 m/s "
     "steady wind (target < 1 m), at most {autopilot|targets|3 m/s + 1 m/s gusts|miss_max:.2f} m over "
     "{autopilot|targets|3 m/s + 1 m/s gusts|seeds} gust seeds in 3 m/s plus 1 m/s gusts (target < 2 m); "
     "{autopilot|departures|departed} departures in {autopilot|departures|flights:,} nominal flights from "
     "the mission generator (one-sided 95 % bound {autopilot|departures|upper_95!k:.0f} per 1,000)"),
    ("docs/results.md", "agrees with the Drake diagram to {autopilot|agreement_m|calm|max:.1e} m along calm "
     "flights with replans (test: 1e-4 m) and to a median {autopilot|agreement_m|gusts|median:.1e} m in "
     "the same gusts"),
    ("docs/results.md", "the paths parted by {autopilot|agreement_m|gusts|max!p:.1f} cm. It costs "
     "{autopilot|simulation_ms_per_flight|fast_no_replan|median:.1f} ms per flight (p95 "
     "{autopilot|simulation_ms_per_flight|fast_no_replan|p95:.1f}; "
     "{autopilot|simulation_ms_per_flight|fast|median:.1f} ms with replans, the planning left out) "
     "against the Drake diagram's {autopilot|simulation_ms_per_flight|drake|median!m:.2f} s: "
     "{autopilot|drake_over_fast|median:.0f}x"),
    # docs/results.md: the performance figures (the rows of the committed result files)
    ("docs/results.md", "(`benchmarks/model-result.json`) | value {model|median_us|value:.0f} us, value + "
     "gradient {model|median_us|value+gradient:.0f} us ({model|derived|ratio value+gradient / value:.1f}x), "
     "padded value + gradient {model|median_us|value+gradient, padded:.0f} us "
     "({model|derived|padded_over_unpadded:.2f}x the unpadded;"),
    ("docs/results.md", "50-node value + gradient {model|median_us|value+gradient, 50 nodes:.0f} us, batch "
     "of 70 values {model|median_us|batch of 70 (values)!m:.1f} ms; Drake callbacks "
     "{model|derived|callback overhead per call, values [us]:.0f} us (float) and "
     "{model|derived|callback overhead per call, AutoDiff [us]:.0f} us (AutoDiff) a call on top"),
    ("docs/results.md", "realtime's padded polish "
     "{pce|realtime polish (SLSQP, padded), fuel|over_bare_value+gradient:.2f}x and its 50-node stage "
     "{pce|realtime middle stage (SLSQP, 50 nodes), fuel|over_bare_value+gradient:.2f}x"),
    ("docs/results.md", "converged-ip (Ipopt through Drake, padded) "
     "{pce|converged-ip (Ipopt, padded), fuel|over_bare_value+gradient:.2f}x, "
     "{pce|converged-ip (Ipopt, padded), fuel|median_us:.0f} us"),
    ("docs/results.md", "paper-ip (forward differences: each counted evaluation is a value) "
     "{pce|paper-ip (Ipopt), fuel|over_bare_value+gradient:.1f}x fuel, "
     "{pce|paper-ip (Ipopt), Eq. 2|over_bare_value+gradient:.1f}x Eq. 2"),
    ("docs/results.md", "wall time of the slice {workers|wall_speedup_two_workers:.2f}x shorter "
     "({workers|rounds|0|runs} runs a pass, start-up included;"),
    ("docs/results.md", f"each run's t_calc {_paired('t_calc', 'x')} and thread CPU time "
     f"{_paired('t_cpu', 'x')}; designs identical"),
    ("docs/results.md", "| Exp 3, fuel, 20 starts (`benchmarks/solvers.py`): paper-ip / paper-hybrid | "
     "{sol|paper-ip@fuel|t_calc_median_ms:.0f} ms / {sol|paper-hybrid@fuel|t_calc_median_ms:.0f} ms median "
     "t_calc; gap median {sol|paper-ip@fuel|gap_median_pct:.3f} % / "
     "{sol|paper-hybrid@fuel|gap_median_pct:.4f} "
     "%; within 1 %: {sol|paper-ip@fuel|within_1pct_pct:.0f} % / "
     "{sol|paper-hybrid@fuel|within_1pct_pct:.0f} % |"),
    ("docs/results.md", "| same, fast-ip / fast-hybrid (absolute tolerances, adaptive barrier) | "
     "{sol|fast-ip@fuel|t_calc_median_ms:.0f} ms / {sol|fast-hybrid@fuel|t_calc_median_ms:.0f} ms; gap "
     "median "
     "{sol|fast-ip@fuel|gap_median_pct:.2f} % / {sol|fast-hybrid@fuel|gap_median_pct:.2f} %; within 1 %: "
     "{sol|fast-ip@fuel|within_1pct_pct:.0f} % / {sol|fast-hybrid@fuel|within_1pct_pct:.0f} % |"),
    ("docs/results.md", "| same, converged-ip / converged-hybrid | "
     "{sol|converged-ip@fuel|t_calc_median_ms:.0f} "
     "ms / {sol|converged-hybrid@fuel|t_calc_median_ms:.0f} ms; gap median "
     "{sol|converged-ip@fuel|gap_median_pct:.4f} %; within 1 %: "
     "{sol|converged-ip@fuel|within_1pct_pct:.0f} % "
     "/ {sol|converged-hybrid@fuel|within_1pct_pct:.0f} % |"),
    ("docs/results.md", "| Exp 3, Eq. 2 as printed, 20 starts: paper-ip / paper-hybrid | "
     "{sol|paper-ip@paper|t_calc_median_ms!m:.2f} s / {sol|paper-hybrid@paper|t_calc_median_ms!m:.2f} s; "
     "gap median {sol|paper-ip@paper|gap_median_pct:.2f} % / {sol|paper-hybrid@paper|gap_median_pct:.2f} %; "
     "within 1 %: {sol|paper-ip@paper|within_1pct_pct:.0f} % / "
     "{sol|paper-hybrid@paper|within_1pct_pct:.0f} % |"),
    ("docs/results.md", "(`benchmarks/traces.py`, paper-hybrid, Exp 3, {tr|fuel|starts} starts x "
     "{tr|fuel|repeat}) | traced / untraced t_calc, median per-start ratio {tr|fuel|ratio_median:.3f} (IQR "
     "{tr|fuel|ratio_q25:.3f}-{tr|fuel|ratio_q75:.3f}) on fuel, {tr|paper|ratio_median:.3f} "
     "({tr|paper|ratio_q25:.3f}-{tr|paper|ratio_q75:.3f}) on Eq. 2"),
    # README.md (the same figures where it quotes them)
    ("README.md", f"a second worker left each run's t_calc {_paired('t_calc')} and its CPU time "
     f"{_paired('t_cpu')} times what it is alone"),
    ("README.md", "{rt|realtime@exp1-3|within_dense_pct:.1f} % of {rr|realtime@exp1-3|runs} Exp 1-3 starts "
     "[{rt|realtime@exp1-3|within_dense_ci|0:.1f}, {rt|realtime@exp1-3|within_dense_ci|1:.1f}], median "
     "{rt|realtime@exp1-3|median_ms:.1f} ms (p95 {rt|realtime@exp1-3|p95_ms:.1f}, "
     "p99 {rt|realtime@exp1-3|p99_ms:.1f}); "
     "Exp 3: {rt|realtime@exp3|median_ms:.1f} ms, {rt|realtime@exp3|speedup_median|paper-de:.1f}x paper-de"),
    ("README.md", "{rt|realtime@held-out|within_dense_pct:.1f} % on {realtime|derived|layouts} held-out "
     "layouts (converged-ip {rr|converged-ip@held-out|within_1pct_pct:.1f} %); replanning "
     "{rt|realtime@exp4|within_dense_pct:.3g} % [{rt|realtime@exp4|within_dense_ci|0:.1f}, "
     "{rt|realtime@exp4|within_dense_ci|1:.3g}] at {rt|realtime@exp4|median_ms:.1f} ms"),
    ("README.md", "median t_calc {rt|realtime@exp1-3|speedup_median|paper-de:.1f} times below the pure "
     "DE's and "
     "{rt|realtime@exp1-3|speedup_median|paper-hybrid:.1f} times below the paper's hybrid's on Exp 1-3"),
    ("README.md", "a {rt|realtime@exp1-3|median_ms:.1f} ms median against 3 ms; "
     "{realtime|linked|per_evaluation_over_kernel|value:.2f}x the bare kernel per evaluation"),
]


@pytest.mark.parametrize("doc, template", QUOTES, ids=[f"{d}:{i}" for i, (d, _) in enumerate(QUOTES)])
def test_every_quoted_figure_is_its_result_files(doc, template):
    expected = Figures(sources()).format(template)
    if expected not in flat(doc):
        pytest.fail(f"{doc} should read:\n{expected}")


def test_the_templates_can_fail():
    """A figure off by one in its last digit is caught (the check is not vacuous)."""
    data = sources()
    text = Figures(data).format("{model|median_us|value:.0f}")
    data["model"]["median_us"]["value"] += 1.0
    assert Figures(data).format("{model|median_us|value:.0f}") != text
    assert not math.isnan(float(text))


# ------------------------------------------------------------------ install hints
def pyproject_extras() -> set[str]:
    doc = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    return set(doc["project"]["optional-dependencies"])


def _text_files() -> list[Path]:
    """The sources, docs and study files a user reads a hint in (not the committed data)."""
    skip = ("results", "report/reference", ".venv", "idto_study.egg-info", ".git")
    out = []
    for ext in ("*.py", "*.md", "*.toml"):
        for p in REPO.rglob(ext):
            rel = p.relative_to(REPO).as_posix()
            if not rel.startswith(skip) and p.name != "test_docs_figures.py":
                out.append(p)
    return out


def test_every_extra_a_message_or_doc_names_is_in_pyproject():
    from idto_study.formulations.extras import EXTRAS, install_hint
    extras = pyproject_extras()
    assert set(EXTRAS) == extras - {"test"}  # the hints' list is pyproject's
    named: dict[str, list[str]] = {}
    for p in _text_files():
        for extra in re.findall(r"""\.\[([a-z][\w-]*)\]["']""", p.read_text(encoding="utf-8")):
            named.setdefault(extra, []).append(p.relative_to(REPO).as_posix())
    assert {"dask", "parquet", "peers", "test"} <= set(named), named
    assert set(named) <= extras, {e: f for e, f in named.items() if e not in extras}
    for extra in EXTRAS:
        assert install_hint(extra).startswith(f'pip install -e ".[{extra}]"')


def test_no_hint_names_the_package_as_if_it_were_on_an_index():
    """``pip install 'idto-study[dask]'`` fails (no index has it): the hints say -e ".[dask]"."""
    offenders = [p.relative_to(REPO).as_posix() for p in _text_files()
                 if re.search(r"idto-study\[\w+\]", p.read_text(encoding="utf-8"))]
    assert not offenders, offenders


def test_a_missing_pyarrow_names_the_hint(monkeypatch, tmp_path):
    """The error users see carries :func:`install_hint` (export --format parquet)."""
    import idto_study.report.stores.export as export
    from idto_study.formulations.extras import install_hint
    monkeypatch.setattr("importlib.util.find_spec", lambda name: None if name == "pyarrow" else object())
    with pytest.raises(ImportError, match=re.escape(install_hint("parquet"))):
        export.export_runs(None, tmp_path / "x.parquet", "parquet")


def test_a_missing_dask_names_the_hint(monkeypatch):
    """The error users see carries :func:`install_hint` (run --executor dask)."""
    import idto_study.runners.engine.dask_cluster as dask_cluster
    from idto_study.formulations.extras import install_hint
    from idto_study.runners.engine.loop import ExecutorError
    monkeypatch.setattr(dask_cluster, "distributed", None)
    with pytest.raises(ExecutorError, match=re.escape(install_hint("dask"))):
        dask_cluster.DaskExecutor(1, None, None)
