"""``stmplan figures --model MODEL --out DIR``: regenerate the SCARA figures (Figs. 6, 7, 8) and Fig. 3."""

from __future__ import annotations

from pathlib import Path

from models.errors import StmplanError
from planner.api import Planner
from planner.commands import COMMANDS
from planner.figures_learning import plot_fig3
from planner.learning.study import LearningStudyOptions, learning_study
from planner.paper.stages import scara_figures

__all__ = ["register", "run"]

FIGURES = ("fig3", "fig6", "fig7", "fig8")


def register(subparsers, argv=()) -> None:
    p = subparsers.add_parser("figures", help=COMMANDS["figures"])
    p.add_argument("--model", required=True, help="SCARA model file (.npz) from `stmplan extract scara`")
    p.add_argument("--out", default="figures", help="output folder (default figures)")
    p.add_argument("--only", action="append", choices=FIGURES, help="only these figures (repeatable)")
    p.add_argument("--maze-runs", type=int, default=200, help="paired runs of the maze study for Fig. 3 (default 200)")
    p.add_argument("--no-refine", action="store_true", help="no refined path overlay on Figs. 7 and 8")
    p.add_argument("--seed", type=int, default=0, help="seed of the maze study (default 0)")
    p.set_defaults(func=run)


def run(args) -> int:
    names = tuple(args.only) if args.only else FIGURES
    out = Path(args.out)
    if args.maze_runs < 1:
        raise StmplanError(f"--maze-runs must be >= 1, got {args.maze_runs}")
    written = []
    scara = tuple(n for n in names if n != "fig3")
    if scara:
        planner = Planner.from_file(args.model)
        if "config" not in planner.model.meta:
            raise StmplanError(f"{args.model} is not a SCARA model (no plant configuration in its meta)")
        res = scara_figures(planner, out, refine=not args.no_refine, names=scara)
        for name in scara:
            written.append(res["paths"][name])
            if name in res:
                ex = res[name]["execution"]
                print(f"{name}: planned {res[name]['plan'].steps} steps, executed in Drake {ex.steps} steps "
                      f"({ex.reason})")
    if "fig3" in names:
        study = learning_study(LearningStudyOptions(runs=args.maze_runs, seed=args.seed))
        written.append(plot_fig3(study, out / "fig3_maze_qlearning.png"))
    for p in written:
        print(f"wrote {p}")
    return 0
