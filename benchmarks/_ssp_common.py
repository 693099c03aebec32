"""What the families of ``benchmarks/bench_ssp.py`` share: timing, peak memory, errors, Storm's methods.

Imported by ``bench_ssp.py`` and its family modules (``_ssp_prism.py``, ``_ssp_vertices.py``,
``_ssp_startup.py``); stormpy is imported inside the functions that call it.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import time

import numpy as np

#: (MinMaxMethod or None for Storm's default environment, name, sound). Rational search is left out: it refuses
#: double precision; linear programming runs only up to --storm-lp-max states.
STORM_METHODS = ((None, "storm default environment", False),
                 ("VALUE_ITERATION", "storm value iteration", False),
                 ("TOPOLOGICAL", "storm topological", False),
                 ("POLICY_ITERATION", "storm policy iteration", False),
                 ("LINEAR_PROGRAMMING", "storm linear programming", False),
                 ("OPTIMISTIC_VALUE_ITERATION", "storm optimistic value iteration", True),
                 ("INTERVAL_ITERATION", "storm interval iteration", True),
                 ("SOUND_VALUE_ITERATION", "storm sound value iteration", True))
STORM_SOUND = tuple(name for m, name, sound in STORM_METHODS if sound)


def timed(fn, repeat: int = 1):
    best, out = math.inf, None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return out, best


class PeakRSS:
    """Largest resident-set size growth while the block runs (sampled every 2 ms from /proc/self/statm)."""

    def __enter__(self):
        import threading

        self.page = os.sysconf("SC_PAGE_SIZE")
        self.base = self.peak = self._rss()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _rss(self) -> int:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * self.page
        except OSError:
            return 0

    def _run(self):
        while not self._stop.wait(0.002):
            self.peak = max(self.peak, self._rss())

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, self._rss())
        self.growth = self.peak - self.base


def model_bytes(model) -> int:
    P = model.P
    return int(P.data.nbytes + P.indices.nbytes + P.indptr.nbytes + model.cost.nbytes + model.terminal.nbytes)


def max_err(J, ref) -> float:
    J, ref = np.asarray(J, float), np.asarray(ref, float)
    if not np.array_equal(np.isinf(J), np.isinf(ref)):
        return math.inf
    fin = np.isfinite(ref)
    return float(np.max(np.abs(J[fin] - ref[fin]), initial=0.0))


def storm_env(mdp, method: str | None, max_iterations: int | None = None):
    """Storm's environment for one method (its default environment for ``None``); sound methods forced sound.

    ``max_iterations`` caps Storm's iterations: interval and sound value iteration never stop on a model with a
    cost-free cycle that avoids the goal (their upper bound only decays geometrically).
    """
    from stormpy import environments as senv

    if method is None:
        env = senv.default(mdp)
    else:
        env = senv.Environment()
        env.solver().min_max().method = getattr(senv.MinMaxMethod, method)
        if method in ("OPTIMISTIC_VALUE_ITERATION", "INTERVAL_ITERATION", "SOUND_VALUE_ITERATION"):
            env.solver().force_soundness = True
    if max_iterations is not None:
        env.solver().min_max().maximal_number_of_iterations = int(max_iterations)
    return env


def _storm_child(conn, smodel, prop, method: str | None, repeat: int) -> None:
    """In a forked process sharing ``smodel``: the best of ``repeat`` calls of one Storm method (:func:`storm_env`)."""
    import stormpy

    env = storm_env(smodel, method)
    res, best = timed(lambda: stormpy.model_checking(smodel, prop, environment=env), repeat=repeat)
    conn.send((best, np.array(res.get_value_vector(), dtype=float)))
    conn.close()


def storm_race(smodel, prop, repeat: int, timeout: float, skip: set[str], methods) -> dict:
    """Every method of ``methods`` (``(MinMaxMethod name or None, label, sound)``, as :data:`STORM_METHODS`) not in
    ``skip``, each in a forked process of its own that shares the built model and is stopped after ``timeout``
    seconds (its label then joins ``skip``, so the larger instances do not run it again).

    Returns ``{label: seconds | "> T s" | "skipped"}`` with ``"_J"`` the values of the fastest method and ``"_Js"``
    every finished method's values.
    """
    ctx = mp.get_context("fork")  # the child shares the built model
    out, every, best = {}, {}, (math.inf, None)
    for method, label, _sound in methods:
        if label in skip:
            out[label] = "skipped"
            continue
        parent, child = ctx.Pipe(duplex=False)
        p = ctx.Process(target=_storm_child, args=(child, smodel, prop, method, repeat), daemon=True)
        p.start()
        child.close()
        if parent.poll(timeout):
            t, J = parent.recv()
            out[label], every[label] = t, J
            if t < best[0]:
                best = (t, J)
        else:
            out[label] = f"> {timeout:g} s"
            skip.add(label)
        p.kill()
        p.join()
    out["_J"], out["_Js"] = best[1], every
    return out
