"""The source runs a replanning experiment (``starts_from``: Exp 4) needs, and which are missing.

Exp 4 starts from the successful final designs of its source runs (Exp 2's
``paper-hybrid`` in the paper studies). A slice that selects Exp 4 but neither holds
nor makes those runs would plan nothing and say nothing; :func:`source_gaps` finds
that before any run starts, so that the command can refuse it and name the runs, and
:func:`source_successes` counts what a stored source gives to replan from.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from idto_study.runners.engine.keys import ablation_hash, run_key
from idto_study.runners.studies.study import Experiment, Study

__all__ = ["SourceGap", "replanning_in", "source_gaps", "source_keys", "source_successes"]


@dataclass(frozen=True)
class SourceGap:
    """A replanning experiment whose source runs are neither stored nor in the slice."""

    experiment: str
    source_experiment: str
    source_configuration: str
    missing: int
    needed: int

    @property
    def source(self) -> str:
        """``exp2/paper-hybrid``: the source runs as a run name's first two parts."""
        return f"{self.source_experiment}/{self.source_configuration}"


def replanning_in(study: Study, experiments: list[str] | None,
              configurations: list[str] | None) -> list[tuple[Experiment, list[str]]]:
    """The replanning experiments of a slice, each with its selected configurations."""
    out = []
    for exp in study.experiments:
        if exp.starts_from is None or (experiments and exp.name not in experiments):
            continue
        confs = [c for c in exp.configurations if not configurations or c in configurations]
        if confs:
            out.append((exp, confs))
    return out


def _made_here(exp: Experiment, experiments: list[str] | None,
               configurations: list[str] | None) -> bool:
    """Whether the slice runs ``exp``'s source itself (in a phase before ``exp``)."""
    src_exp, src_conf = exp.starts_from
    return ((not experiments or src_exp in experiments)
            and (not configurations or src_conf in configurations))


def source_keys(study: Study, exp: Experiment, confs: list[str], starts: int) -> set[str]:
    """The keys of the source runs that ``exp``'s configurations replan from, at every
    design point and start (the rows :func:`runners.studies.study.expand` looks up: the
    source experiment and configuration at the replanning run's own point)."""
    src_exp, src_conf = exp.starts_from
    keys = set()
    for full_point, *_ in study.design_points():
        for conf in confs:
            point = study.effective(conf, full_point)
            keys |= {run_key(study=study.name, experiment=src_exp, configuration=src_conf,
                             ablation=ablation_hash(point), start=i) for i in range(starts)}
    return keys


def source_gaps(study: Study, stored: set[str], *, experiments: list[str] | None = None,
                configurations: list[str] | None = None,
                starts: int | None = None) -> list[SourceGap]:
    """The replanning experiments of a slice that would lack source runs.

    Parameters
    ----------
    study : Study
        The study.
    stored : set of str
        The keys in its store (empty when there is no store yet).
    experiments, configurations, starts
        The slice, as :func:`runners.studies.study.expand` takes it.

    Returns
    -------
    list of SourceGap
        One per replanning experiment whose source runs are not all stored, unless the
        slice makes them itself (the source experiment and configuration selected: they
        run in an earlier phase, :func:`runners.studies.runs.execution_phases`).
    """
    n = study.starts if starts is None else starts
    gaps = []
    for exp, confs in replanning_in(study, experiments, configurations):
        if _made_here(exp, experiments, configurations):
            continue
        need = source_keys(study, exp, confs, n)
        missing = len(need - stored)
        if missing:
            gaps.append(SourceGap(exp.name, *exp.starts_from, missing, len(need)))
    return gaps


def source_successes(study: Study, stored: set[str], success: Callable[[str], bool], *,
                     experiments: list[str] | None = None,
                     configurations: list[str] | None = None,
                     starts: int | None = None) -> dict[str, tuple[int, int]]:
    """Per replanning experiment of the slice whose source runs are all stored and not
    made by the slice: (successful source runs, source runs). ``success(key)`` reads a
    stored run's outcome (called only for those runs)."""
    n = study.starts if starts is None else starts
    out = {}
    for exp, confs in replanning_in(study, experiments, configurations):
        if _made_here(exp, experiments, configurations):
            continue
        need = source_keys(study, exp, confs, n)
        if need <= stored:
            out[exp.name] = (sum(map(success, need)), len(need))
    return out
