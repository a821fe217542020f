"""The reference optima: find, check or adopt them."""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from idto_study.api.inputs import RunOptions, Say, UsageError, name_list, open_store, quiet, store_path
from idto_study.api.studies import stored_study
from idto_study.formulations.objectives import objective_names
from idto_study.formulations.problem import Problem
from idto_study.formulations.quality import ReferenceOptima
from idto_study.formulations.suggest import did_you_mean
from idto_study.optima_file import DEFAULT_OPTIMA_FILE, packaged_optima
from idto_study.problem_file import load_problem
from idto_study.runners.backends.solve import warm_up

if TYPE_CHECKING:  # types only: importing them costs seconds (pandas, the report, the engine)

    pass


# ------------------------------------------------------------------ reference optima
def optima_problems(problem_file: str | None = None, experiments: str | None = None,
                    objectives: str | None = None, nodes: int | None = None) -> list[Problem]:
    """The problems an optima command covers (default Exp 1-3 x both objectives)."""
    pf = load_problem(problem_file) if problem_file else load_problem()
    scenarios = name_list(experiments, "--experiments", "exp") or ["exp1", "exp2", "exp3"]
    objs = name_list(objectives, "--objectives") or ["paper", "fuel"]
    for o in objs:
        if o not in objective_names():
            raise UsageError(f"--objectives: {o!r} is unknown{did_you_mean(o, objective_names())}; "
                             f"use one of {list(objective_names())}")
    kw = dict(n_nodes=nodes) if nodes else {}
    return [pf.problem(s).with_model(objective=o, **kw) for s in scenarios for o in objs]


def optima(problems: list[Problem], *, check: bool = False, adopt: str | None = None,
           starts: int | None = None, results: str | Path | None = None,
           out: str | Path | None = None, options: RunOptions = RunOptions(),
           say: Say = quiet, warn: Say = quiet) -> bool:
    """Check, adopt or search the reference optima of ``problems``; False if a check failed.
    A search keeps its multistart solves in ``RESULTS/optima/runs.sqlite`` (it resumes)."""
    from idto_study.report.atomic import write_failure
    if starts is not None and starts < 0:
        raise UsageError(f"--starts must be >= 0; got {starts}")
    path = Path(out) if out else DEFAULT_OPTIMA_FILE
    ref = packaged_optima(path)  # an --out that is not an optima file is refused here
    warm_up(problems[0])
    try:
        return _optima(problems, ref, path, check, adopt, starts, results, options, say, warn)
    except OSError as exc:  # the optima file could not be written
        raise UsageError(write_failure(path, exc)) from None


def _optima(problems: list[Problem], ref: ReferenceOptima, path: Path, check: bool,
            adopt: str | None, starts: int | None, results: str | Path | None,
            options: RunOptions, say: Say, warn: Say) -> bool:
    from idto_study.runners.studies import optimum_search
    if check:
        return optimum_search.check_all(problems, ref, say)
    if adopt:
        st, store = stored_study(adopt, results)
        with open_store(store, readonly=True) as s:
            df = s.to_dataframe()
        if optimum_search.adopt(df, st.problem_file, st.name, ref, say):
            ref.save(path)
        return True
    opts = options.checked(warn)
    with open_store(store_path("optima", results)) as store:
        say(f"multistart solves in {store.path}")
        optimum_search.search_all(problems, ref, path, starts, say, store=store,
                                  workers=opts.workers, executor=opts.executor)
    say(f"reference optima in {path}")
    return True
