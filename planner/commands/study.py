"""``stmplan study``: the acceleration study of section III.F.

``stmplan study maze --runs 200 --seed 0 --epsilon 0.1 --criterion value --tol 0.5 --reduced separate --plot fig3.png``
runs paired learners (full against reduced space) and prints the ratio statistics;
``stmplan study maze-vi`` counts value-iteration backups to ``J*`` in both spaces;
``stmplan study scara --model MODEL --runs 20 --reduced separate --plot scara_study.png`` runs the
SCARA study of section IV.C (9-D against ``--keep``, default ``x,y,fx,fy``) on an extracted model file;
``stmplan study scara-n --levels 3,5,7,9,13 --runs R --seed S --plot ratio_n.png`` runs it against the state
ratio ``N`` (one K = 1 model per alpha level count, cached).
"""

from __future__ import annotations

import json
import sys

from models.errors import StmplanError
from models.io import load_model
from models.scara.figures import plot_scara_study
from planner.commands import COMMANDS
from planner.figures_learning import plot_fig3, plot_ratio_vs_n
from planner.learning.qlearning import QLearningOptions
from planner.learning.study import LearningStudyOptions, learning_study, maze_vi_study
from planner.paper.scara_study import ScaraNStudyOptions, ScaraStudyOptions, scara_n_study, scara_study

__all__ = ["register", "run_maze", "run_maze_vi", "run_scara", "run_scara_n"]


def register(subparsers, argv=()) -> None:
    """Add ``study maze``, ``study maze-vi`` and ``study scara``."""
    p = subparsers.add_parser("study", help=COMMANDS["study"])
    sub = p.add_subparsers(dest="study", metavar="STUDY")
    sub.required = True

    m = sub.add_parser("maze", help="paired learning runs on the paper's maze, full vs reduced space")
    m.add_argument("--runs", type=int, default=200, help="paired runs (default 200)")
    m.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    m.add_argument("--epsilon", type=float, default=0.1, help="exploration probability (default 0.1)")
    m.add_argument("--criterion", choices=("policy", "value"), default="value",
                   help="convergence criterion (default value)")
    m.add_argument("--tol", type=float, default=0.5, help="tolerance of the value criterion (default 0.5)")
    m.add_argument("--reduced", choices=("derived", "separate"), default="separate",
                   help="reading of the reduced-space learner (default separate)")
    m.add_argument("--learner", choices=("q", "model"), default="q", help="Q-learning or the model-based learner")
    m.add_argument("--hold", type=int, default=1000,
                   help="episodes the criterion must keep holding before a run stops (default 1000)")
    m.add_argument("--max-episodes", type=int, default=1_000_000, help="cap on episodes per run")
    m.add_argument("--workers", type=int, default=None, help="worker processes (default: cores, at most runs)")
    m.add_argument("--json", action="store_true", help="print the full result as JSON")
    m.add_argument("--plot", metavar="PATH", default=None, help="write Fig. 3 (PNG) to PATH")
    m.set_defaults(func=run_maze)

    v = sub.add_parser("maze-vi", help="value-iteration backups to J*, full vs reduced maze")
    v.add_argument("--seed", type=int, default=0, help="seed of the random Gauss-Seidel orders (default 0)")
    v.add_argument("--orders", type=int, default=20, help="random orders averaged (default 20)")
    v.add_argument("--J0", type=float, default=100.0, help="initial cost-to-go (default 100, the paper's J0; inf allowed)")
    v.add_argument("--json", action="store_true", help="print the result as JSON")
    v.set_defaults(func=run_maze_vi)

    d = ScaraStudyOptions()
    s = sub.add_parser("scara", help="paired Q-learning runs on an extracted SCARA model, 9-D vs reduced space")
    s.add_argument("--model", required=True, metavar="MODEL", help="model file (stmplan extract)")
    s.add_argument("--runs", type=int, default=d.runs, help=f"paired runs (default {d.runs})")
    s.add_argument("--seed", type=int, default=d.seed, help=f"root seed (default {d.seed})")
    s.add_argument("--epsilon", type=float, default=d.epsilon, help=f"exploration probability (default {d.epsilon})")
    s.add_argument("--criterion", choices=("policy", "value"), default=d.criterion,
                   help=f"convergence criterion (default {d.criterion})")
    s.add_argument("--tol", type=float, default=d.tol, help=f"tolerance of the value criterion (default {d.tol})")
    s.add_argument("--reduced", choices=("derived", "separate"), default=d.reduced,
                   help=f"reading of the reduced-space learner (default {d.reduced})")
    s.add_argument("--keep", default=",".join(d.keep),
                   help=f"coordinates of the reduced space, comma-separated (default {','.join(d.keep)})")
    s.add_argument("--gamma", type=float, default=d.gamma, help=f"learning rate (default {d.gamma}, the paper's)")
    s.add_argument("--alpha", type=float, default=d.alpha, help=f"discount rate (default {d.alpha}, the paper's)")
    s.add_argument("--q0", type=float, default=d.q0, help=f"initial Q (default {d.q0:g}, the paper's)")
    s.add_argument("--hold", type=int, default=d.hold,
                   help=f"episodes the criterion must keep holding before a run stops (default {d.hold})")
    s.add_argument("--max-episodes", type=int, default=d.max_episodes,
                   help=f"cap on episodes per run (default {d.max_episodes})")
    s.add_argument("--max-steps", type=int, default=d.max_steps, help=f"cap on steps per episode (default {d.max_steps})")
    s.add_argument("--workers", type=int, default=None, help="worker processes (default: cores, at most runs)")
    s.add_argument("--json", action="store_true", help="print the full result as JSON")
    s.add_argument("--plot", metavar="PATH", default=None, help="write the 9-D vs reduced scatter (PNG) to PATH")
    s.set_defaults(func=run_scara)

    n = sub.add_parser("scara-n", help="the SCARA 9-D / 4-D ratio against the state ratio N (alpha level counts)")
    n.add_argument("--levels", default="3,5,7,9,13",
                   help="alpha level counts, comma-separated (default 3,5,7,9,13; 7 is the default model)")
    n.add_argument("--runs", type=int, default=d.runs, help=f"paired runs per level count and reading (default {d.runs})")
    n.add_argument("--seed", type=int, default=d.seed, help=f"root seed of extraction and learning (default {d.seed})")
    n.add_argument("--epsilon", type=float, default=d.epsilon, help=f"exploration probability (default {d.epsilon})")
    n.add_argument("--readings", default="separate,derived",
                   help="reduced readings, comma-separated (default separate,derived)")
    n.add_argument("--max-episodes", type=int, default=d.max_episodes,
                   help=f"cap on episodes per run (default {d.max_episodes})")
    n.add_argument("--cache-dir", default=None, help="extraction cache (default: stmplan's cache directory)")
    n.add_argument("--workers", type=int, default=None, help="worker processes (default: cores)")
    n.add_argument("--json", action="store_true", help="print the rows as JSON")
    n.add_argument("--plot", metavar="PATH", default=None, help="write the ratio against N (PNG) to PATH")
    n.set_defaults(func=run_scara_n)


def run_maze(args) -> int:
    """Run the paired study and print it."""

    q = QLearningOptions(epsilon=args.epsilon, criterion=args.criterion, tol=args.tol, hold=args.hold,
                         max_episodes=args.max_episodes)
    opts = LearningStudyOptions(runs=args.runs, seed=args.seed, reduced=args.reduced, learner=args.learner, q=q,
                                workers=args.workers)
    res = learning_study(opts)
    if args.plot:
        plot_fig3(res, args.plot)
    if args.json:
        json.dump(res.to_json(), sys.stdout)
        sys.stdout.write("\n")
        return 0
    st = res.ratio
    crit = args.criterion + (f" (tol {args.tol})" if args.criterion == "value" else "")
    print(f"maze study: {args.runs} paired runs, seed {args.seed}, learner {args.learner}, epsilon {args.epsilon}, "
          f"criterion {crit}, reduced {args.reduced}")
    nf = sum(e < 0 for e in res.episodes_full)
    nr = sum(e < 0 for e in res.episodes_reduced)
    print(f"episodes full:    median {_median(res.episodes_full)}   ({nf} not converged)")
    print(f"episodes reduced: median {_median(res.episodes_reduced)}   ({nr} not converged)")
    print(f"ratio full/reduced over {st['n']} runs: min {st['min']:.1f}  median {st['median']:.1f}  "
          f"mean {st['mean']:.1f}  max {st['max']:.1f}")
    print(f"truncated episodes: full {res.truncated['full']}, reduced {res.truncated['reduced']}; "
          f"wall time {res.seconds:.2f} s")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def run_scara(args) -> int:
    """Run the paired SCARA study on a model file and print it."""

    keep = tuple(k.strip() for k in args.keep.split(",") if k.strip())
    if not keep:
        raise StmplanError(f"--keep needs at least one coordinate name, got {args.keep!r}")
    if len(set(keep)) != len(keep):
        raise StmplanError(f"--keep names a coordinate twice: {args.keep!r}")
    if args.workers is not None and args.workers < 1:
        raise StmplanError(f"--workers must be >= 1, got {args.workers}")
    opts = ScaraStudyOptions(runs=args.runs, seed=args.seed, gamma=args.gamma, alpha=args.alpha, q0=args.q0,
                             epsilon=args.epsilon, criterion=args.criterion, tol=args.tol, reduced=args.reduced,
                             keep=keep, hold=args.hold, max_episodes=args.max_episodes, max_steps=args.max_steps,
                             workers=args.workers)
    model = load_model(args.model)
    missing = [k for k in keep if k not in model.coordinate_names]
    if missing:
        raise StmplanError(f"--keep names coordinate(s) {missing} that {args.model} does not have; its coordinates "
                         f"are {list(model.coordinate_names)}")
    res = scara_study(model, opts)
    if args.plot:
        plot_scara_study(res, args.plot)
    if args.json:
        out = res.to_json()
        out["model"] = str(args.model)
        out["truncated"] = dict(res.study.truncated)
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0
    st = res.ratio
    crit = args.criterion + (f" (tol {args.tol})" if args.criterion == "value" else "")
    print(f"scara study on {args.model}: {args.runs} paired runs, seed {args.seed}, epsilon {args.epsilon}, "
          f"criterion {crit}, reduced {args.reduced} over ({', '.join(keep)}); gamma {args.gamma}, "
          f"alpha {args.alpha}, Q0 {args.q0:g}")
    nf = sum(e < 0 for e in res.episodes_full)
    nr = sum(e < 0 for e in res.episodes_reduced)
    print(f"episodes full:    median {_median(res.episodes_full)}   ({nf} not converged; {res.n_states_full} states)")
    print(f"episodes reduced: median {_median(res.episodes_reduced)}   ({nr} not converged; "
          f"{res.n_states_reduced} cells)")
    if st.get("n", 0):
        print(f"ratio full/reduced over {st['n']} runs: min {st['min']:.1f}  median {st['median']:.1f}  "
              f"mean {st['mean']:.1f}  max {st['max']:.1f}")
    else:
        print("ratio full/reduced: no run converged in both spaces")
    tr = res.study.truncated
    print(f"truncated episodes: full {tr.get('full', 0)}, reduced {tr.get('reduced', 0)}; wall time {res.seconds:.2f} s")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _median(xs) -> str:
    ok = sorted(x for x in xs if x > 0)
    if not ok:
        return "-"
    n = len(ok)
    return f"{ok[n // 2]}" if n % 2 else f"{(ok[n // 2 - 1] + ok[n // 2]) / 2:g}"


def run_maze_vi(args) -> int:
    """Count value-iteration backups and print them."""

    if args.orders < 1:
        raise StmplanError(f"--orders must be >= 1, got {args.orders}")
    res = maze_vi_study(seed=args.seed, orders=args.orders, J0=args.J0)
    if args.json:
        json.dump(res, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"value iteration to J* on the paper's maze ({res['n_full']} vs {res['n_reduced']} live states, "
          f"from J0 = {res['J0']:g}); random order: mean of {args.orders} orders")
    print(f"{'sweep':<22}{'sweeps full':>12}{'reduced':>9}{'backups full':>14}{'reduced':>9}{'ratio':>7}"
          f"{'exact full':>12}{'reduced':>9}{'ratio':>7}")
    for r in res["rows"]:
        print(f"{r['sweep']:<22}{r['sweeps_full']:>12g}{r['sweeps_reduced']:>9g}{r['backups_full']:>14g}"
              f"{r['backups_reduced']:>9g}{r['ratio']:>7.2f}{r['exact_full']:>12g}{r['exact_reduced']:>9g}"
              f"{r['ratio_exact']:>7.2f}")
    print("backups = whole sweeps x live states (models.solvers.value_iteration, stop_at=J*); exact = in-place "
          "sweeps counted up to the backup that completes J*")
    return 0


def _int_list(text: str, flag: str) -> tuple[int, ...]:
    try:
        out = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise StmplanError(f"{flag} must be comma-separated integers, got {text!r}") from None
    if not out:
        raise StmplanError(f"{flag} needs at least one value, got {text!r}")
    return out


def run_scara_n(args) -> int:
    """Run the ratio-against-N study and print its rows."""

    if args.runs < 1:
        raise StmplanError(f"--runs must be >= 1, got {args.runs}")
    if args.workers is not None and args.workers < 1:
        raise StmplanError(f"--workers must be >= 1, got {args.workers}")
    readings = tuple(t.strip() for t in args.readings.split(",") if t.strip())
    study = ScaraStudyOptions(runs=args.runs, seed=args.seed, epsilon=args.epsilon, max_episodes=args.max_episodes,
                              workers=args.workers)
    opts = ScaraNStudyOptions(levels=_int_list(args.levels, "--levels"), study=study, readings=readings,
                              cache_dir=args.cache_dir, workers=args.workers)
    res = scara_n_study(opts)
    if args.plot:
        plot_ratio_vs_n(res, args.plot)
    if args.json:
        out = res.to_json()
        out["crossing"] = {r: res.crossing(r) for r in readings}
        if args.plot:
            out["plot"] = str(args.plot)
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0
    print(f"scara-n study: alpha levels {list(opts.levels)}, {args.runs} paired runs each, seed {args.seed}, "
          f"epsilon {args.epsilon}, readings {list(readings)}")
    head = f"{'levels':>6}  {'n_full':>6}  {'n_red':>5}  {'N':>6}  {'reduce keeps':<14}"
    print(head + "".join(f"  {r + ' median [min, max] (n)':<34}" for r in readings))
    for row in res.rows:
        red = row["reduction"]
        line = (f"{row['levels']:>6}  {row['n_full']:>6}  {row['n_reduced']:>5}  {row['state_ratio']:>6.2f}  "
                f"{','.join(red['kept']) + (' (unverified)' if red['verified'] is False else ''):<14}")
        for r in readings:
            st = row["ratio"][r]
            cell = (f"{st['median']:.1f} [{st['min']:.1f}, {st['max']:.1f}] ({st['n']})" if st.get("n")
                    else "no run converged in both")
            line += f"  {cell:<34}"
        print(line)
    for r in readings:
        c = res.crossing(r)
        if c["crosses"]:
            print(f"{r}: the median ratio reaches {c['mark']:g} at N = {c['state_ratio']:.2f} (median {c['median']:.1f})")
        else:
            big = c["largest_median"]
            print(f"{r}: the median ratio never reaches {c['mark']:g}"
                  + (f" (largest median {big:.1f})" if big is not None else ""))
    if args.plot:
        print(f"plot written to {args.plot}")
    print(f"wall time {res.seconds:.1f} s")
    return 0
