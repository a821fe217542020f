"""Agreement with a reference store: bit for bit on the same CPU, statistically elsewhere."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from idto_study.report.stats.agreement import agreement, min_detectable, same_cpu
from idto_study.report.stores.read import machines, store_machines

INTEL = machines([{"cpu": "Intel(R) Xeon(R) Processor", "numba": "0.68.1",
                   "numba_target": "skylake-avx512 1a2b3c4d5e6f", "numpy_simd": "X86_V3+X86_V4"}])
AMD = machines([{"cpu": "AMD EPYC 7B13", "numba": "0.68.1", "numba_target": "znver3 0f1e2d3c4b5a",
                 "numpy_simd": "X86_V3"}])


def _runs(rng, n=40, nfval_scale=1.0, success_p=1.0, tf=14.6):
    rows = []
    for i in range(n):
        x = list(rng.uniform(-5, 5, 6)) + [tf + rng.normal(0, 0.05)]
        rows.append(dict(key=f"k{i}", experiment="exp3", configuration="paper-ip", x=x,
                         success=bool(rng.random() < success_p), t_calc=0.1,
                         nfval=int(nfval_scale * rng.integers(200, 400)), t_f=x[6],
                         gap=abs(rng.normal(2e-4, 5e-5))))
    return pd.DataFrame(rows)


def test_machines_decide_the_mode():
    assert same_cpu(INTEL, INTEL) and not same_cpu(INTEL, AMD)
    assert not same_cpu(INTEL | AMD, INTEL)  # a store made on two machines: statistics
    assert not same_cpu(machines([{}]), machines([{}]))  # unknown CPU: never "identical"
    # The same CPU model compiled for another target (NUMBA_CPU_NAME=generic, say), or a
    # stamp made before the target was recorded: other bits, so statistics.
    generic = machines([{"cpu": "Intel(R) Xeon(R) Processor", "numba": "0.68.1",
                         "numba_target": "generic 000000000000", "numpy_simd": "X86_V3+X86_V4"}])
    legacy = machines([{"cpu": "Intel(R) Xeon(R) Processor", "numba": "0.68.1"}])
    assert not same_cpu(generic, INTEL) and not same_cpu(legacy, legacy)


def test_same_cpu_demands_every_bit():
    ref = _runs(np.random.default_rng(0))
    a = agreement(ref.copy(), INTEL, ref, INTEL).iloc[0]
    assert (a["mode"], a["verdict"], a["n"]) == ("same CPU", "bit-identical", 40)
    new = ref.copy()
    x = np.array(new.at[3, "x"])
    x[2] = np.nextafter(x[2], np.inf)  # one ulp on one run
    new.at[3, "x"] = list(x)
    a = agreement(new, INTEL, ref, INTEL).iloc[0]
    assert a["verdict"] == "differs" and a["differences"] == "1 of 40 runs"


def test_another_cpu_is_judged_statistically():
    ref = _runs(np.random.default_rng(0))
    same_law = _runs(np.random.default_rng(1))  # other draws of the same distributions
    a = agreement(same_law, AMD, ref, INTEL).iloc[0]
    assert (a["mode"], a["verdict"]) == ("another CPU", "agrees"), a["differences"]
    slower = agreement(_runs(np.random.default_rng(1), nfval_scale=3.0), AMD, ref, INTEL)
    assert slower.iloc[0]["differences"] == "nFval"
    failing = agreement(_runs(np.random.default_rng(1), success_p=0.6), AMD, ref, INTEL)
    assert "success rate" in failing.iloc[0]["differences"]
    longer = agreement(_runs(np.random.default_rng(1), tf=16.0), AMD, ref, INTEL)
    assert longer.iloc[0]["differences"] == "t_f"


def test_rounding_level_differences_are_ties():
    """The same designs with other last bits (every gap 2e-16 larger, as another CPU's
    evaluation gives) agree; the same shift at 1e-4 does not."""
    ref = _runs(np.random.default_rng(0))
    bits = ref.assign(gap=ref["gap"] + 2e-16)
    assert agreement(bits, AMD, ref, INTEL).iloc[0]["verdict"] == "agrees"
    moved = ref.assign(gap=ref["gap"] + 1e-4)
    assert agreement(moved, AMD, ref, INTEL).iloc[0]["differences"] == "gap"


def test_the_paired_tests_know_their_size():
    """Nine pairs cannot reject at alpha 0.01 after Holm (2 / 2**9 * 4 > 0.01), ten can:
    the row says what its size could have seen, and ten pairs all shifted one way do
    differ."""
    assert min_detectable(9).startswith("nothing") and min_detectable(10).startswith("10 of")
    ref = _runs(np.random.default_rng(0), n=10)
    longer = agreement(_runs(np.random.default_rng(0), n=10, tf=15.0), AMD, ref, INTEL)
    assert longer.iloc[0]["differences"] == "t_f", longer.iloc[0].to_dict()
    nine = agreement(_runs(np.random.default_rng(0), n=9, tf=15.0), AMD, ref.iloc[:9], INTEL)
    assert nine.iloc[0]["verdict"] == "agrees" and nine.iloc[0]["min_detectable"].startswith(
        "nothing")


def test_only_common_runs_are_compared():
    ref = _runs(np.random.default_rng(0))
    a = agreement(ref.iloc[:5].copy(), INTEL, ref, INTEL)
    assert a.iloc[0]["n"] == 5 and a.iloc[0]["verdict"] == "bit-identical"
    other = ref.assign(key=[f"z{i}" for i in range(len(ref))])
    assert agreement(other, INTEL, ref, INTEL).empty


def test_a_fresh_slice_agrees_with_the_committed_reference(tmp_path):
    """paper-fuel's paper-ip on Exp 3, 10 starts, run now and set beside the committed
    store: bit for bit where this CPU (and numba target) made the reference, by the paired
    tests elsewhere (the mode is part of the assertion's message, so a run says which it
    checked). Ten pairs is the smallest slice the paired tests can reject at all."""
    from idto_study.api import REFERENCE_RESULTS, RunOptions, Slice, run
    from idto_study.report.stores.read import load_runs
    ref = REFERENCE_RESULTS / "paper-fuel" / "runs.sqlite"
    if not ref.is_file():
        pytest.skip(f"no committed reference store {ref}")
    done = run("paper-fuel", Slice(["exp3"], ["paper-ip"], 10), RunOptions(executor="inline"),
               results=tmp_path)
    a = agreement(load_runs(done.store)[0], store_machines(done.store), load_runs(ref)[0],
                  store_machines(ref))
    assert len(a) == 1 and a.iloc[0]["n"] == 10
    row = a.iloc[0]
    assert row["verdict"] in ("bit-identical", "agrees"), (row["mode"], row["differences"])
    assert row["mode"] == ("same CPU" if store_machines(done.store) == store_machines(ref)
                           else "another CPU")
