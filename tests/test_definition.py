"""Study files: the packaged studies load; study-wide [model] overrides are validated."""
from __future__ import annotations

import pytest

from idto_study.formulations.problem import ConfigError
from idto_study.preset_file import DEFAULT_PRESET_FILE
from idto_study.problem_file import DEFAULT_PROBLEM_FILE
from idto_study.runners.studies.study import solver_seed
from idto_study.study_file import load_study


@pytest.mark.parametrize("name", ["paper", "paper-fuel", "backends", "backends-fuel", "ablation"])
def test_packaged_studies_load(name):
    s = load_study(name)
    assert s.name == name
    assert s.lhs_starts().shape == (s.starts, 7)


def test_paper_fuel_differs_from_paper_only_in_the_objective():
    a, b = load_study("paper"), load_study("paper-fuel")
    assert a.problem_file.model.objective == "paper"
    assert b.problem_file.model.objective == "fuel"
    assert [e.name for e in a.experiments] == [e.name for e in b.experiments]
    assert (a.lhs_starts() == b.lhs_starts()).all()


def _study(tmp_path, model_table: str):
    p = tmp_path / "s.toml"
    p.write_text(f'[study]\nname = "s"\nproblem = "{DEFAULT_PROBLEM_FILE}"\n'
                 f'presets = "{DEFAULT_PRESET_FILE}"\nstarts = 2\nlhs_seed = 1\n'
                 f'{model_table}\n[[experiments]]\nname = "exp1"\n'
                 'configurations = ["paper-ip"]\n')
    return p


def test_model_table_overrides_options(tmp_path):
    s = load_study(_study(tmp_path, '[model]\nobjective = "fuel"\nn_nodes = 100\n'))
    assert s.problem_file.model.objective == "fuel"
    assert s.problem_file.model.n_nodes == 100
    assert s.problem_file.problem(1).model.n_nodes == 100


@pytest.mark.parametrize("table, needle", [
    ('[model]\nobjectiv = "fuel"\n', "objectiv"),
    ('[model]\nobjective = "fast"\n', "objective"),
    ('[model]\nn_nodes = 3\n', "n_nodes"),
])
def test_model_table_errors_name_the_field(tmp_path, table, needle):
    with pytest.raises(ConfigError) as info:
        load_study(_study(tmp_path, table))
    assert "s.toml" in str(info.value) and needle in str(info.value)


def test_solver_seed_is_per_start_and_shared_by_configurations():
    assert solver_seed(1, "exp3", 0) != solver_seed(1, "exp3", 1)
    assert solver_seed(1, "exp3", 0) != solver_seed(1, "exp2", 0)
    assert solver_seed(1, "exp3", 5) == solver_seed(1, "exp3", 5)
