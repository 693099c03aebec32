"""report.md is derived from results.json: every row's verdict, the "differs" section, the candidate wording.

Each verdict rule has a mutation test: a results dict in which every claim agrees is changed in one number
(moved just outside the rule's band, or a stage made to fail) and the verdict of exactly the rows that rule
judges must flip to "differs".
"""

from __future__ import annotations

import copy
import json
import re

import pytest

from planner.paper.report import (
    PAPER,
    ClaimRow,
    candidate_text,
    claim_rows,
    differing,
    render_report,
    report_from_results,
)


def _ratio(mean: float, n: int = 4) -> dict:
    return {"n": n, "min": mean / 2, "median": mean, "mean": mean, "max": mean * 2}


def _candidate(**over) -> dict:
    c = {"dropped": ["alpha"], "kept": ["x", "y", "fx", "fy"], "n_states_reduced": 69, "invariant": True,
         "reason": "", "statistic": 0.0, "p_value": None, "worst_pair": None, "worst_control": -1,
         "values_invariant": None, "verified": True, "max_gap": 0.0, "how": "checked",
         "check": "Bellman certificate"}
    c.update(over)
    return c


def _study(runs: int, mean: float) -> dict:
    return {"ratio": _ratio(mean), "settings": {"runs": runs, "seed": 0, "epsilon": 0.1, "criterion": "greedy",
                                                "tol": 0.0, "reduced": "separate", "gamma": 0.1, "q0": 0.0,
                                                "alpha": 1.0},
            "seconds": 1.0, "episodes_full": [10] * runs, "episodes_reduced": [1] * runs}


def agreeing_results() -> dict:
    """A results dict (as in results.json) in which every claim agrees with the paper."""
    refined = {"success": True, "duration": 2.0, "min_clearance": 0.002, "iterations": 20, "solve_seconds": 0.1,
               "status": "Solve_Succeeded", "replay_max_deviation": 0.001, "replay_contact": False,
               "replay_min_clearance": 0.002}
    plan = {"steps": 6, "expected_cost": 6.0, "probability": 1.0, "controls": ["+x"] * 6, "plan_call_seconds": 1e-5,
            "start": {"x": 0.28, "y": 0.28}, "reduced_same_path": True, "reduced_steps": 6}
    ex = {"reached": True, "steps": 6, "reason": "goal", "same_cells_as_plan": True, "refined": refined}
    ss = {**_study(2, 40.0), "n_states_full": 483, "n_states_reduced": 69, "figure": "out/scara.png",
          "derived": {**_study(2, 35.0), "figure": "out/scara_derived.png"}, "sensitivity": []}
    return {
        "paper": PAPER, "versions": {"stmplan": "0"}, "total_seconds": 12.5,
        "model": {"n_states": 483, "n_actions": 10, "deterministic": True, "cache": "c.npz", "cache_hit": True,
                  "extract_seconds": None, "n_failures": 0, "clipped": 0, "not_settled": 0},
        "solve": {"method": "dijkstra", "seconds": 0.001},
        "reduction": {"kept": ["x", "y", "fx", "fy"], "dropped": ["alpha"], "n_states_full": 483,
                      "n_states_reduced": 69, "verified": True, "check": "Bellman certificate", "J_equal": True,
                      "reduced_solve_seconds": 0.001,
                      "n_candidates": 31, "exhaustive": True, "mode": "exact", "seconds": 0.2,
                      "paper_candidate": _candidate()},
        "plans": {"fig7": plan, "fig8": {**copy.deepcopy(plan), "steps": 5, "start": {"x": 0.49, "y": 0.28}}},
        "execution": {"fig7": ex, "fig8": {**copy.deepcopy(ex), "steps": 5}},
        "maze": {"J_iz1": [[float(v) for v in r] for r in PAPER["eq4_J"]], "eq4_equal": True,
                 "vi": {"rows": [{"sweep": s, "ratio": 3.0, "sweeps_full": 4, "sweeps_reduced": 4}
                                 for s in ("jacobi", "gauss_seidel", "gauss_seidel_random")]},
                 "study": _study(8, 130.0), "fig3": "out/fig3.png"},
        "scara_study": ss,
        "figures": {"fig6": "out/fig6.png", "fig7": "out/fig7.png", "fig8": "out/fig8.png"},
        "stage_seconds": {"extract": 1.0},
    }


def _differs_section(report: str) -> str:
    return report.split("## Where this run differs from the paper")[1].split("\n## ")[0]


# Each mutation makes exactly the listed rows differ: case -> (the change, the rows' labels in the table).
ONE_ROW_DIFFERS = {
    "Eq. 4": (lambda r: r["maze"]["J_iz1"][0].__setitem__(0, 5.0), ["Eq. 4"]),
    "III.F (Jacobi)": (lambda r: r["maze"]["vi"]["rows"][0].update(ratio=2.5), ["III.F"]),
    "III.F (Gauss-Seidel, random order)": (lambda r: r["maze"]["vi"]["rows"][2].update(ratio=2.2), ["III.F"]),
    # the mean against the band 100-160 around "about 130": 31 lies inside the single-run range, not in the band
    "Fig. 3 mean 31": (lambda r: r["maze"]["study"]["ratio"].update(mean=31.0), ["Fig. 3"]),
    "Fig. 3 mean 99.9": (lambda r: r["maze"]["study"]["ratio"].update(mean=99.9), ["Fig. 3"]),
    "Fig. 3 mean 160.1": (lambda r: r["maze"]["study"]["ratio"].update(mean=160.1), ["Fig. 3"]),
    # single runs against the paper's 30-400
    "Fig. 3 a run below 30": (lambda r: r["maze"]["study"]["ratio"].update(min=29.9), ["Fig. 3"]),
    "Fig. 3 a run above 400": (lambda r: r["maze"]["study"]["ratio"].update(max=400.1), ["Fig. 3"]),
    "Fig. 3 (none converged)": (lambda r: r["maze"]["study"]["ratio"].update(n=0, mean="nan"), ["Fig. 3", "Fig. 3"]),
    "IV.B": (lambda r: r["reduction"].update(kept=["x", "y", "alpha", "fx", "fy"], dropped=[]), ["IV.B"]),
    "IV.B (check failed)": (lambda r: r["reduction"].update(verified=False), ["IV.B"]),
    "IV.B (nothing dropped)": (lambda r: r["reduction"].update(verified=None), ["IV.B"]),
    "IV.C (separate)": (lambda r: r["scara_study"]["ratio"].update(mean=29.9), ["IV.C"]),
    "IV.C (derived)": (lambda r: r["scara_study"]["derived"]["ratio"].update(n=0), ["IV.C"]),
    "Fig. 7": (lambda r: r["execution"]["fig7"].update(steps=7), ["Fig. 7"]),
    "Fig. 7 (not reached)": (lambda r: r["execution"]["fig7"].update(reached=False, reason="step limit"), ["Fig. 7"]),
    "Fig. 8 (planned)": (lambda r: r["plans"]["fig8"].update(steps=6), ["Fig. 8"]),
    "Fig. 7 (refinement failed)": (lambda r: r["execution"]["fig7"]["refined"].update(success=False),
                                   ["Fig. 7 (refined, ours)"]),
    "Fig. 8 (replay contact)": (lambda r: r["execution"]["fig8"]["refined"].update(replay_contact=True),
                                ["Fig. 8 (refined, ours)"]),
    # a failed stage: one "differs" row per claim it would have measured, carrying the error
    "maze stage failed": (lambda r: r.update(maze={"error": "RuntimeError: boom"}), ["Eq. 4", "III.F", "Fig. 3"]),
    "Drake stage failed": (lambda r: r.update(execution={"error": "RuntimeError: boom"}, figures={}),
                           ["Fig. 7", "Fig. 8"]),
    "SCARA study failed": (lambda r: r.update(scara_study={"error": "RuntimeError: boom"}), ["IV.C"]),
    "statistical stage failed": (lambda r: r.update(statistical={"error": "RuntimeError: boom"}), ["IV.B (ours)"]),
    "SCARA against N stage failed": (lambda r: r.update(scara_n={"error": "RuntimeError: boom"}),
                                     ["IV.C, conclusion (ours)"]),
}


def test_agreeing_results_differ_nowhere():
    res = agreeing_results()
    rows = claim_rows(res)
    assert [r.verdict for r in rows if r.where == "Fig. 3"] == ["within", "within"]   # the mean, single runs
    assert differing(rows) == []
    report = render_report(res)
    assert "- Nowhere" in _differs_section(report)
    assert report.count("| **differs** |") == 0
    # every claim row of the table carries a verdict
    table = report.split("## The paper's numbers beside ours")[1].split("\n## ")[0]
    body = [line for line in table.splitlines() if line.startswith("| ") and not line.startswith("| paper |")]
    assert len(body) == len(rows) and all(re.search(r"\*\*(equal|within)\*\* \|$", line) for line in body)


@pytest.mark.parametrize("case", sorted(ONE_ROW_DIFFERS))
def test_one_number_moved_outside_flips_its_verdict(case):
    change, expected = ONE_ROW_DIFFERS[case]
    res = agreeing_results()
    change(res)
    rows = claim_rows(res)
    diff = differing(rows)
    assert [r.where for r in diff] == expected
    report = render_report(res)
    section = _differs_section(report)
    assert "Nowhere" not in section
    items = [line for line in section.splitlines() if line.startswith("- ")]
    assert [i.split("**")[1] for i in items] == expected and items[0].startswith(f"- **{expected[0]}**, {diff[0].claim}")
    assert report.count("| **differs** |") == len(expected)  # the table's verdicts of those rows, and only of them
    if "failed" in case and "stage" in case:
        assert all("the stage failed" in r.ours and "RuntimeError: boom" in r.note for r in diff)


def test_fig3_band_and_range_are_named_and_their_edges_are_within():
    res = agreeing_results()
    res["maze"]["study"]["ratio"].update(mean=100.0, min=30.0, max=400.0)
    rows = [r for r in claim_rows(res) if r.where == "Fig. 3"]
    assert [r.verdict for r in rows] == ["within", "within"]
    assert "band 100-160" in rows[0].paper and "100-160" in rows[0].rule and "30-400" in rows[1].rule
    checks = render_report(res).split("## How each row was checked")[1].split("\n## ")[0]
    assert "a band around the paper's 'about 130'" in checks


def test_each_ours_cell_is_one_short_sentence_and_the_checks_are_below():
    res = agreeing_results()
    res["statistical"] = _statistical()
    rows = claim_rows(res)
    assert all(len(r.ours) <= 160 and "\n" not in r.ours for r in rows), [r.ours for r in rows if len(r.ours) > 160]
    report = render_report(res)
    checks = report.split("## How each row was checked")[1].split("\n## ")[0]
    assert len([line for line in checks.splitlines() if line.startswith("- **")]) == len(rows)
    assert "lumpability (exact model check): lumpable" in checks and "Bellman certificate" in checks


def _statistical(**over) -> dict:
    """The statistical stage's part: K = 8, (x, y, fx, fy) not rejected with a non-zero loss (as measured)."""
    test = {"passed": True, "loss": 0.3197, "worst_state": 238, "bound": 0.4881, "p_value": 0.1, "level": 0.05,
            "n_boot": 199, "reason": "", "loss_mean": 0.0295, "bound_mean": 0.0438, "p_mean": 0.53}
    s = {"samples": 8, "alpha": 0.01, "mode": "statistical", "kept": ["x", "y", "fx", "fy"],
         "dropped": ["alpha", "xdot", "ydot", "alphadot", "nz"], "n_states_full": 359, "n_states_reduced": 53,
         "verified": True, "check": "bootstrap loss test", "loss_test": test,
         "paper_candidate": _candidate(invariant=False, reason="cost", statistic=99.0, values_invariant=False,
                                       verified=True, check="bootstrap loss test", loss=0.3197, loss_bound=0.4881,
                                       loss_p=0.1, worst_pair_labels=["(1, 1)", "(1, 2)"], worst_control_name="+a"),
         "plans": {"fig7": {"steps": 6, "expected_cost": 6.2, "probability": 0.9},
                   "fig8": {"steps": 5, "expected_cost": 5.1, "probability": 0.95}},
         "execution": {"fig7": {"reached": True, "steps": 6, "reason": "goal"},
                       "fig8": {"reached": True, "steps": 5, "reason": "goal"}}}
    s.update(over)
    return s


def test_statistical_rows_are_judged_too():
    res = agreeing_results()
    res["statistical"] = _statistical()
    assert differing(claim_rows(res)) == []
    res["statistical"]["kept"] = ["x", "y", "alpha", "fx", "fy"]
    res["statistical"]["execution"]["fig8"].update(reached=False, steps=30, reason="step limit")
    assert [r.where for r in differing(claim_rows(res))] == ["IV.B (ours)", "Fig. 8 (ours)"]


def test_a_statistical_reduction_reads_not_rejected_never_verified():
    res = agreeing_results()
    res["statistical"] = _statistical()
    row = next(r for r in claim_rows(res) if r.where == "IV.B (ours)")
    assert row.verdict == "equal"
    assert row.ours.endswith("not rejected at level 0.05; worst-state loss 0.32 <= bound 0.488 (p 0.1)"), row.ours
    assert "verified" not in row.ours and "verified" not in row.details
    # the details name the checks: the lumpability test (costs differ: no rejection on a sampled model), the value
    # check (not what decides), and the bootstrap loss test that decided
    assert "lumpability test: costs differ" in row.details and "not what decides" in row.details
    assert "the transitions' test at level 0.01 did not reject them" in row.details
    assert "bootstrap loss test: not rejected at level 0.05; worst-state loss 0.32 <= bound 0.488" in row.details
    # the loss test rejecting flips the verdict
    res["statistical"] = _statistical(verified=False, kept=["x", "y", "alpha", "xdot", "ydot", "alphadot", "fx", "fy",
                                                           "nz"], dropped=[])
    row = next(r for r in claim_rows(res) if r.where == "IV.B (ours)")
    assert row.verdict == "differs" and "nothing dropped" in row.ours


def test_a_failed_k8_plan_shows_as_differs_with_its_error():
    res = agreeing_results()
    res["statistical"] = _statistical(plans={"error": "the start is hopeless on this model"})
    del res["statistical"]["execution"]
    diff = differing(claim_rows(res))
    assert [r.where for r in diff] == ["Fig. 7 (ours)", "Fig. 8 (ours)"]
    assert all("the start is hopeless" in r.ours and "the start is hopeless" in r.note for r in diff)
    assert render_report(res).count("| **differs** |") == 2


def test_the_exact_reduction_names_its_check():
    res = agreeing_results()
    row = next(r for r in claim_rows(res) if r.where == "IV.B")
    assert row.ours == "kept `(x, y, fx, fy)`, 483 -> 69 states, verified by the Bellman certificate"
    res["reduction"]["check"] = "policy evaluation"
    assert next(r for r in claim_rows(res) if r.where == "IV.B").ours.endswith("verified by the policy evaluation")


def test_rejected_by_the_model_check_is_never_called_invariant():
    rejected = _candidate(invariant=False, reason="transition differs", statistic=0.5, values_invariant=True,
                          verified=True, worst_pair_labels=["(1, 1, -10, 0, 0)", "(1, 1, 0, 0, 0)"],
                          worst_control_name="+x")
    text = candidate_text(rejected)
    assert "invariant" not in text.lower()
    assert "exact model check): not lumpable (transition differs" in text
    assert "Eq. 6 value check: J* and the optimal policy do not depend" in text
    assert "optimal on the full model (Bellman certificate)" in text
    res = agreeing_results()
    res["reduction"]["paper_candidate"] = rejected
    report = render_report(res)
    assert "invariant" not in report.lower().replace("values-invariant", "")
    assert "not lumpable" in report
    # the model check accepting it is what makes it "lumpable"
    assert candidate_text(_candidate()).startswith("lumpability (exact model check): lumpable")
    for verified, words in ((False, "failed the Bellman certificate"), (None, "verification not tried")):
        assert words in candidate_text(_candidate(invariant=False, values_invariant=False, verified=verified))


def test_report_from_results_json_and_numpy_values(tmp_path):
    import numpy as np

    res = agreeing_results()
    path = tmp_path / "results.json"
    path.write_text(json.dumps(res))
    assert report_from_results(path) == render_report(res)
    raw = copy.deepcopy(res)
    raw["execution"]["fig7"].update(reached=np.bool_(True), steps=np.int64(6))
    raw["maze"]["vi"]["rows"][0]["ratio"] = np.float64(3.0)
    raw["maze"]["study"]["ratio"]["max"] = np.float64(260.0)
    assert differing(claim_rows(json.loads(json.dumps(res)))) == []
    assert render_report(raw).count("| **differs** |") == 0


def test_meshcat_pages_are_linked_beside_the_figures():
    res = agreeing_results()
    res["pages"] = {"fig7": {"path": "out/fig7.html", "size_bytes": 2_000_000},
                    "fig8": {"path": "out/fig8.html", "size_bytes": 2_000_000}}
    figures = render_report(res).split("## Figures")[1].split("\n## ")[0]
    assert "- Fig. 7: ![Fig. 7](fig7.png)" in figures and "[fig7.html](fig7.html)" in figures
    assert "[fig8.html](fig8.html)" in figures
    assert "html" not in render_report(agreeing_results()).split("## Figures")[1]


def test_a_verdict_outside_the_three_is_refused():
    with pytest.raises(ValueError, match="verdict must be one of"):
        ClaimRow("Eq. 4", "x", "1", "1", "same")


def _scara_n(medians: dict[float, float]) -> dict:
    rows = [{"levels": int(n), "state_ratio": float(n), "n_full": int(50 * n), "n_reduced": 50,
             "ratio": {"separate": _ratio(m), "derived": _ratio(m)}} for n, m in medians.items()]
    return {"rows": rows, "figure": "scara_ratio_vs_n.png",
            "crossing": {k: {"reading": k, "mark": 30.0, "crosses": False, "largest_median": max(medians.values())}
                         for k in ("separate", "derived")}}


def test_ratio_against_n_rows_are_judged_against_n():
    res = agreeing_results()
    res["scara_n"] = _scara_n({3: 4.0, 7: 14.5, 13: 21.0})
    rows = [r for r in claim_rows(res) if r.where.startswith("IV.C, conclusion")]
    assert [r.verdict for r in rows] == ["within", "within"]
    assert rows[0].ours == "median 4 at N = 3, 14.5 at N = 7, 21 at N = 13"
    assert "never reaches 30 (largest 21)" in rows[0].details
    res["scara_n"] = _scara_n({3: 4.0, 7: 6.5, 13: 21.0})  # below N = 7
    diff = differing(claim_rows(res))
    assert [r.where for r in diff] == ["IV.C, conclusion (ours)"] * 2 and "N = 7" in diff[0].note
    assert "scara_ratio_vs_n.png" in render_report(res)
    res["scara_n"] = {"error": "ModelError: extraction failed"}
    assert [r.where for r in differing(claim_rows(res))] == ["IV.C, conclusion (ours)"]
    assert "scara_ratio_vs_n.png" not in render_report(res)


def test_a_failing_stage_is_reported_and_the_run_goes_on(monkeypatch, tmp_path):
    from planner.paper import pipeline
    from planner.paper.options import ReproduceOptions

    good = agreeing_results()

    def boom(o, out):
        raise RuntimeError("the maze is on fire")

    monkeypatch.setattr(pipeline, "drake_stage", lambda o, planner, out: {
        "figures": good["figures"], "execution": good["execution"], "pages": {}})
    monkeypatch.setattr(pipeline, "maze_stage", boom)
    monkeypatch.setattr(pipeline, "scara_study_stage", lambda o, model, out: good["scara_study"])
    logs: list[str] = []
    st = pipeline._Stages(3, logs.append)
    res = {k: good[k] for k in ("paper", "versions", "model", "solve", "reduction", "plans")}
    pipeline._later_stages(ReproduceOptions(out=tmp_path, log=logs.append), st, res, None, None, None, tmp_path, (), 0)
    assert res["maze"] == {"error": "RuntimeError: the maze is on fire"}
    assert st.failed == {"maze": "RuntimeError: the maze is on fire"}
    assert res["execution"] == good["execution"] and res["scara_study"] == good["scara_study"]  # the others ran
    assert any("FAILED: RuntimeError: the maze is on fire" in line for line in logs)
    res.update(stage_seconds=st.times, total_seconds=1.0)
    assert [r.where for r in differing(claim_rows(res))] == ["Eq. 4", "III.F", "Fig. 3"]
    report = render_report(res)
    assert "the maze is on fire" in _differs_section(report) and "Fig. 3 (maze Q-learning)" not in report


def test_reproduce_exits_non_zero_when_a_stage_failed(monkeypatch, tmp_path, capsys):
    from planner.cli import main
    from planner.commands import reproduce as command

    monkeypatch.setattr(command, "run_reproduce", lambda o: {"failed_stages": {"maze": "RuntimeError: x"}})
    assert main(["reproduce", "--out", str(tmp_path)]) != 0
    err = capsys.readouterr().err
    assert "1 stage(s) failed (maze); maze: RuntimeError: x;" in err and "report.md" in err
