"""``bench_ssp.py --family prism``: Storm's own shipped MDPs, scaled by their constants, ours against Storm's methods.

Models: the MDPs of stormpy's ``examples/files/mdp`` that have a reward model and a goal label, with the constants
that scale them (:data:`CASES`; a constant the file defines, such as slipgrid's ``N``, is made open by a textual
edit of a temporary copy and then given like the others). Each is built once by Storm
(``models.prism.build_storm_model``, the function behind ``stmplan import prism``; the time is shown apart) and
imported with ``models.prism.from_storm``; the query is ``Rmin=? [F goal]`` with the file's reward.

Ours: ``models.solvers.solve(model)`` (``method="auto"``), best of ``--repeat`` calls, each to a Bellman residual
<= 1e-9; the first call is also shown apart (:data:`FIRST_CALL`: it groups the model's rows, which the others
reuse). Storm: value iteration, topological, policy iteration, optimistic value iteration, interval iteration and
sound value iteration, each at its default precision (the sound ones forced sound), best of ``--repeat`` calls of
``stormpy.model_checking`` on the model built above; each method runs in a forked process of its own that shares the
built model and is stopped after ``--storm-timeout`` seconds (reported ``> T s``; a method stopped on a model is not
run on the larger instances of the same file). Our J is checked against Storm's exact mode (the model rebuilt with
rational numbers, ``environments.exact()``) where the model has at most ``--exact-max`` states, else against Storm's
sound mode (``environments.sound()``, 1e-6 relative): the largest relative difference over the states.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np
from _ssp_common import storm_race, timed  # (benchmarks/ is the script's folder)

from models.prism import build_storm_model, from_storm, rmin_formula
from models.solvers import bellman_residual, solve

#: Storm's methods raced (MinMaxMethod name, label, forced sound).
STORM_RACE = (("VALUE_ITERATION", "value iteration", False), ("TOPOLOGICAL", "topological", False),
              ("POLICY_ITERATION", "policy iteration", False),
              ("OPTIMISTIC_VALUE_ITERATION", "optimistic value iteration", True),
              ("INTERVAL_ITERATION", "interval iteration", True),
              ("SOUND_VALUE_ITERATION", "sound value iteration", True))

#: (file in stormpy/examples/files/mdp, goal label, reward model or None, constants, states measured here). The
#: states let --prism-max skip a case before building it.
CASES = (
    ("leader4.nm", "elected", "rounds", "", 3_172),
    ("coin2.nm", "finished", "steps", "K=16", 2_064),
    ("coin2.nm", "finished", "steps", "K=64", 8_208),
    ("coin2.nm", "finished", "steps", "K=128", 16_400),
    ("csma2_2.nm", "all_delivered", "time", "lambda=300", 9_138),
    ("csma2_2.nm", "all_delivered", "time", "lambda=1000", 28_738),
    ("firewire.nm", "elected", "time", "delay=8,fast=0.5", 12_488),
    ("firewire.nm", "elected", "time", "delay=36,fast=0.5", 212_268),
    ("firewire.nm", "elected", "time", "delay=60,fast=0.5", 775_426),
    ("firewire.nm", "elected", "time", "delay=100,fast=0.5", 3_900_000),
    ("slipgrid.nm", "goal", None, "N=100,M=100", 10_000),
    ("slipgrid.nm", "goal", None, "N=316,M=316", 99_856),
    ("slipgrid.nm", "goal", None, "N=1000,M=1000", 1_000_000),
)


def example(name: str) -> str:
    """Path of a model in stormpy's shipped examples."""
    import stormpy.examples.files as f

    return os.path.join(os.path.dirname(f.__file__), "files", "mdp", name)


def with_open_constants(path: str, constants: str) -> str:
    """A temporary copy of the PRISM file in which every constant named in ``constants`` that the file defines
    (``const int N = 4;``) is left undefined (``const int N;``), so that ``constants`` can give it; else ``path``."""
    names = [kv.split("=")[0].strip() for kv in constants.split(",") if kv.strip()]
    text = Path(path).read_text()
    changed = False
    for name in names:
        text, k = re.subn(rf"^(\s*const\s+(?:int|double|bool)\s+{re.escape(name)})\s*=\s*[^;]+;", r"\1;", text,
                          flags=re.M)
        changed |= k > 0
    if not changed:
        return path
    fd, out = tempfile.mkstemp(suffix=".nm", prefix=Path(path).stem + "-")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return out


def storm_reference(path: str, constants: str, prop_text: str, smodel, n: int, exact_max: int):
    """Storm's exact values (``n <= exact_max``: the model rebuilt with rationals) or its sound ones, and which."""
    import stormpy
    from stormpy import environments as senv

    if n <= exact_max:
        program = stormpy.parse_prism_program(path, prism_compatibility=True)
        if constants:
            program, _ = stormpy.instantiate_constants(program, constants)
        program = program.substitute_constants()
        prop = stormpy.parse_properties(prop_text, program)[0]
        exact = stormpy.build_model[stormpy.Rational](program, [prop])
        if int(exact.nr_states) == n:
            res = stormpy.model_checking(exact, prop, environment=senv.exact())
            return np.array([float(v) for v in res.get_value_vector()], dtype=float), "Storm exact (rational)"
    prop = stormpy.parse_properties(prop_text)[0]
    res = stormpy.model_checking(smodel, prop, environment=senv.sound())
    return np.array(res.get_value_vector(), dtype=float), "Storm sound (1e-6 relative)"


def rel_err(J: np.ndarray, ref: np.ndarray) -> float:
    """``max |J - ref| / (1 + |ref|)`` over finite states; inf where they disagree on which states are finite."""
    if not np.array_equal(np.isinf(J), np.isinf(ref)):
        return math.inf
    fin = np.isfinite(ref)
    return float(np.max(np.abs(J[fin] - ref[fin]) / (1.0 + np.abs(ref[fin])), initial=0.0))


#: What the first of our calls does that the others do not (its time is shown apart).
FIRST_CALL = ("Ours, first call: the first solve of a model with disabled actions also groups the model's rows by "
              "state (one pass over its n_states x n_actions rows, most of them empty) and keeps that layout on the "
              "model for its later solves; Storm builds its row-grouped matrix once, with the model, outside its "
              "timed calls. Every other step (graph search, ordering, sweeps, residual) runs in every call.")


def run_case(case, args, skips: dict) -> dict:
    """One case: build, import, our solve, Storm's race, the reference check."""
    import stormpy

    name, goal, reward, constants, _ = case
    path = with_open_constants(example(name), constants)
    built, t_build = timed(lambda: build_storm_model(path, constants=constants))
    program, smodel = built
    model, t_import = timed(lambda: from_storm(program, smodel, goal=goal, reward=reward, source=name,
                                               constants=constants))
    n = model.n_states
    prop_text = rmin_formula(goal, reward)
    calls = [timed(lambda: solve(model)) for _ in range(args.repeat)]  # the first one apart: see FIRST_CALL
    res, ours, first = calls[-1][0], min(t for _, t in calls), calls[0][1]
    residual = bellman_residual(model, res.J)
    prop = stormpy.parse_properties(prop_text)[0]
    storm = storm_race(smodel, prop, args.repeat, args.storm_timeout, skips.setdefault(name, set()), STORM_RACE)
    ref, ref_kind = storm_reference(path, constants, prop_text, smodel, n, args.exact_max)
    times = {k: v for k, v in storm.items() if not k.startswith("_")}
    numeric = {k: v for k, v in times.items() if isinstance(v, float)}
    best = min(numeric, key=numeric.get) if numeric else None
    init = model.meta.get("initial")
    row = dict(case=f"{name} {constants}".strip(), file=name, constants=constants, n=n,
               choices=int(smodel.nr_choices), entries=int(smodel.transition_matrix.nr_entries), build_s=t_build,
               import_s=t_import, ours_s=ours, ours_first_s=first, our_method=res.method, residual=residual, storm=times,
               storm_best=best, ratio=(numeric[best] / ours) if best else math.nan, reference=ref_kind,
               err_vs_reference=rel_err(res.J, ref),
               storm_best_err=rel_err(storm["_J"], ref) if storm["_J"] is not None else math.nan,
               J_initial=float(res.J[init]) if np.ndim(init) == 0 and init is not None else None)
    if path != example(name):
        os.unlink(path)
    return row


def prism_result(args, argv, result_cls):
    """The family's Result (see the module docstring)."""
    cases = [c for c in CASES if c[4] <= args.prism_max]
    if args.quick:
        cases = [c for c in cases if c[4] <= 20_000]
    rows, skips = [], {}
    for case in cases:
        rows.append(run_case(case, args, skips))
        x = rows[-1]
        print(f"# {x['case']}: {x['n']:,} states, ours {x['ours_s']:.4f} s, Storm best {x['storm_best']} "
              f"{x['ratio']:.2f}x", flush=True)
    r = result_cls(args.result_name or "bench_ssp_prism", "benchmarks/bench_ssp.py", argv,
                   {"family": "prism", "cases": [f"{c[0]} {c[3]}".strip() for c in cases], "repeat": args.repeat,
                    "storm_timeout_s": args.storm_timeout, "exact_max": args.exact_max, "prism_max": args.prism_max,
                    "timing": f"wall clock (time.perf_counter) of the solve call alone, best of {args.repeat} calls "
                              "for ours and for each Storm method; Storm's model built once per model (shown apart, "
                              "with our import); each Storm method in a forked process sharing the built model"},
                   provisional=args.quick)
    labels = [label for _, label, _ in STORM_RACE]
    r.table("Storm's shipped MDPs: one solve call, best of the repeats, in seconds",
            ["model", "states", "choices", "build [s]", "import [s]", "ours", "ours, first call", "our method", *labels,
             "Storm best / ours", "residual", "J vs reference", "reference"],
            [[x["case"], f"{x['n']:,}", f"{x['choices']:,}", f"{x['build_s']:.2f}", f"{x['import_s']:.2f}",
              f"{x['ours_s']:.4f}", f"{x['ours_first_s']:.4f}", x["our_method"],
              *[(f"{x['storm'][k]:.4f}" if isinstance(x["storm"].get(k), float) else str(x["storm"].get(k, "-")))
                for k in labels],
              f"{x['ratio']:.2f}x ({x['storm_best']})", f"{x['residual']:.1e}", f"{x['err_vs_reference']:.1e}",
              x["reference"]] for x in rows])
    r.figures = {"rows": rows}
    for x in rows:
        where = f"{x['case']}, {x['n']:,} states"
        r.target(f"Bellman residual of our J <= 1e-9 ({where})", x["residual"], "<=", 1e-9)
        r.target(f"our J within 1e-6 (relative) of {x['reference']} ({where})", x["err_vs_reference"], "<=", 1e-6)
        if x["n"] >= 100_000:
            r.target(f"at least 3x faster than Storm's best method ({where})", x["ratio"], ">=", 3.0, unit="x",
                     note=f"Storm's best: {x['storm_best']}")
        elif x["n"] > 10_000:
            r.target(f"never slower than Storm's best method above 1e4 states ({where})", x["ratio"], ">=", 1.0,
                     unit="x", note=f"Storm's best: {x['storm_best']}")
    r.note(r.settings["timing"] + ".")
    r.note(FIRST_CALL)
    r.note("Storm's methods at their default precision (1e-6 relative; the sound ones forced sound). A method stopped "
           f"after {args.storm_timeout:g} s on a model is not run on the larger instances of the same file.")
    return r
