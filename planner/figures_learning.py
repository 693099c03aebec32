"""Fig. 3 of the paper: episodes to convergence, full space against reduced space."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from models.figures import save_png

__all__ = ["plot_fig3", "plot_ratio_vs_n"]


def plot_fig3(result, path, *, title: str | None = None) -> Path:
    """Scatter of a :class:`~planner.learning.study.LearningStudyResult` (log-log, one point per run).

    Horizontal: episodes of the reduced-space learner; vertical: of the full-space
    learner. Guides mark ratios 3 (the state-count ratio), 30 and 400 (the
    paper's range). Runs where either side did not converge are left out (counted
    in the legend).

    Parameters
    ----------
    result : LearningStudyResult
    path : str or Path
        PNG to write (parent folders are created).
    title : str, optional

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.asarray(result.episodes_full, dtype=float)
    r = np.asarray(result.episodes_reduced, dtype=float)
    ok = (f > 0) & (r > 0)
    s = result.settings
    fig, ax = plt.subplots(figsize=(5.2, 4.6), dpi=120)
    ax.scatter(r[ok], f[ok], s=12, alpha=0.6, color="tab:blue", edgecolors="none",
               label=f"{int(ok.sum())} runs" + (f" ({int((~ok).sum())} not converged)" if (~ok).any() else ""))
    if ok.any():
        x_lo, x_hi = _decade(r[ok].min() / 2, r[ok].max() * 2)
        y_lo, y_hi = _decade(f[ok].min() / 2, f[ok].max() * 3)
        xs = np.geomspace(min(x_lo, y_lo), max(x_hi, y_hi), 2)
        if 3 * x_hi > y_lo:  # only when the guide crosses the plotted range
            ax.plot(xs, 3 * xs, ":", color="0.4", lw=0.9, label="ratio 3 (state count)")
        ax.plot(xs, 30 * xs, "--", color="0.55", lw=0.9, label="ratio 30 and 400 (paper)")
        ax.plot(xs, 400 * xs, "--", color="0.55", lw=0.9)
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(y_lo, y_hi)
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import NullFormatter

    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.yaxis.set_minor_formatter(NullFormatter())
    keep = "".join(k.lstrip("i") for k in s.get("keep", ("ix", "iy")))
    ax.set_xlabel(f"episodes, reduced space Q_{keep} ({s.get('reduced', '')})")
    ax.set_ylabel("episodes, full space Q_xyz")
    st = result.ratio
    crit = s.get("criterion", "")
    if crit == "value":
        crit = f"value, tol {s.get('tol')}"
    ax.set_title(title or (f"{s.get('learner', 'q')}-learner, eps {s.get('epsilon')}, {crit}\n"
                           f"ratio min {st['min']:.0f}, median {st['median']:.0f}, mean {st['mean']:.0f}, "
                           f"max {st['max']:.0f}"), fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(True, which="major", alpha=0.3)
    return save_png(fig, path, dpi=120)  # atomically: a full disk leaves no half-written PNG


def _decade(lo: float, hi: float) -> tuple[float, float]:
    """Widen ``[lo, hi]`` geometrically about its centre to span at least one decade."""
    lo, hi = max(lo, 0.5), max(hi, 1.0)
    if hi / lo < 10:
        c = np.sqrt(lo * hi)
        lo, hi = max(c / np.sqrt(10), 0.5), c * np.sqrt(10)
    return lo, hi


def plot_ratio_vs_n(result, path, *, title: str | None = None, mark: float = 30.0) -> Path:
    """The SCARA 9-D / 4-D episode ratio against the state ratio ``N`` (:func:`planner.paper.scara_study.scara_n_study`).

    Per reduced reading: the median ratio over the runs (markers, line) and its range (min to max, bars),
    with the line ratio = ``N`` (the paper's "more than N times") and the paper's "about 30" (dashed).

    Parameters
    ----------
    result : ScaraNStudyResult
    path : str or Path
        PNG to write (parent folders are created).
    title : str, optional
    mark : float
        The paper's ratio (default 30).

    Returns
    -------
    Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(result.rows, key=lambda r: r["state_ratio"])
    fig, ax = plt.subplots(figsize=(5.4, 4.4), dpi=120)
    n = np.array([r["state_ratio"] for r in rows], dtype=float)
    styles = {"separate": ("tab:blue", "o"), "derived": ("tab:orange", "s")}
    shift = {"separate": 0.985, "derived": 1.015}
    for reading in result.settings.get("readings", ("separate",)):
        st = [r["ratio"].get(reading, {}) for r in rows]
        ok = np.array([s.get("n", 0) > 0 for s in st])
        if not ok.any():
            continue
        med = np.array([s["median"] for s, k in zip(st, ok) if k])
        lo = np.array([s["min"] for s, k in zip(st, ok) if k])
        hi = np.array([s["max"] for s, k in zip(st, ok) if k])
        color, marker = styles.get(reading, ("0.3", "^"))
        x = n[ok] * shift.get(reading, 1.0)
        ax.errorbar(x, med, yerr=np.vstack([med - lo, hi - med]), fmt=marker + "-", color=color, ms=5, lw=1.0,
                    capsize=3, label=f"median and range, reduced {reading}")
    xs = np.array([max(1.0, n.min() / 1.3), n.max() * 1.3]) if n.size else np.array([1.0, 10.0])
    ax.plot(xs, xs, ":", color="0.3", lw=1.0, label="ratio = N")
    ax.axhline(mark, ls="--", color="0.55", lw=0.9, label=f"paper: about {mark:g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(NullFormatter())
    ax.set_xticks(sorted({float(v) for v in n}) or [1.0])
    y_lo, y_hi = ax.get_ylim()
    ax.set_yticks([v for v in (1, 2, 3, 5, 10, 20, 30, 50, 100, 200, 300, 500, 1000) if y_lo <= v <= y_hi])
    ax.set_ylim(y_lo, y_hi)
    ax.set_xlabel("state ratio N = states 9-D / cells 4-D")
    ax.set_ylabel("episodes 9-D / episodes 4-D")
    levels = ", ".join(str(r["levels"]) for r in rows)
    ax.set_title(title or f"SCARA Q-learning ratio against N (alpha levels {levels})", fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    return save_png(fig, path)
