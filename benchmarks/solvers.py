"""paper-ip and paper-hybrid (and the fast-* and converged-* variants) on Exp 3 over
20 LHS starts, objectives fuel and paper, with the quality each bought (gap to the
reference optimum, share within 1 %).

Usage: python benchmarks/solvers.py [--starts 20] [--json out.json]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from idto_study.formulations.quality import quality
from idto_study.optima_file import packaged_optima
from idto_study.preset_file import load_presets
from idto_study.report.stores.paper import paper_table2
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--json")
    args = ap.parse_args()
    study = load_study("paper")
    warm_up(study.problem("exp3"))
    starts = study.lhs_starts()[: args.starts]
    presets = load_presets()
    paper = paper_table2().set_index(["experiment", "configuration"])
    out = []
    for objective in ("fuel", "paper"):
        prob = study.problem_file.problem("exp3").with_model(objective=objective)
        ref = packaged_optima().get(prob)
        for name, label in (("paper-ip", "IP"), ("paper-hybrid", "Hybrid"),
                            ("fast-ip", "IP"), ("fast-hybrid", "Hybrid"),
                            ("converged-ip", "IP"), ("converged-hybrid", "Hybrid")):
            if name.startswith("converged") and objective == "paper":
                continue  # run in the fuel study only (see study/data/paper-fuel.toml)
            p = presets[name]
            rs = [solve_preset(prob, p, x0=x0, seed=solver_seed(study.lhs_seed, "exp3", i))
                  for i, x0 in enumerate(starts)]
            objs = np.array([r.objective for r in rs])
            t = np.array([r.t_calc for r in rs])
            nf = np.array([r.nfval for r in rs])
            ok = np.array([r.success for r in rs])
            q = [quality(r.objective, r.success, ref) for r in rs]
            gaps = np.array([d["gap"] for d in q])
            within = np.array([bool(d["quality"]["tau_1e-02"]) for d in q])
            ref_t = float(paper.loc[(3, label), "t_calc_mean_s"])
            row = dict(objective=objective, preset=name, starts=len(rs),
                       success_pct=100 * ok.mean(),
                       t_calc_median_ms=1e3 * np.median(t),
                       t_calc_iqr_ms=1e3 * (np.percentile(t, 75) - np.percentile(t, 25)),
                       t_calc_median_success_ms=1e3 * np.median(t[ok]) if ok.any() else None,
                       nfval_median=float(np.median(nf)),
                       objective_median=float(np.median(objs)),
                       gap_median_pct=100 * float(np.median(gaps[ok])) if ok.any() else None,
                       within_1pct_pct=100 * within.mean(),
                       paper_t_calc_mean_s=ref_t,
                       speedup_vs_paper_mean=ref_t / t[ok].mean() if ok.any() else None)
            out.append(row)
            print(f"{objective:5s} {name:13s} success {row['success_pct']:5.1f} %  "
                  f"t_calc median {row['t_calc_median_ms']:8.1f} ms (IQR {row['t_calc_iqr_ms']:.1f})  "
                  f"nFval median {row['nfval_median']:7.0f}  gap median "
                  f"{row['gap_median_pct'] or float('nan'):.3g} %  within 1 % "
                  f"{row['within_1pct_pct']:.0f} %  paper mean {ref_t:.2f} s  "
                  f"speed-up (means, successful) {row['speedup_vs_paper_mean'] or float('nan'):.0f}x")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(out, indent=2))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
