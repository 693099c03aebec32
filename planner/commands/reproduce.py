"""``stmplan reproduce [--out DIR] [--quick] [--cache DIR]``: the paper end to end (the README's main job)."""

from __future__ import annotations

from pathlib import Path

from models.errors import StmplanError
from planner.commands import COMMANDS
from planner.paper.pipeline import ReproduceOptions, run_reproduce

__all__ = ["register", "run"]


def register(subparsers, argv=()) -> None:
    p = subparsers.add_parser("reproduce", help=COMMANDS["reproduce"])
    p.add_argument("--out", default="out", help="output folder (default out)")
    p.add_argument("--quick", action="store_true", help="small studies, no K=8 model (a smoke run)")
    p.add_argument("--cache", default=None, help="model cache folder (default $STMPLAN_CACHE or ~/.cache/stmplan)")
    p.add_argument("--seed", type=int, default=0, help="seed of sampling and studies (default 0)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--maze-runs", type=int, default=None, help="paired runs of the maze study (default 200, quick 40)")
    p.add_argument("--scara-runs", type=int, default=None, help="paired runs of the SCARA study (default 10, quick 4)")
    p.add_argument("--stat-samples", type=int, default=None,
                   help="K of the model for the statistical reduction (default 8, quick 0 = skip)")
    p.add_argument("--scara-n-levels", default=None,
                   help="alpha level counts of the ratio-against-N study, e.g. 3,7,13 (default 3,7,13; quick and "
                        "'none': skip)")
    p.add_argument("--no-refine", action="store_true", help="skip the CasADi refinement")
    p.add_argument("--no-progress", action="store_true", help="no extraction progress bar (implied when stderr is not a terminal)")
    p.set_defaults(func=run)


def run(args) -> int:

    for name in ("workers", "maze_runs", "scara_runs"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise StmplanError(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if args.stat_samples is not None and args.stat_samples < 0:
        raise StmplanError(f"--stat-samples must be >= 0, got {args.stat_samples}")
    levels = None
    if args.scara_n_levels is not None:
        text = args.scara_n_levels.strip().lower()
        try:
            levels = () if text in ("", "none") else tuple(int(v) for v in text.split(","))
        except ValueError:
            raise StmplanError(f"--scara-n-levels must be integers separated by commas, got {args.scara_n_levels!r}") \
                from None
        if any(n < 1 for n in levels):
            raise StmplanError(f"--scara-n-levels must be positive alpha level counts, got {args.scara_n_levels!r}")
    opts = ReproduceOptions(out=Path(args.out), quick=args.quick, cache_dir=Path(args.cache) if args.cache else None,
                            seed=args.seed, workers=args.workers, maze_runs=args.maze_runs,
                            scara_runs=args.scara_runs, stat_samples=args.stat_samples, scara_n_levels=levels,
                            refine=not args.no_refine,
                            progress=not args.no_progress, log=lambda s: print(s, flush=True))
    res = run_reproduce(opts)
    failed = res.get("failed_stages") or {}
    if failed:
        first, why = next(iter(failed.items()))
        raise StmplanError(f"{len(failed)} stage(s) failed ({', '.join(failed)}); {first}: {why[:300]}; "
                           f"{Path(args.out) / 'report.md'} shows their claims as 'differs' with the error")
    return 0
