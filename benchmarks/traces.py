"""The cost of the anytime trace on t_calc: paper-hybrid on Exp 3, with and without it.

Each start is solved with and without tracing, alternating which goes first, ``repeat``
times, in one process; the figure is the median over starts of the per-start ratio of
median t_calc (traced / untraced), so machine noise common to a pair cancels. The
designs must be identical (tracing only observes). Both objectives.

Usage: python benchmarks/traces.py [--starts 20] [--repeat 4] [--json out.json]
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from idto_study.preset_file import load_presets
from idto_study.runners.backends.solve import solve_preset, warm_up
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=4, help="even: each order equally often")
    ap.add_argument("--preset", default="paper-hybrid")
    ap.add_argument("--json")
    args = ap.parse_args()
    study = load_study("paper")
    warm_up(study.problem("exp3"))
    p = load_presets()[args.preset]
    out = []
    for objective in ("fuel", "paper"):
        prob = study.problem_file.problem("exp3").with_model(objective=objective)
        ratios, t_on, t_off, entries, same = [], [], [], [], True
        for i, x0 in enumerate(study.lhs_starts()[: args.starts]):
            seed = solver_seed(study.lhs_seed, "exp3", i)
            times = {True: [], False: []}
            designs = {}
            for k in range(args.repeat):
                for flag in ((True, False) if k % 2 == 0 else (False, True)):
                    r = solve_preset(prob, p, x0=x0, seed=seed, trace=flag)
                    times[flag].append(r.t_calc)
                    designs[flag] = r.x
                    if flag:
                        entries.append(len(r.trace["objective"]))
            same &= designs[True] == designs[False]
            on, off = np.median(times[True]), np.median(times[False])
            ratios.append(on / off)
            t_on.append(on)
            t_off.append(off)
        row = dict(objective=objective, preset=args.preset, starts=args.starts,
                   repeat=args.repeat, ratio_median=float(np.median(ratios)),
                   ratio_q25=float(np.percentile(ratios, 25)),
                   ratio_q75=float(np.percentile(ratios, 75)),
                   t_calc_median_traced_ms=1e3 * float(np.median(t_on)),
                   t_calc_median_untraced_ms=1e3 * float(np.median(t_off)),
                   trace_entries_median=float(np.median(entries)),
                   trace_entries_max=int(np.max(entries)), designs_identical=bool(same))
        out.append(row)
        print(f"{objective:5s} {args.preset}: traced / untraced t_calc, median per-start "
              f"ratio {row['ratio_median']:.4f} (IQR {row['ratio_q25']:.4f}-"
              f"{row['ratio_q75']:.4f}); medians {row['t_calc_median_traced_ms']:.1f} / "
              f"{row['t_calc_median_untraced_ms']:.1f} ms; trace entries median "
              f"{row['trace_entries_median']:.0f} (max {row['trace_entries_max']}); designs "
              f"identical: {same}")
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, json.dumps(out, indent=2))


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
