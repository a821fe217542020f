"""The captions of every figure the reports make, by file stem: what the figure shows
and what to look at in it, in plain words (the report pages print them under the
figures; :func:`caption` also names the per-factor figures of an ablation screen)."""
from __future__ import annotations

from idto_study.report.figures.palette import MAX_CURVES

__all__ = ["CAPTIONS", "FACTOR_PREFIX", "caption"]

_GREY = (f"Each configuration has the same colour in every figure; beyond {MAX_CURVES} "
         "configurations in a panel, the paper's three, the real-time planner and the next "
         "few keep their colour and the rest are thin grey lines (one legend entry, "
         "\"others (grey)\").")

#: Caption per figure file stem.
CAPTIONS: dict[str, str] = {
    "fig1_trajectories": (
        "Fig. 1 analogue: ten randomly chosen (seeded) successful trajectories per "
        "experiment, drawn in their configuration's colour; spheres to scale, equal axis "
        "scaling, altitude up; circle = start, square = end. Look for: paths that pass "
        "between the spheres rather than around them all, and whether the ten agree on "
        "one route or split into several (several local optima)."),
    "fig_tcalc_nfval": (
        "Planning time t_calc [s] (top) and model evaluations nFval (bottom) per "
        "configuration and experiment, log scale: boxes over the successful runs, every run "
        "a point, failed runs hollow grey. Look for: the spread within a configuration (a "
        "long box is an unpredictable planner) and how many decades separate the "
        "configurations. " + _GREY),
    "fig_ecdf_tcalc_tf": (
        "Runtime ECDF of t_calc / t_f, one panel per experiment. Every run counts and a "
        "failed run never arrives, so a curve tops out at the success rate. Look for: the "
        "height of each curve at t_calc / t_f = 1 (dashed line, or the arrow when it lies "
        "off the data): the share of all runs that are successful and plan faster than they "
        "fly (the legend below each panel gives it). Curves further left and higher are "
        "better. " + _GREY),
    "fig_success_rate": (
        "Feasibility success (filled circles) and the share of runs within 1 % of the "
        "reference optimum F* (hollow squares) per configuration, with 95 % Wilson "
        "intervals; black diamonds are the paper's success rates (Table 2). Look for: a "
        "diamond outside our interval (a rate that does not reproduce) and a square far "
        "left of its circle (feasible but not near the optimum). " + _GREY),
    "fig_time_histories": (
        "Thrust T, speed V, load factor M and pitch term s of one successful trajectory per "
        "experiment (the run of median objective), in its configuration's colour, one line "
        "style per experiment; dashed lines are the limits, the shaded band the allowed "
        "range. Look for: where a curve rides on a limit (the constraint that is active)."),
    "fig_data_profiles": (
        "Data profiles (Moré-Wild): the share of all runs whose best feasible objective is "
        "within tau of F*, against the budget spent, read from the anytime traces. One row "
        "per tolerance (10 %, 1 %, 0.1 %), first with the budget in simplex gradients "
        "(nFval / 8, top three rows), then in seconds of t_calc (bottom three); one column "
        "per experiment. Look for: the curve that rises first (cheapest to a good answer) "
        "and where each flattens (its success rate at that tolerance); a curve that drops "
        "from the 10 % row to the 0.1 % row finds feasible points but not the optimum. "
        + _GREY),
    "fig_performance_profile": (
        "Performance profiles (Dolan-Moré) of the time to within 1 % of F*: the share of "
        "starts a configuration solves within alpha times the fastest configuration's time "
        "on that start. Look for: the height at alpha = 1 (how often a configuration is the "
        "fastest) and at the right edge (how often it gets there at all; the legend below "
        "each panel gives it). " + _GREY),
    "fig_convergence": (
        "Convergence: the median best feasible gap to F* [%] against elapsed time, with the "
        "interquartile band, from the anytime traces (a median appears once half of the runs "
        "have a feasible point); the dashed line is 1 %. Look for: when each median crosses "
        "1 % and whether it keeps falling or stalls. Greyed configurations have no band. "
        + _GREY),
    "mission_paths": (
        "The hidden-sphere mission (Exp 3, third sphere hidden until within sensing range) "
        "in its first wind, one panel per entry: the flown path (solid, in the entry's "
        "colour) against the plans in force (dashed grey), hidden sphere in red. Look for: "
        "how soon after the reveal the path turns away from the red sphere, and plans that "
        "jump between replans."),
    "mission_histories": (
        "Thrust, airspeed, load factor and pitch term flown on the hidden-sphere mission "
        "(first wind), one line per entry in its colour, against their limits (dotted). "
        "Look for: spikes at the reveal and any excursion past a limit (a failed mission). "
        + _GREY),
    "mission_success": (
        "Mission success per entry (base flights), over all cases (left) and, when the store "
        "has oracle flights, over the winnable cases, those the sensing-limited oracle flew "
        "successfully (right), with 95 % bootstrap intervals over missions; configurations "
        "in their colour, baselines in grey. The dashed lines and shaded bands are the floor "
        "(no-replan, flying its pre-flight plan) and the ceiling (omniscient, every sphere "
        "known from take-off) with their intervals, when flown. Look for: where each "
        "configuration falls between floor and ceiling, and whether its interval clears the "
        "floor's band at all."),
    "mission_sweep": (
        "Mission success over all cases against the sensing range [m], one line per sweep "
        "entry, with 95 % bootstrap intervals over missions (points slightly offset "
        "sideways so that the bars do not hide each other); the dotted line marks the "
        "study's base sensing range, whose point comes from the entry's base flights. Look "
        "for: the range below which success drops, and a gap between the real-time planner "
        "and the zero-latency oracle that closes (or not) as the range grows."),
    "mission_threat": (
        "The threat split: mission success per entry on cases whose hidden sphere lies on "
        "the pre-flight route (red: the no-replan flight entered it; without no-replan "
        "flights, the generator's label) and off it (blue), with "
        "95 % bootstrap intervals over missions and the number of cases at the foot of each "
        "bar. Look for: how much of the gap to the floor comes from the on-route cases (the "
        "ones where replanning matters), and off-route success that falls below the "
        "floor's (replanning that hurts)."),
}

#: File stem prefix of the per-factor figures of an ablation screen.
FACTOR_PREFIX = "factor_"

_FACTOR = ("Factor {name} of the ablation screen: success rate with its 95 % Wilson interval "
           "(left) and the paired t_calc ratio to the base point (right, log scale, 1 = no "
           "change), one group per configuration and context; colour and marker mark the "
           "factor level (the base point dark grey), not the configuration. Look for: a level "
           "whose interval sits clear of the base point's, and a ratio far from 1.")


def caption(stem: str) -> str:
    """The caption of the figure file ``stem`` ("" for a figure this module does not know,
    e.g. one added by a plugin, which brings its own).

    Parameters
    ----------
    stem : str
        The figure's file name without suffix, e.g. ``fig_convergence`` or
        ``factor_n_nodes``.

    Returns
    -------
    str
    """
    if stem in CAPTIONS:
        return CAPTIONS[stem]
    if stem.startswith(FACTOR_PREFIX) and len(stem) > len(FACTOR_PREFIX):
        return _FACTOR.format(name=stem[len(FACTOR_PREFIX):])
    return ""
