"""The planning problem as data: aircraft, limits, bounds, model options, scenarios.

Frozen dataclasses shared by every layer (the model reads them, the runner ships them to
workers, the study files are parsed into them by :mod:`study.problem_file`). The model
options' rules live here (:func:`check_model`, so :meth:`Problem.with_model` can apply
them to an ablation point); the rest of a problem file's rules are in
:mod:`study.validation`. :func:`problem_key` identifies a problem for the reference optima.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from idto_study.formulations.fields import (
    ConfigError,
    Field,
    choice,
    integer,
    number,
    parse_table,
)
from idto_study.formulations.objectives import objective_names
from idto_study.formulations.suggest import did_you_mean

AGGREGATIONS = ("max", "nodes", "ks", "segments")
GRADIENT_MODES = ("exact", "fd")
#: What ln() of Eq. 2 does at T V <= 0: clamp at LOG_FLOOR (ours); "nan": MATLAB's log
#: is non-real below 0 and -Inf at 0, taken as an evaluation failure (NaN / -inf
#: objective); "real": the real part of MATLAB's complex log, ln|T V ...| (-Inf at 0).
LOG_DOMAINS = ("floor", "nan", "real")
#: Sampled constraints as at the nodes ("none", the paper) or padded by their own sample
#: spacing ("spacing": formulations.model.pad_between_nodes), so that a design feasible
#: at the nodes stays feasible between them.
PADDINGS = ("none", "spacing")
#: Upper limit of N: a DE batch of 70 designs at N nodes holds about 70 x 40 x N doubles
#: per array (N = 20000: about 0.5 GB), so this is the most a 24 GiB machine runs safely.
MAX_NODES = 20_000
DESIGN_NAMES = ("a_x0", "a_xf", "a_y0", "a_yf", "a_z0", "a_zf", "t_f")


@dataclass(frozen=True)
class Aircraft:
    mass: float
    wing_area: float
    rho: float
    eta: float
    sfc: float
    v_stall: float
    g: float
    cd1: float
    cd2: float
    cd3: float


@dataclass(frozen=True)
class Limits:
    z_min: float
    z_max: float
    thrust_min: float
    thrust_max: float
    speed_max: float
    load_min: float
    load_max: float
    pitch_sin_max: float
    sphere_margin: float


@dataclass(frozen=True)
class Bounds:
    lower: tuple[float, ...]
    upper: tuple[float, ...]


@dataclass(frozen=True)
class ModelOptions:
    n_nodes: int = 400
    objective: str = "paper"
    aggregation: str = "max"
    ks_rho: float = 50.0
    gradient: str = "exact"
    feasibility_tol: float = 1e-3
    #: Node groups of the ``segments`` aggregation (C_jg = max over the nodes of group g).
    segments: int = 40
    log_domain: str = "floor"
    padding: str = "none"


#: Options added after run identities were introduced. At their defaults they compute
#: what the model computed before they existed, so a run's identity leaves them out
#: there (stored runs keep their identity); any other value enters it.
ADDED_OPTIONS = ("segments", "log_domain", "padding")


MODEL: dict[str, Field] = {
    "n_nodes": Field(integer, lambda v: 8 <= v <= MAX_NODES, f"must be an integer in 8..{MAX_NODES}",
                     "use 8 or more nodes (the paper uses 400); the cap keeps a batch of DE "
                     "designs in memory"),
    "objective": Field(choice(objective_names)),  # the built-ins and any registered
    "aggregation": Field(choice(AGGREGATIONS)),
    "ks_rho": Field(number, lambda v: 0 < v <= 1e6, "must be in (0, 1e6]",
                    "use a KS sharpness of tens to hundreds, e.g. 50 (exp(rho C) overflows "
                    "far above)"),
    "gradient": Field(choice(GRADIENT_MODES)),
    "feasibility_tol": Field(number, lambda v: 0 <= v <= 1, "must be in [0, 1]",
                             "use a small tolerance, e.g. 1e-6"),
    "segments": Field(integer, lambda v: 1 <= v <= MAX_NODES, f"must be an integer in 1..{MAX_NODES}",
                      "use a few dozen groups (at most n_nodes)"),
    "log_domain": Field(choice(LOG_DOMAINS)),
    "padding": Field(choice(PADDINGS)),
}

def check_model(model: ModelOptions, where: str) -> ModelOptions:
    """Validate model options (from a file or a :meth:`Problem.with_model` override).

    Parameters
    ----------
    model : ModelOptions
        Options to check.
    where : str
        Origin used in error messages (file name or ``"<override>"``).

    Returns
    -------
    ModelOptions
        The same options with numbers normalised to ``int``/``float``.

    Raises
    ------
    ConfigError
        On a wrong type, unknown name or out-of-range value.
    """
    out = ModelOptions(**parse_table(asdict(model), MODEL, where, "model"))
    if out.aggregation == "segments" and out.segments > out.n_nodes:
        raise ConfigError(f"{where}: model.segments: {out.segments} groups of {out.n_nodes} "
                          "nodes -- fix: use at most n_nodes segments")
    return out


@dataclass(frozen=True)
class BoundaryState:
    speed: float
    gamma_deg: float
    psi_deg: float
    phi_deg: float


@dataclass(frozen=True)
class Sphere:
    centre: tuple[float, float, float]
    radius: float


@dataclass(frozen=True)
class Scenario:
    name: str
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    spheres: tuple[Sphere, ...]
    #: NED start velocity of a replanning problem (:mod:`formulations.replan`); None: the
    #: boundary state's (Table 1), as in Exp 1-4.
    start_velocity: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Problem:
    """Everything that defines one IDTO planning problem except the design."""

    aircraft: Aircraft
    limits: Limits
    bounds: Bounds
    model: ModelOptions
    boundary: BoundaryState
    scenario: Scenario

    @classmethod
    def from_document(cls, doc: dict[str, Any], where: str = "<document>") -> Problem:
        """The problem of a stored run's configuration document (its ``problem`` part:
        :func:`dataclasses.asdict` of a Problem, added model options at their default
        left out), validated as a file's model options are."""
        try:
            s = doc["scenario"]
            scenario = Scenario(s["name"], tuple(s["start"]), tuple(s["end"]),
                                tuple(Sphere(tuple(o["centre"]), o["radius"]) for o in s["spheres"]),
                                tuple(s["start_velocity"]) if s.get("start_velocity") else None)
            b = doc["bounds"]
            model = dict(doc["model"])
            # The store's codec keeps a non-finite float as the string "nan" and reads that
            # string back as a float, so the option value "nan" returns as NaN. Mended here,
            # where a document becomes a problem, not in the codec: another encoding would
            # change the identity hash of every stored run with a non-finite value.
            if isinstance(model.get("log_domain"), float) and math.isnan(model["log_domain"]):
                model["log_domain"] = "nan"
            out = cls(Aircraft(**doc["aircraft"]), Limits(**doc["limits"]),
                      Bounds(tuple(b["lower"]), tuple(b["upper"])), ModelOptions(**model),
                      BoundaryState(**doc["boundary"]), scenario)
        except (KeyError, TypeError) as exc:
            raise ConfigError(f"{where}: problem: not a stored problem document ({exc}) -- fix: "
                              "give a run stored by this version of idto-study") from None
        return replace(out, model=check_model(out.model, where))

    def with_model(self, **changes: Any) -> Problem:
        """A copy with some :class:`ModelOptions` fields changed (validated)."""
        unknown = set(changes) - set(ModelOptions.__dataclass_fields__)
        if unknown:
            raise ConfigError(f"<override>: model.{sorted(unknown)[0]}: unknown option(s) "
                              f"{sorted(unknown)}; valid keys: "
                              f"{sorted(ModelOptions.__dataclass_fields__)} "
                              f"-- fix: use one of the valid keys")
        model = check_model(replace(self.model, **changes), "<override>")
        return replace(self, model=model)


@dataclass(frozen=True)
class ProblemFile:
    """The parsed problem file: shared data plus every scenario by name."""

    path: Path
    aircraft: Aircraft
    limits: Limits
    bounds: Bounds
    model: ModelOptions
    boundary: BoundaryState
    scenarios: dict[str, Scenario] = field(default_factory=dict)

    def problem(self, experiment: str | int) -> Problem:
        """The :class:`Problem` of a scenario, by name (``exp3``) or number (``3``)."""
        name = scenario_name(experiment)
        if name not in self.scenarios:
            raise ConfigError(f"{self.path}: unknown experiment {experiment!r}"
                              f"{did_you_mean(name, self.scenarios)}; "
                              f"valid: {sorted(self.scenarios)}")
        return Problem(self.aircraft, self.limits, self.bounds, self.model,
                       self.boundary, self.scenarios[name])


def scenario_name(experiment: str | int) -> str:
    """Normalise ``3``, ``"3"`` or ``"exp3"`` to ``"exp3"``."""
    text = str(experiment).strip().lower()
    return f"exp{text}" if text.isdigit() else text



def problem_key(problem: Problem) -> str:
    """A 16-hex hash of everything of ``problem`` that fixes the objective and the judge.

    The aggregation, KS rho, segments and gradient mode change only what a solver sees,
    so they are not part of it (problems that differ only there share a reference
    optimum). ``log_domain`` "nan" or "real" with Eq. 2 is another problem (unbounded
    below as T V -> 0 at a node), so it is part of the key there and only there.
    """
    scen = problem.scenario
    data = dict(aircraft=asdict(problem.aircraft), limits=asdict(problem.limits),
                bounds=asdict(problem.bounds), boundary=asdict(problem.boundary),
                start=list(scen.start), end=list(scen.end),
                spheres=[asdict(s) for s in scen.spheres], n_nodes=problem.model.n_nodes,
                objective=problem.model.objective,
                feasibility_tol=problem.model.feasibility_tol)
    if problem.model.objective == "paper" and problem.model.log_domain != "floor":
        data["log_domain"] = problem.model.log_domain
    if scen.start_velocity is not None:  # a replanning problem
        data["start_velocity"] = list(scen.start_velocity)
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]
