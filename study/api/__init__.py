"""The library API: everything the command line does, as functions that return data.

``study/cli.py`` parses arguments, calls one function of this module and prints what it
returns; a script or a notebook calls the same functions (docs/api.md). A user error
raises :class:`UsageError` (one line that names the field and the fix: the CLI exits 2)
before any run starts. Messages meant for the user while a long call runs go to ``say``
(progress, stdout) and ``warn`` (stderr); both are silent unless given.

This is the only floor that reads study files *and* writes reports: it sits above both
(the layer rule in pyproject.toml), and below the CLI.

The package has one module per kind of work (``inputs``, ``solve``, ``studies``,
``reproduce``, ``flight``, ``registries``, ``optima``); every public name is here too, as
``api.NAME``, and each module imports pandas, the report and the engine only inside the
functions that need them (``evaluate`` and ``plan`` load none of them)."""
from __future__ import annotations

from idto_study.api.flight import (  # noqa: F401
    MAX_WIND,
    FlyOptions,
    fly_document,
    fly_one,
    parse_wind,
    write_fly_replay,
)
from idto_study.api.inputs import (  # noqa: F401
    GRACE,
    REFERENCE_RESULTS,
    SEED,
    RunOptions,
    Say,
    UsageError,
    check_flag,
    design_from_text,
    heldout_store,
    name_list,
    open_store,
    problem,
    quiet,
    report_dir,
    results_root,
    store_path,
    worker_count,
)
from idto_study.api.optima import (  # noqa: F401
    optima,
    optima_problems,
)
from idto_study.api.registries import (  # noqa: F401
    CHECK_LIMIT,
    Plugins,
    backend_table,
    check_backend,
    list_lines,
    preset_table,
    use_plugins,
    with_plugins,
)
from idto_study.api.reproduce import (  # noqa: F401
    REPRODUCE_STUDIES,
    compare,
    reproduce,
    reproduce_dry_run,
)
from idto_study.api.solve import (  # noqa: F401
    evaluate,
    evaluate_text,
    plan,
    plan_document,
    plan_preset,
    plan_text,
    settings_from_text,
    stored_design,
    stored_key,
    trajectory,
    trajectory_text,
    write_text_file,
)
from idto_study.api.studies import (  # noqa: F401
    RunDone,
    Slice,
    check_sources,
    damaged_line,
    dry_run,
    export,
    load,
    mission_study,
    peers_study,
    report,
    run,
    status,
    stored_study,
)

__all__ = [
    "CHECK_LIMIT",
    "FlyOptions",
    "GRACE",
    "MAX_WIND",
    "Plugins",
    "REFERENCE_RESULTS",
    "REPRODUCE_STUDIES",
    "RunDone",
    "RunOptions",
    "SEED",
    "Say",
    "Slice",
    "UsageError",
    "backend_table",
    "check_backend",
    "check_flag",
    "check_sources",
    "compare",
    "damaged_line",
    "design_from_text",
    "dry_run",
    "evaluate",
    "evaluate_text",
    "export",
    "fly_document",
    "fly_one",
    "heldout_store",
    "list_lines",
    "load",
    "mission_study",
    "name_list",
    "open_store",
    "optima",
    "optima_problems",
    "parse_wind",
    "peers_study",
    "plan",
    "plan_document",
    "plan_preset",
    "plan_text",
    "preset_table",
    "problem",
    "quiet",
    "report",
    "report_dir",
    "reproduce",
    "reproduce_dry_run",
    "results_root",
    "run",
    "settings_from_text",
    "status",
    "store_path",
    "stored_design",
    "stored_key",
    "stored_study",
    "trajectory",
    "trajectory_text",
    "use_plugins",
    "with_plugins",
    "worker_count",
    "write_fly_replay",
    "write_text_file",
]
