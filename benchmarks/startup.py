"""How fast the command line starts: ``--help``, ``--version``, ``evaluate``, ``plan``, ``fly``.

Each command runs as a user runs it (the installed ``idto-study`` script, a new process
each time), ``--repeats`` times interleaved, and the wall times are reported as median,
min and max. Three states:

- ``warm``: Python's bytecode and numba's compiled code already on disk (every later run);
- ``first``: numba's cache empty (an empty ``NUMBA_CACHE_DIR`` per run), bytecode on disk:
  the first command after ``pip install``, which writes the bytecode of what it installs;
- ``cold``: both empty (an empty ``PYTHONPYCACHEPREFIX`` too): every module compiled again.

For ``plan`` and ``fly`` the ratio first / later is the cost a newcomer pays once. Also
reported: the modules ``--help`` imports (``python -X importtime``), to show that none of
numpy, pandas, matplotlib, scipy or Drake loads before the parser answers. No asserts.

Usage: python benchmarks/startup.py [--repeats 5] [--json benchmarks/startup-result.json]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SCRIPT = str(Path(sys.executable).with_name("idto-study"))
COMMANDS = {
    "--help": ["--help"],
    "--version": ["--version"],
    "run --help": ["run", "--help"],
    "evaluate": ["evaluate", "-e", "3", "--design", "1,2,-1,0.5,2,-3,14", "--objective", "fuel"],
    "plan": ["plan", "-e", "3", "--objective", "fuel", "--preset", "realtime"],
    "fly": ["fly", "--preset", "realtime"],
}
HEAVY = ("numpy", "pandas", "matplotlib", "scipy", "pydrake", "numba")


def _timed(args: list[str], env: dict[str, str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run([SCRIPT, *args], env=env, capture_output=True, text=True, timeout=600)
    dt = time.perf_counter() - t0
    if r.returncode not in (0, 1):  # plan/fly exit 1 on an infeasible result: still timed
        raise RuntimeError(f"{args}: exit {r.returncode}: {r.stderr.strip()[:300]}")
    return dt


def _stats(times: list[float]) -> dict[str, float]:
    return dict(median_s=round(statistics.median(times), 4), min_s=round(min(times), 4),
                max_s=round(max(times), 4), n=len(times))


def help_imports() -> dict[str, object]:
    """The modules ``idto-study --help`` imports, and the heavy ones among them."""
    r = subprocess.run([sys.executable, "-X", "importtime", "-c",
                        "import sys; sys.argv = ['idto-study', '--help']\n"
                        "from idto_study.entry import main\n"
                        "try:\n    main()\nexcept SystemExit:\n    pass"],
                       capture_output=True, text=True, timeout=120)
    names = [ln.split("|")[-1].strip() for ln in r.stderr.splitlines() if ln.startswith("import time:")]
    names = [n for n in names if n and n != "package"]
    return dict(modules=len(names), heavy=sorted({n.split(".")[0] for n in names} & set(HEAVY)),
                project=sorted(n for n in names if n.startswith("idto_study")))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    if args.repeats < 2:
        ap.error("--repeats must be >= 2")
    warm_env = dict(os.environ)
    for argv in COMMANDS.values():  # fill the caches once, so that "warm" is warm
        _timed(argv, warm_env)
    times: dict[str, dict[str, list[float]]] = {k: {"warm": [], "first": [], "cold": []}
                                                for k in COMMANDS}
    for _ in range(args.repeats):  # interleaved: load on the machine hits every command alike
        for name, argv in COMMANDS.items():
            times[name]["warm"].append(_timed(argv, warm_env))
            with tempfile.TemporaryDirectory() as nb:
                times[name]["first"].append(_timed(argv, dict(os.environ, NUMBA_CACHE_DIR=nb)))
            with tempfile.TemporaryDirectory() as pyc, tempfile.TemporaryDirectory() as nb:
                cold_env = dict(os.environ, PYTHONPYCACHEPREFIX=pyc, NUMBA_CACHE_DIR=nb)
                times[name]["cold"].append(_timed(argv, cold_env))
    out = {name: {state: _stats(t) for state, t in by.items()} for name, by in times.items()}
    for name in ("plan", "fly"):
        out[name]["first_over_later"] = round(out[name]["first"]["median_s"]
                                               / out[name]["warm"]["median_s"], 2)
    result = dict(commands=out, help_imports=help_imports(),
                  targets={"--help < 0.3 s (warm)": out["--help"]["warm"]["median_s"] < 0.3,
                           "--version < 0.3 s (warm)": out["--version"]["warm"]["median_s"] < 0.3,
                           "first plan <= 2x later": out["plan"]["first_over_later"] <= 2,
                           "first fly <= 2x later": out["fly"]["first_over_later"] <= 2})
    from guard import machine  # benchmarks/guard.py: machine, versions, date
    result["machine"] = machine()
    text = json.dumps(result, indent=1)
    print(text)
    if args.json:
        from guard import write_result  # benchmarks/guard.py: outputs
        write_result(args.json, text)


if __name__ == "__main__":
    from guard import run  # benchmarks/guard.py: the hard time limit
    run(main)
