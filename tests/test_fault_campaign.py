"""The fault campaign at CI's size (``benchmarks/bench_faults.py --quick``): every class, every trial as a clean run
or a clean error.

The same module and oracles as the campaign (``python benchmarks/bench_faults.py``, its figures in BENCHMARKS.md);
here each class is one test, with fewer trials (:data:`QUICK`: 5 kills, 300 mutated files, an argv per
sub-command, ...) and the process pool only (the Dask runs are the campaign's and ``tests/models/test_signals.py``'s).
A failure lists each trial that was not clean and why. About a minute on 2 cores.
"""

from __future__ import annotations

import importlib.util
import json
import sys

import pytest

from tests.helpers import ROOT

BENCH = ROOT / "benchmarks"


def _campaign_module():
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location("bench_faults_under_test", BENCH / "bench_faults.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


faults = _campaign_module()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    work = faults.Workdir(tmp_path_factory.mktemp("faults"))
    return work, faults.References(work)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc, uses RLIMIT_FSIZE and fork")
@pytest.mark.parametrize("name", faults.CLASSES)
def test_every_trial_ends_as_a_clean_run_or_with_a_clean_error(campaign, name):
    work, refs = campaign
    trials = faults.run_class(name, work, refs, faults.QUICK, seed=0)
    assert trials
    bad = [f"{t.case}: {t.detail}" for t in trials if t.outcome == faults.OTHER]
    assert not bad, "\n".join(bad)


def test_the_report_counts_every_outcome_and_judges_each_class(tmp_path):
    T = faults.Trial
    results = {"kills": [T("kills", "a", faults.AS_CLEAN, 1.5, kind="pool, cells, worker"),
                         T("kills", "b", faults.OTHER, 0.2, "orphans [1]", kind="pool, cells, both")],
               "cache": [T("cache", "c", faults.AS_CLEAN, 0.1, kind="empty model")]}
    faults.report(results, faults.QUICK, 0, ["--quick"], True, str(tmp_path))
    data = json.loads((tmp_path / "bench_faults.json").read_text())
    assert data["tables"][0]["rows"] == [["kills", "2", "1", "0", "1", "1.50"], ["cache", "1", "1", "0", "0", "0.10"]]
    verdicts = {t["name"]: (t["value"], t["verdict"]) for t in data["targets"]}
    assert verdicts["kills: trials that end as a clean run or with a clean error"] == (50.0, "not met")
    assert verdicts["cache: trials that end as a clean run or with a clean error"] == (100.0, "met")
    assert data["figures"]["not_clean"][0]["detail"] == "orphans [1]" and data["provisional"] is True
