"""The committed reference data: the optima file and the reference runs.

* Every committed optimum belongs to a problem of the packaged problem file, is feasible
  under the reference's judge (the constraints padded by their sample spacing) and on
  2000 points of its path, has the objective the model gives its design (within the
  design's rounding bound), and, when the file calls it certified, no polisher started
  from it at tight tolerance sees a feasible design better by more than 1e-7
  (relative); one the file calls uncertified names the better design that refuted it.
* Every record of the committed reference stores has a gap and an anytime trace, and
  the report's gap and "within 1 %" rows agree with an independent re-evaluation of
  the stored designs against the optima file.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from idto_study.formulations.audit import audit
from idto_study.formulations.conditioning import objective_rounding_bound
from idto_study.formulations.model import TrajectoryModel
from idto_study.formulations.problem import problem_key
from idto_study.formulations.quality import IMPROVEMENT_TOL, load_optima
from idto_study.optima_file import DEFAULT_OPTIMA_FILE
from idto_study.problem_file import load_problem
from idto_study.report.stats.summaries import table2
from idto_study.report.stores.runs import refresh_quality
from idto_study.runners.backends.preset import fold_model_options
from idto_study.runners.engine.store import ResultStore
from idto_study.runners.studies.optimum_search import certify, judged
from idto_study.runners.studies.study import expand, task_key
from idto_study.study_file import load_study

ROOT = Path(__file__).resolve().parent.parent
REFERENCE_STUDIES = ("paper", "paper-fuel", "backends", "backends-fuel")
OPTIMA = load_optima(DEFAULT_OPTIMA_FILE)


def _problem(opt):
    return load_problem().problem(opt.scenario).with_model(objective=opt.objective_name,
                                                            n_nodes=opt.n_nodes)


def test_optima_cover_the_paper_problems():
    for scen in ("exp1", "exp2", "exp3"):
        for obj in ("paper", "fuel"):
            prob = load_problem().problem(scen).with_model(objective=obj)
            assert OPTIMA.get(prob) is not None, OPTIMA.describe(prob)


@pytest.mark.slow
@pytest.mark.parametrize("key", sorted(OPTIMA.entries))
def test_committed_optimum_is_certified(key):
    opt = OPTIMA.entries[key]
    prob = _problem(opt)
    assert problem_key(prob) == key  # the problem file has not changed under it
    model = TrajectoryModel(judged(prob))  # padded: the reference holds between nodes
    x = np.asarray(opt.design)
    ev = model.evaluate(x)
    assert bool(model.feasible(x, ev.c_max)[0])
    # Within rounding of the design's own conditioning (formulations.conditioning): the
    # optimum was certified on another CPU. The normalised constraint's operands are of
    # the order of its limit, so its rounding is ~K u: 1e-9 relative holds it 1e3 times.
    assert float(ev.objective[0]) == pytest.approx(
        opt.objective, rel=0, abs=objective_rounding_bound(model, x))
    assert float(ev.c_max.max()) == pytest.approx(opt.max_constraint, rel=1e-9, abs=1e-12)
    assert audit(prob, x, 2000)["feasible"]  # the oracle: every point of the path
    if not opt.certified:
        # Best known, not certified: the file says which lower feasible design refuted it
        # (the Eq. 2 references, at the edge of the log's domain), and that one is real.
        better = opt.certification["refuted_by"]
        assert better["relative_improvement"] > IMPROVEMENT_TOL
        xb = np.asarray(better["design"])
        evb = model.evaluate(xb)
        assert bool(model.feasible(xb, evb.c_max)[0]) and audit(prob, xb, 2000)["feasible"]
        assert float(evb.objective[0]) < opt.objective
        return
    # Polishers count every feasible design they pass (not only where they stop), so the
    # verdict does not hang on whether one ends in a numerical error on this CPU.
    cert = certify(prob, x)
    assert cert["certified"], cert
    assert cert["max_improvement"] <= IMPROVEMENT_TOL


def _store(study: str) -> pd.DataFrame:
    path = ROOT / "results" / "reference" / study / "runs.sqlite"
    if not path.exists():
        pytest.skip(f"no committed reference run {path}")
    with ResultStore(path, readonly=True) as store:  # the committed file stays untouched
        return store.to_dataframe()


@pytest.mark.parametrize("study", REFERENCE_STUDIES)
def test_every_reference_record_has_a_gap_and_a_trace(study):
    df = _store(study)
    assert len(df)
    assert np.isfinite(df["reference_objective"].to_numpy(float)).all()
    ok = df["success"].astype(bool)
    assert np.isfinite(df.loc[ok, "gap"].to_numpy(float)).all()
    assert all(isinstance(t, list) and len(t) for t in df.loc[ok, "trace.objective"])
    # A trace ends at the best feasible objective seen, never above the returned one
    # when the solver returns its best.
    last = np.array([t[-1] for t in df.loc[ok, "trace.objective"]])
    obj = df.loc[ok, "objective"].to_numpy(float)
    assert np.all(last <= obj + 1e-9 * np.abs(obj))


@pytest.mark.slow
@pytest.mark.parametrize("study", REFERENCE_STUDIES)
def test_report_quality_rows_agree_with_reevaluated_designs(study):
    df = _store(study)
    st = load_study(study)
    models = {}
    gaps, within = [], []
    for r in df.itertuples():
        scen = r.scenario
        # the problem the run solved: a preset's own model options (padding) folded in
        prob, _ = fold_model_options(st.problem_file.problem(scen), st.presets[r.configuration])
        if prob not in models:
            models[prob] = (TrajectoryModel(prob), OPTIMA.get(prob))
        model, opt = models[prob]
        x = np.asarray(r.x, float)
        ev = model.evaluate(x)
        feasible = bool(model.feasible(x, ev.c_max)[0]) and r.status not in (
            "numerical_error", "crashed")
        assert feasible == bool(r.success)
        if np.isfinite(r.objective):  # the design's, within its rounding on another CPU
            assert float(ev.objective[0]) == pytest.approx(
                r.objective, rel=1e-12, abs=objective_rounding_bound(model, x))
        g = (float(ev.objective[0]) - opt.objective) / abs(opt.objective)
        gaps.append(g)
        within.append(feasible and g <= 1e-2)
    df = df.assign(regap=gaps, rewithin=within)
    df, _ = refresh_quality(df, OPTIMA)  # as the report does when a reference has moved
    t2 = table2(df, n_resamples=50)
    for (exp, cfg), g in df[df.experiment.isin(["exp1", "exp2", "exp3"])].groupby(
            ["experiment", "configuration"]):
        rows = t2[(t2.experiment == exp) & (t2.configuration == cfg)].set_index("metric")
        assert rows.loc["within_1pct_pct", "ours"] == pytest.approx(100 * g.rewithin.mean())
        ok = g[g.success.astype(bool)]
        if len(ok):
            assert rows.loc["gap_median_pct", "ours"] == pytest.approx(
                100 * np.median(ok.regap), rel=1e-9, abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("study", REFERENCE_STUDIES + (
    "ablation-fidelity", "ablation-fidelity-100", "ablation-modelling", "ablation-solving",
    "fingerprint", "fingerprint-100"))
def test_every_stored_objective_is_its_designs(study):
    """Each committed run's objective, re-evaluated from its stored design on the problem
    its study gives that run (ablation points included: log_domain, objective, N, ...),
    is the stored one (NaN where it is NaN), within the rounding bound of the design's own
    conditioning (:func:`formulations.conditioning.objective_rounding_bound`: the stores
    were made on another CPU, and on Eq. 2 a near-zero thrust turns the thrust's last
    bits into ``dT / T`` of the log). This caught the ``log_domain = nan`` runs made while
    that mode still floored ln p below 1e-9 (changes of order ln(1e-9 / p), far above it)."""
    path = ROOT / "results" / "reference" / study / "runs.sqlite"
    if not path.exists():
        pytest.skip(f"no committed reference run {path}")
    st = load_study(study)
    with ResultStore(path, readonly=True) as store:
        recs = {r["key"]: r for r in store.records()}
        plan = expand(st, store)
    models, checked, wrong = {}, 0, []
    for t in (t for ts in plan.values() for t in ts):
        r = recs.get(task_key(t))
        x = np.asarray(r["x"], float) if r is not None and r.get("x") is not None else None
        if x is None or x.shape != (7,) or not np.isfinite(x).all():
            continue
        mk = repr(t["problem"])
        if mk not in models:
            models[mk] = TrajectoryModel(t["problem"])
        m = models[mk]
        now = float(m.evaluate(x).objective[0])
        stored = float("nan") if r["objective"] is None else float(r["objective"])
        checked += 1
        if (np.isnan(now) and np.isnan(stored)) or now == stored:
            continue
        if not abs(now - stored) <= objective_rounding_bound(m, x):
            wrong.append((task_key(t), t["ablation_label"], stored, now))
    assert checked >= 0.9 * len(recs), (checked, len(recs))
    assert not wrong, f"{len(wrong)} of {checked} differ, e.g. {wrong[:3]}"
