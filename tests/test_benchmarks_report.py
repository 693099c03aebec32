"""BENCHMARKS.md is generated from the benchmarks' JSON; ``benchmarks/report.py --check`` catches what is stale.

On a temporary copy of the repository with fixture results: the generated file passes ``--check``; a number
moved outside its threshold flips its verdict (and a JSON still claiming the old verdict fails the check); a
hand edit of BENCHMARKS.md, a README number that is not its JSON's, a quote whose JSON is missing and a verdict
typed into a notes file all fail it. On the repository itself: BENCHMARKS.md is what its results give.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import ROOT

BENCH = ROOT / "benchmarks"


def _module(name: str):
    if str(BENCH) not in sys.path:
        sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location(f"bench_{name}_under_test", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


results_mod = _module("_results")
report = _module("report")

README = """# fixture

The plan reaches a mean return of -103.73 over 100 episodes.
"""

QUOTES = """
[[quote]]
text = "a mean return of -103.73 over 100 episodes"
number = "-103.73"
result = "bench_gym"
path = ["figures", "default", "mean_return"]
format = "{:.2f}"
"""


def _gym_result(mean_return: float = -103.73) -> dict:
    r = results_mod.Result("bench_gym", "benchmarks/bench_gym.py", [], {"episodes": 100})
    r.table("MountainCar-v0, the exact plan", ["K", "mean return"], [[20, f"{mean_return:.2f}"]])
    r.target("MountainCar-v0 mean return over 100 episodes", mean_return, ">=", -110.0)
    r.figures = {"default": {"mean_return": mean_return, "frames": 83154}}
    return r.to_json()


def _write(root: Path, name: str, data: dict) -> None:
    (root / "benchmarks" / "results").mkdir(parents=True, exist_ok=True)
    (root / "benchmarks" / "results" / f"{name}.json").write_text(json.dumps(data), encoding="utf-8")


@pytest.fixture
def repo(tmp_path):
    """A copy of the repository's catalogue and notes with a fixture README, quotes and one result."""
    root = tmp_path / "repo"
    (root / "benchmarks").mkdir(parents=True)
    shutil.copy(BENCH / "catalogue.toml", root / "benchmarks")
    shutil.copytree(BENCH / "notes", root / "benchmarks" / "notes")
    (root / "benchmarks" / "quotes.toml").write_text(QUOTES, encoding="utf-8")
    (root / "README.md").write_text(README, encoding="utf-8")
    _write(root, "bench_gym", _gym_result())
    assert _run(root).returncode == 0
    return root


def _run(root: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(BENCH / "report.py"), "--root", str(root), *args],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)


def test_generated_file_passes_the_check(repo):
    r = _run(repo, "--check")
    assert r.returncode == 0, r.stderr
    text = (repo / "BENCHMARKS.md").read_text()
    gym = text.split("## Gymnasium")[1].split("\n## ")[0]
    assert "| MountainCar-v0 mean return over 100 episodes | -104 | >= -110 | met |" in gym
    assert "`python benchmarks/bench_gym.py`" in gym           # the command under the table
    assert "Measured " in gym and "cpus" in gym and "Python" in gym   # the machine


def test_a_section_without_results_is_not_run_yet_and_has_no_numbers(repo):
    text = (repo / "BENCHMARKS.md").read_text()
    ssp = text.split("## The exact SSP engine against Storm")[1].split("\n## ")[0]
    assert "*Not run yet.*" in ssp and "python benchmarks/bench_ssp.py --sizes 100000 1000000" in ssp
    assert "### " not in ssp and "Measured " not in ssp
    assert "| SSP engine | The exact SSP engine against Storm, scipy and networkx: not run yet | - | - | - |" in text


def test_a_number_moved_outside_its_threshold_flips_the_verdict(repo):
    # the JSON as a benchmark writes it: verdict computed at write time
    _write(repo, "bench_gym", _gym_result(-110.5))
    assert _run(repo, "--check").returncode == 1                  # BENCHMARKS.md still says "met"
    assert _run(repo).returncode == 0
    assert "| MountainCar-v0 mean return over 100 episodes | -110 | >= -110 | **not met** |" in \
        (repo / "BENCHMARKS.md").read_text()
    # the number changed by hand but the old verdict kept: the check recomputes it
    data = _gym_result(-103.73)
    data["targets"][0]["value"] = -111.0
    _write(repo, "bench_gym", data)
    r = _run(repo, "--check")
    assert r.returncode == 1 and "says 'met', its numbers give 'not met'" in r.stderr


def test_a_hand_edit_of_benchmarks_md_fails_the_check(repo):
    path = repo / "BENCHMARKS.md"
    path.write_text(path.read_text().replace("| **not met** |", "| met |").replace("-104 | >= -110", "-99 | >= -110"))
    r = _run(repo, "--check")
    assert r.returncode == 1 and "BENCHMARKS.md differs" in r.stderr


def test_readme_quotes_are_checked_against_their_json(repo):
    readme = repo / "README.md"
    readme.write_text(README.replace("-103.73", "-101.00"))
    r = _run(repo, "--check")
    assert r.returncode == 1 and "that text is not in README.md" in r.stderr
    readme.write_text(README)
    _write(repo, "bench_gym", _gym_result(-104.2))
    _run(repo)                                                    # BENCHMARKS.md current, the quote stale
    r = _run(repo, "--check")
    assert r.returncode == 1 and "bench_gym.json gives '-104.20'" in r.stderr
    (repo / "benchmarks" / "results" / "bench_gym.json").unlink()
    _run(repo)
    r = _run(repo, "--check")
    assert r.returncode == 1 and "bench_gym.json does not exist (not run yet)" in r.stderr
    r = _run(repo, "--check", "--allow-not-run")                  # a fresh checkout before the JSON lands
    assert r.returncode == 0 and "warning: " in r.stderr


def test_a_verdict_typed_into_the_notes_fails_the_check(repo):
    notes = repo / "benchmarks" / "notes" / "gym.md"
    notes.write_text(notes.read_text() + "\nVerdict: met.\n")
    _run(repo)
    r = _run(repo, "--check")
    assert r.returncode == 1 and "a verdict ('met') typed by hand" in r.stderr


def test_verdicts_are_computed():
    v = results_mod.verdict
    assert [v(6.58, ">=", 5), v(4.99, ">=", 5), v(5, ">=", 5), v(5, ">", 5), v(0.4, "<", 0.5)] == \
        ["met", "not met", "met", "not met", "met"]
    assert v(None, ">=", 5) == v("nan", ">=", 5) == v(float("nan"), "<", 1) == "not measured"
    assert v("inf", ">=", 5) == "met"                             # JSON's "inf" is a number
    with pytest.raises(ValueError, match="comparison"):
        v(1, "=>", 1)
    r = results_mod.Result("x", "benchmarks/x.py", ["--quick"], {}, provisional=True)
    assert r.target("t", 1.0, "<", 2.0) == "met" and r.to_json()["command"] == "python benchmarks/x.py --quick"
    with pytest.raises(ValueError, match="every row needs 2 cells"):
        r.table("t", ["a", "b"], [[1]])


def test_a_benchmark_writes_json_the_report_reads(tmp_path):
    """bench_studies in its smoke size: its JSON carries the command, the machine and computed verdicts."""
    out = tmp_path / "results"
    r = subprocess.run([sys.executable, str(BENCH / "bench_studies.py"), "--quick", "--skip", "scara-n", "sensitivity",
                        "--workers", "1", "--result-dir", str(out)], capture_output=True, text=True, timeout=300,
                       cwd=ROOT)
    assert r.returncode == 0, r.stderr
    data = json.loads((out / "bench_studies.json").read_text())
    assert data["command"] == "python benchmarks/bench_studies.py --quick --skip scara-n sensitivity --workers 1 " \
                              f"--result-dir {out}"
    assert data["provisional"] is True and data["machine"]["cpus"] >= 1 and "numpy" in data["machine"]["packages"]
    assert all(t["verdict"] == results_mod.verdict(t["value"], t["comparison"], t["threshold"])
               for t in data["targets"]) and len(data["targets"]) == 4
    assert data["figures"]["fig3"]["ratio"]["n"] == 20


def test_the_repository_passes_the_check():
    """``report.py --check`` on the repository itself: every quoted number is in a committed JSON."""
    r = _run(ROOT, "--check")
    assert r.returncode == 0, r.stderr


def test_the_repository_benchmarks_md_is_current():
    """What ``--check`` checks, except quotes whose benchmark has not been run here."""
    assert (ROOT / "BENCHMARKS.md").read_text(encoding="utf-8") == report.render(ROOT)
    catalogue = report.load_catalogue(ROOT)
    results = report.load_results(ROOT)
    assert report.check_verdicts(results) == [] and report.check_notes(ROOT, catalogue) == []
    stale = [p for p in report.check_quotes(ROOT, results) if "(not run yet)" not in p]
    assert stale == []
