r"""CasADi refinement of a discrete peg plan into one smooth, fast, collision-free joint trajectory.

Transcription (trapezoidal direct collocation, free final time)
----------------------------------------------------------------
``N`` equal intervals of length ``h = T / N``; decision variables are the knot states ``q_k, v_k``, the
knot accelerations ``a_k`` and torques ``tau_k`` (``k = 0..N``) and the duration ``T``. The torque is tied to
the motion by *inverse dynamics*, ``M(q_k) a_k + C(q_k, v_k) v_k - tau_k = 0`` (closed-form ``M`` and ``C v`` of
:mod:`models.scara.dynamics`; no ``M^-1`` anywhere), and the defects are the trapezoidal rule

    q_{k+1} - q_k = h/2 (v_k + v_{k+1}),      v_{k+1} - v_k = h/2 (a_k + a_{k+1}).

Cost: ``duration_weight * T + effort_weight * sum_k w_k h sum_i (tau_ki / tau_max_i)^2`` (trapezoid
weights ``w_k``, ``tau_max`` the *un*-derated limits), i.e. time plus normalised effort in seconds.

Constraints: rest at start and goal (``v_0 = v_N = 0``), ``q_0`` the start pose, the peg centre at the goal at
``t = T``; ``|tau_ki| <= (1 - derate) tau_max_i`` and ``|v_ki| <= (1 - derate) qdot_max_i`` at every knot (the
feed-forward is replayed with first-order hold, so it stays within the limits between knots); the elbow keeps
the sign of ``config.arm.elbow``; the hand orientation ``alpha = q1 + q2 + q3`` is either held fixed
(``alpha`` given) or free inside the grid's alpha range (``alpha=None``, the start then uses the nominal
alpha).

Clearance (no tunnelling)
-------------------------
Each wall rectangle, inflated by ``r + clearance_margin``, is kept out with one smooth constraint per wall and
per sample point: ``smax_k(x0 - px, px - x1, y0 - py, py - y1) - ln(4)/k >= 0`` where ``smax_k`` is the
log-sum-exp soft maximum with ``ln(4)/k = corner_smoothing``. Since ``smax_k - ln 4 / k <= max``, this
implies that the centre is outside the inflated box with *square* corners, which contains the true
(rounded) inflated wall: it is conservative, smooth and has a useful gradient inside a wall (a warm start
cutting a corner is pushed out). Sample points are every knot and every interval midpoint
(``q_{k+1/2} = (q_k + q_{k+1})/2 + h/8 (v_k - v_{k+1})``, the cubic Hermite midpoint, carried as its own
variable with that equality so that its clearance Hessian stays a 3x3 block: half the time per
iteration), and the peg may move
at most ``max_step`` per interval along each axis, so consecutive samples are about ``max_step / sqrt 2``
(6.4 mm at the default) apart, while the thinnest inflated wall of the default hole (a 4 mm lip) is 27 mm
wide: nothing can tunnel. Success is declared only after the clearance is re-measured with the exact
disc-rectangle distance on the cubic Hermite path resampled at 20 points per interval.

Distances in the constraints are in millimetres and velocities and accelerations are scaled by their limits
(IPOPT's tolerance in metres would allow 0.1 mm penetration; unscaled accelerations made it report local
infeasibility).

Warm start
----------
The waypoints (cell centres of the discrete plan, consecutive repeats dropped) are joined by straight
segments whose corners are rounded (Gaussian, 1 cm), traversed with the quintic rest-to-rest profile
``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``, and each knot is placed by closed-form inverse kinematics at the
start alpha, or, with a free alpha, at an alpha that moves from the start alpha to an end alpha by the same
quintic. Since ``tau`` scales as ``1/T^2`` along a fixed geometric path, the initial ``T`` is the smallest
that keeps the velocities and the median knot torque within the derated limits; with a free alpha the end
alpha is the one, among ``alpha_candidates`` spread over the grid's alpha range (and the start alpha), whose
profile allows the shortest such ``T`` (a few milliseconds of inverse kinematics, no NLP solve).

Why: the problem has several local minima that differ in how the hand turns. From (0.28, 0.28) the
alpha-held warm start led IPOPT (ours, and Drake's DirectCollocation with IPOPT) to a 0.368 s motion, while
SNOPT from the same guess found 0.345 s; the transcription was not the cause (Drake+IPOPT matched ours to
0.1 %). Warm starts whose alpha moves towards the low end of its range reach the 0.345 s basin, and the
shortest time-scaled warm start picks one of them; from (0.49, 0.28) it picks a profile towards the high end
and every guess tried reaches the same 0.325 s. ``benchmarks/bench_refine.py --guesses`` compares against
Drake+SNOPT and Drake+IPOPT from several guesses.

The NLP (symbolic graph, derivatives, IPOPT instance) is built once per ``(config, options)`` and cached;
start, goal and warm start change only numbers.

Example
-------
>>> from models.scara.refine import refine_path
>>> res = refine_path([(0.49, 0.28), (0.46, 0.31), (0.43, 0.31), (0.40, 0.34), (0.40, 0.37), (0.40, 0.40)])
>>> res.success, res.min_clearance > 0                                # doctest: +SKIP
(True, True)
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from models.errors import StmplanError
from models.interrupts import interrupts_kept
from models.jsonable import fields_json
from models.scara.config import ScaraConfig, wall_rectangles
from models.scara.kinematics import UnreachableError, inverse, mass_matrix, nominal_pose
from models.scara.replay import hermite_resample, peg_clearance, peg_positions
from models.scara.replay import replay_refinement as _validate

__all__ = [
    "RefineError",
    "RefineOptions",
    "RefineResult",
    "refine_path",
    "validate_in_drake",
    "warm_start",
    "WarmStart",
]


class RefineError(StmplanError):
    """A malformed refinement request (bad waypoints or options)."""


@dataclass(frozen=True)
class RefineOptions:
    """Options of :func:`refine_path` (defaults in brackets).

    Parameters
    ----------
    n_intervals : int
        Collocation intervals ``N`` [40].
    duration_weight : float
        Weight of the duration ``T`` in the cost [1.0].
    effort_weight : float
        Weight of ``integral sum_i (tau_i / tau_max_i)^2 dt`` in the cost [0.05].
    torque_limit : 3 floats
        ``tau_max`` per joint, N m [(1.0, 0.5, 0.1)].
    velocity_limit : 3 floats
        ``qdot_max`` per joint, rad/s [(3.0, 3.0, 6.0)].
    derate : float
        The optimiser may use only ``(1 - derate)`` of each limit, so a model error in replay has room [0.2].
    clearance_margin : float
        Peg surface to wall at every sample point, m [0.0015]; the slot leaves 4 mm each side.
    max_step : float
        Largest peg displacement per interval along x and along y, m [0.009].
    corner_smoothing : float
        ``ln(4)/k`` of the soft maximum, m [0.001] (how much the constraint rounds and tightens corners).
    duration : float or None
        Fixed duration, s; ``None`` [default] leaves ``T`` free in ``[min_duration, max_duration]``.
    min_duration, max_duration : float
        Bounds of a free ``T``, s [0.02, 10.0].
    max_iter : int
        IPOPT iteration limit [500].
    tol : float
        IPOPT tolerance [1e-6].
    ipopt_print_level : int
        IPOPT verbosity 0..12 [0].
    alpha_candidates : int
        Free alpha only: end alphas, evenly spread over the grid's alpha range, among which the warm start's
        alpha profile is chosen (module docstring) [15]; 1 keeps alpha at the start alpha.
    """

    n_intervals: int = 40
    duration_weight: float = 1.0
    effort_weight: float = 0.05
    torque_limit: tuple[float, float, float] = (1.0, 0.5, 0.1)
    velocity_limit: tuple[float, float, float] = (3.0, 3.0, 6.0)
    derate: float = 0.2
    clearance_margin: float = 0.0015
    max_step: float = 0.009
    corner_smoothing: float = 0.001
    duration: float | None = None
    min_duration: float = 0.02
    max_duration: float = 10.0
    max_iter: int = 500
    tol: float = 1e-6
    ipopt_print_level: int = 0
    alpha_candidates: int = 15

    def __post_init__(self) -> None:
        if not isinstance(self.n_intervals, int) or self.n_intervals < 4:
            raise RefineError(f"RefineOptions.n_intervals must be an integer >= 4, got {self.n_intervals!r}")
        for name in ("torque_limit", "velocity_limit"):
            v = getattr(self, name)
            if not isinstance(v, tuple) or len(v) != 3 or not all(_pos(x) for x in v):
                raise RefineError(f"RefineOptions.{name} must be 3 finite positive numbers, got {v!r}")
        for name in ("max_step", "corner_smoothing", "min_duration", "max_duration", "tol"):
            if not _pos(getattr(self, name)):
                raise RefineError(f"RefineOptions.{name} must be finite and > 0, got {getattr(self, name)!r}")
        for name in ("duration_weight", "effort_weight", "clearance_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise RefineError(f"RefineOptions.{name} must be finite and >= 0, got {v!r}")
        if not (isinstance(self.derate, (int, float)) and 0 <= self.derate < 1):
            raise RefineError(f"RefineOptions.derate must be in [0, 1), got {self.derate!r}")
        if self.duration is not None and not _pos(self.duration):
            raise RefineError(f"RefineOptions.duration must be None or finite and > 0, got {self.duration!r}")
        if self.min_duration >= self.max_duration:
            raise RefineError(f"RefineOptions.min_duration {self.min_duration!r} must be < max_duration "
                              f"{self.max_duration!r}")
        if self.duration is None and self.duration_weight == 0 and self.effort_weight == 0:
            raise RefineError("RefineOptions: with a free duration, duration_weight or effort_weight must be > 0")
        if not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise RefineError(f"RefineOptions.max_iter must be an integer >= 1, got {self.max_iter!r}")
        if not isinstance(self.alpha_candidates, int) or isinstance(self.alpha_candidates, bool) \
                or self.alpha_candidates < 1:
            raise RefineError(f"RefineOptions.alpha_candidates must be an integer >= 1, got {self.alpha_candidates!r}")


def _pos(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


@dataclass(frozen=True)
class RefineResult:
    """Outcome of :func:`refine_path`.

    Attributes
    ----------
    success : bool
        IPOPT converged and the re-measured path keeps positive clearance within the limits.
    status : str
        IPOPT's return status (or ``"not_solved"`` when the request was infeasible before solving).
    iterations : int
        IPOPT iterations.
    duration : float
        ``T``, s (nan when not solved).
    t : (N+1,) knot times, s.
    q, qd, tau : (N+1, 3) joint angles (rad), velocities (rad/s), inverse-dynamics torques (N m) at the knots.
    qdd : (N+1, 3) knot accelerations (rad/s^2).
    peg_path : (N+1, 2) peg centres at the knots, m.
    min_clearance : float
        Smallest peg-wall clearance along the cubic Hermite path resampled at 20 points per interval, m.
    solve_seconds : float
        Wall-clock time of the IPOPT call.
    build_seconds : float
        Time to build the NLP (0 when the cached one was reused).
    reason : str
        Why ``success`` is False ("" on success).
    cost : float
        Optimal cost (nan when not solved).
    max_torque_ratio, max_velocity_ratio : float
        ``max |tau_i| / tau_max_i`` and ``max |qdot_i| / qdot_max_i`` over the knots.
    waypoints : (k, 2) the waypoints used (repeats dropped).
    alpha : float or None
        The fixed hand orientation (rad), ``None`` when free.
    options : RefineOptions
    config : ScaraConfig
        The plant the refinement was made for (the default of :func:`validate_in_drake`).
    replay : ReplayResult or None
        Filled by :meth:`with_replay`.
    """

    success: bool
    status: str
    iterations: int
    duration: float
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    peg_path: np.ndarray
    min_clearance: float
    solve_seconds: float
    build_seconds: float
    reason: str
    cost: float
    max_torque_ratio: float
    max_velocity_ratio: float
    waypoints: np.ndarray
    alpha: float | None
    options: RefineOptions
    config: object | None = field(default=None, compare=False)
    replay: object | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        for name in ("t", "q", "qd", "qdd", "tau", "peg_path", "waypoints"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def resample(self, per_interval: int = 20) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The motion on the cubic Hermite interpolant of the knots: ``(t, q, peg_xy)``, ``per_interval``
        points per interval (knots included); what the replay tracks and ``min_clearance`` is measured on."""
        if self.t.size < 2:
            raise RefineError(f"nothing to resample: the refinement failed ({self.reason})")

        t, q, _ = hermite_resample(self.t, self.q, self.qd, int(per_interval))
        return t, q, peg_positions(self.config, q)

    def with_replay(self, replay) -> RefineResult:
        """A copy carrying a :class:`~models.scara.replay.ReplayResult`."""
        return dataclasses.replace(self, replay=replay)

    @property
    def valid(self) -> bool:
        """Succeeded, replayed, and the replay made no contact."""
        return bool(self.success and self.replay is not None and not self.replay.contact)

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self)


def validate_in_drake(result: RefineResult, *, config=None, options=None):
    """Replay a successful refinement in Drake; see :func:`models.scara.replay.replay_refinement`.

    ``config`` defaults to the configuration the refinement was made for.

    Raises
    ------
    RefineError
        The result holds no trajectory (a failed refinement).
    """
    if result.t.size < 2:
        raise RefineError(f"nothing to replay: the refinement failed ({result.reason})")

    return _validate(result, config=config if config is not None else result.config, options=options)


# ----------------------------------------------------------------- the NLP (built once per config and options)
_N_PER_KNOT = 12  # q (3), v / v_scale (3), a / a_scale (3), tau / tau_max (3); then 3 N midpoints, then T


@dataclass(frozen=True)
class _Nlp:
    solver: object
    n: int
    n_x: int
    lbg: np.ndarray
    ubg: np.ndarray
    v_scale: np.ndarray
    a_scale: np.ndarray
    dynamics: object
    build_seconds: float
    alpha_rows: np.ndarray
    clear_fn: object
    wall_names: tuple[str, ...]


def _soft_clearance(ca, p_mm, rects_mm, inflate_mm: float, smooth_mm: float):
    """``smax(x0 - px, px - x1, y0 - py, py - y1) - smooth`` for each inflated rectangle (mm)."""
    k = math.log(4.0) / smooth_mm
    out = []
    for x0, x1, y0, y1 in rects_mm:
        s = ca.vertcat(x0 - inflate_mm - p_mm[0], p_mm[0] - x1 - inflate_mm,
                       y0 - inflate_mm - p_mm[1], p_mm[1] - y1 - inflate_mm)
        m = ca.mmax(s)
        out.append(m + ca.log(ca.sum1(ca.exp(k * (s - m)))) / k - smooth_mm)
    return ca.vertcat(*out)


@lru_cache(maxsize=8)
def _build_nlp(config, options: RefineOptions) -> _Nlp:
    import casadi as ca

    from models.scara.dynamics import build_dynamics

    start = time.perf_counter()
    dyn = build_dynamics(config)
    N = options.n_intervals
    tau_max = np.asarray(options.torque_limit, dtype=float)
    v_scale = np.asarray(options.velocity_limit, dtype=float)
    a_scale = tau_max / np.diag(mass_matrix(config, nominal_pose(config)))
    rects_mm = [(1e3 * r.xmin, 1e3 * r.xmax, 1e3 * r.ymin, 1e3 * r.ymax) for r in wall_rectangles(config)]
    inflate = 1e3 * (config.arm.peg_radius + options.clearance_margin)
    smooth = 1e3 * options.corner_smoothing

    ps = ca.SX.sym("p_mm", 2)
    clear_fn = ca.Function("clear", [ps], [_soft_clearance(ca, ps, rects_mm, inflate, smooth)])
    qs = ca.SX.sym("q", 3)
    peg_mm_fn = ca.Function("peg_mm", [qs], [1e3 * dyn.peg_position(qs)])

    nz = _N_PER_KNOT
    n_knots = nz * (N + 1)
    X = ca.SX.sym("x", n_knots + 3 * N + 1)
    goal = ca.SX.sym("goal", 2)
    T = X[-1]
    h = T / N
    Z = ca.reshape(X[:n_knots], nz, N + 1)
    Qm = ca.reshape(X[n_knots:-1], 3, N)  # interval midpoints, tied to the knots below
    q = Z[0:3, :]
    v = Z[3:6, :] * ca.DM(v_scale)
    a = Z[6:9, :] * ca.DM(a_scale)
    tau_n = Z[9:12, :]
    w = np.ones(N + 1)
    w[[0, -1]] = 0.5

    g, lbg, ubg, alpha_rows = [], [], [], []
    n_rows = [0]

    def add(expr, lo, hi):
        n = expr.shape[0]
        n_rows[0] += n
        g.append(expr)
        lbg.append(np.broadcast_to(lo, (n,)).astype(float))
        ubg.append(np.broadcast_to(hi, (n,)).astype(float))

    step = 1e3 * options.max_step
    zero_f = ca.DM.zeros(2)
    p_prev = None
    for k in range(N + 1):
        # Inverse dynamics as a defect: the normalised torque is a variable with simple bounds.
        add(dyn.inverse_dynamics(q[:, k], v[:, k], a[:, k], zero_f) / tau_max - tau_n[:, k], 0.0, 0.0)
        alpha_rows.append(n_rows[0])
        add(ca.sum1(q[:, k]), -np.inf, np.inf)  # alpha; bounds set per call
        p_k = peg_mm_fn(q[:, k])
        add(clear_fn(p_k), 0.0, np.inf)
        if k > 0:
            add((q[:, k] - q[:, k - 1]) - h / 2 * (v[:, k - 1] + v[:, k]), 0.0, 0.0)
            add(((v[:, k] - v[:, k - 1]) - h / 2 * (a[:, k - 1] + a[:, k])) / ca.DM(v_scale), 0.0, 0.0)
            add(p_k - p_prev, -step, step)
            q_mid = 0.5 * (q[:, k - 1] + q[:, k]) + h / 8 * (v[:, k - 1] - v[:, k])
            # A separate variable keeps the clearance Hessian of the midpoint a 3x3 block.
            add(Qm[:, k - 1] - q_mid, 0.0, 0.0)
            add(clear_fn(peg_mm_fn(Qm[:, k - 1])), 0.0, np.inf)
        p_prev = p_k
    add(p_prev - 1e3 * goal, 0.0, 0.0)
    effort = ca.sum2(ca.sum1(tau_n**2) * ca.DM(w).T)
    f = options.duration_weight * T + options.effort_weight * h * effort
    nlp = {"x": X, "p": goal, "f": f, "g": ca.vertcat(*g)}
    opts = {
        "print_time": False,
        "ipopt.print_level": options.ipopt_print_level,
        "ipopt.sb": "yes",
        "ipopt.max_iter": options.max_iter,
        "ipopt.tol": options.tol,
        "ipopt.mu_strategy": "adaptive",
    }
    solver = ca.nlpsol("refine", "ipopt", nlp, opts)
    return _Nlp(solver=solver, n=N, n_x=X.shape[0], lbg=np.concatenate(lbg), ubg=np.concatenate(ubg),
                v_scale=v_scale, a_scale=a_scale, dynamics=dyn, build_seconds=time.perf_counter() - start,
                alpha_rows=np.asarray(alpha_rows), clear_fn=clear_fn,
                wall_names=tuple(r.name for r in wall_rectangles(config)))


# ----------------------------------------------------------------- the warm start
def _clean_waypoints(waypoints_xy) -> np.ndarray:
    try:
        wp = np.asarray(waypoints_xy, dtype=float)
    except (TypeError, ValueError):
        raise RefineError("waypoints must be a (k, 2) array of peg positions in metres") from None
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 1:
        raise RefineError(f"waypoints must have shape (k, 2) with k >= 1, got {wp.shape}")
    if not np.all(np.isfinite(wp)):
        raise RefineError(f"waypoints must be finite, got {wp.tolist()}")
    keep = np.ones(len(wp), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(wp, axis=0)) > 1e-9, axis=1)
    return wp[keep]


def _quintic(s):
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def _smooth_polyline(wp: np.ndarray, width: float, n: int = 400) -> np.ndarray:
    """The polyline through ``wp`` sampled at ``n`` points with its corners rounded by a Gaussian of ``width``.

    The ends are kept exactly (a linear correction), so start and goal do not move.
    """
    seg = np.linalg.norm(np.diff(wp, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    L = arc[-1]
    u = np.linspace(0.0, L, n)
    P = np.stack([np.interp(u, arc, wp[:, 0]), np.interp(u, arc, wp[:, 1])], axis=1)
    if L <= 0:
        return P
    sigma = width / (L / (n - 1))
    radius = int(math.ceil(3 * sigma))
    if radius < 1:
        return P
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(P, ((radius, radius), (0, 0)), mode="edge")
    S = np.stack([np.convolve(padded[:, j], kernel, mode="valid") for j in range(2)], axis=1)
    frac = (u / L)[:, None]
    return S + (P[0] - S[0]) * (1.0 - frac) + (P[-1] - S[-1]) * frac


def _warm_start(config, wp: np.ndarray, alpha_path: float, N: int, corner_width: float = 0.01,
                alpha_end: float | None = None):
    """Geometric warm start: ``Q(tau_k)``, ``dQ/dtau``, ``d2Q/dtau2`` at ``tau_k = k/N``.

    The waypoint polyline with rounded corners (so the warm start has no acceleration spikes), traversed by
    the quintic profile in its arc length, inverse kinematics at an alpha that moves from ``alpha_path`` to
    ``alpha_end`` (default: stays) by the same quintic. It may cut through a lip; the smooth clearance
    constraint has a gradient inside a wall that pushes it out.
    """

    if len(wp) == 1:
        wp = np.vstack([wp, wp])
    P = _smooth_polyline(wp, corner_width)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    tau = np.linspace(0.0, 1.0, N + 1)
    s = arc[-1] * _quintic(tau)
    pts = np.stack([np.interp(s, arc, P[:, 0]), np.interp(s, arc, P[:, 1])], axis=1)
    end = alpha_path if alpha_end is None else float(alpha_end)
    alphas = alpha_path + (end - alpha_path) * _quintic(tau)
    Q = np.stack([inverse(config, x, y, a) for (x, y), a in zip(pts, alphas)])
    Q = np.unwrap(Q, axis=0)
    dQ = np.gradient(Q, tau, axis=0, edge_order=2)
    dQ[[0, -1]] = 0.0
    d2Q = np.gradient(dQ, tau, axis=0, edge_order=2)
    return Q, dQ, d2Q


@dataclass(frozen=True)
class WarmStart:
    """The initial guess of :func:`refine_path`: knot times, ``q, qd, qdd, tau`` ``(N+1, 3)`` and ``duration``."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    duration: float

    def to_json(self) -> dict:
        """JSON-able data (arrays as lists, non-finite numbers as strings)."""
        return fields_json(self)


@lru_cache(maxsize=8)
def _dynamics(config):
    from models.scara.dynamics import build_dynamics

    return build_dynamics(config)


def _time_scale(dyn, Q, dQ, d2Q, options: RefineOptions) -> WarmStart:
    """Time the geometric warm start: along a fixed path ``tau ~ 1/T^2`` and ``v ~ 1/T``.

    ``T`` is the smallest duration keeping the velocities and the *median* knot's torque within the derated
    limits (times 1.1; the few knots at rounded corners would otherwise make the guess 2-3 times too slow,
    which measured 2x the IPOPT iterations), or ``options.duration`` when fixed.
    """
    N = len(Q) - 1
    lim = 1.0 - options.derate
    tau1 = np.stack([np.asarray(dyn.inverse_dynamics(Q[k], dQ[k], d2Q[k], [0.0, 0.0])).ravel()
                     for k in range(N + 1)])
    T_tau = math.sqrt(np.median(np.max(np.abs(tau1) / np.asarray(options.torque_limit), axis=1)) / lim)
    T_v = float(np.max(np.abs(dQ) / np.asarray(options.velocity_limit)) / lim)
    T0 = options.duration if options.duration is not None else float(
        np.clip(1.1 * max(T_tau, T_v, options.min_duration), options.min_duration, options.max_duration))
    return WarmStart(t=np.linspace(0.0, T0, N + 1), q=Q, qd=dQ / T0, qdd=d2Q / T0**2, tau=tau1 / T0**2,
                     duration=T0)


def _alpha_range(config) -> tuple[float, float]:
    g = config.grid
    return (math.radians(g.alpha0_deg - 0.5 * g.dalpha_deg), math.radians(g.alpha0_deg + (g.nalpha - 0.5) * g.dalpha_deg))


def _best_warm_start(config, wp: np.ndarray, alpha: float | None, options: RefineOptions) -> WarmStart:
    """The timed warm start; with a free alpha, the end alpha whose profile allows the shortest duration.

    Candidates: ``options.alpha_candidates`` end alphas spread evenly over the grid's alpha range (and the
    start alpha); ties keep the earlier. Raises ``UnreachableError`` when no candidate is reachable.
    """

    N, dyn = options.n_intervals, _dynamics(config)
    alpha_start = float(alpha) if alpha is not None else math.radians(config.grid.alpha_nominal_deg)
    ends = [alpha_start]
    if alpha is None and options.alpha_candidates > 1:
        lo, hi = _alpha_range(config)
        ends += list(np.linspace(lo, hi, options.alpha_candidates))
    best, error = None, None
    for end in ends:
        try:
            Q, dQ, d2Q = _warm_start(config, wp, alpha_start, N, alpha_end=end)
        except UnreachableError as exc:
            error = exc
            continue
        ws = _time_scale(dyn, Q, dQ, d2Q, options)
        if best is None or ws.duration < best.duration:
            best = ws
    if best is None:
        raise error
    return best


def warm_start(waypoints_xy, *, config=None, alpha: float | None = None,
               options: RefineOptions | None = None) -> WarmStart:
    """The initial guess :func:`refine_path` starts from (also used to warm-start other solvers in benchmarks).

    Raises
    ------
    RefineError
        Malformed waypoints.
    models.scara.kinematics.UnreachableError
        A waypoint out of reach.
    """
    if config is None:
        config = ScaraConfig()
    options = options or RefineOptions()
    wp = _clean_waypoints(waypoints_xy)
    return _best_warm_start(config, wp, alpha, options)


def _failure(status, reason, wp, alpha, options, config, *, iterations=0, solve_seconds=0.0, build_seconds=0.0):
    empty = np.zeros((0, 3))
    return RefineResult(
        success=False, status=status, iterations=iterations, duration=math.nan, t=np.zeros(0), q=empty,
        qd=empty, qdd=empty, tau=empty, peg_path=np.zeros((0, 2)), min_clearance=math.nan,
        solve_seconds=solve_seconds, build_seconds=build_seconds, reason=reason, cost=math.nan,
        max_torque_ratio=math.nan, max_velocity_ratio=math.nan, waypoints=wp, alpha=alpha, options=options,
        config=config)


def refine_path(waypoints_xy, *, config=None, alpha: float | None = None,
                options: RefineOptions | None = None) -> RefineResult:
    """Refine a discrete peg plan into a dynamically feasible, collision-free joint trajectory.

    Parameters
    ----------
    waypoints_xy : (k, 2) array-like
        Peg cell centres along the discrete plan, m; start first, goal last (consecutive repeats, e.g. pure
        alpha or force steps, are dropped).
    config : ScaraConfig, optional
        The plant (default ``ScaraConfig()``).
    alpha : float, optional
        Hand orientation ``q1 + q2 + q3`` in radians, held fixed along the whole motion. ``None`` (default)
        starts at the grid's nominal alpha and leaves alpha free inside the grid's alpha range.
    options : RefineOptions, optional

    Returns
    -------
    RefineResult
        ``success=False`` with ``reason`` when IPOPT fails, a waypoint is out of reach, or the resampled
        path touches a wall; never raises for an infeasible request.

    Raises
    ------
    RefineError
        Malformed waypoints or options.
    """

    config, options = _checked_request(config, alpha, options)
    wp = _clean_waypoints(waypoints_xy)
    try:
        ws = _best_warm_start(config, wp, alpha, options)
    except UnreachableError as exc:
        return _failure("not_solved", f"warm start: {exc}", wp, alpha, options, config)

    misses = _build_nlp.cache_info().misses
    nlp = _build_nlp(config, options)
    build_seconds = nlp.build_seconds if _build_nlp.cache_info().misses > misses else 0.0
    blocked = _endpoint_in_margin(nlp, wp, options)
    if blocked:
        return _failure("not_solved", blocked, wp, alpha, options, config, build_seconds=build_seconds)

    x0 = _initial_guess(nlp, ws, options)
    bounds = _bounds(nlp, ws.q[0], config, alpha, options)
    t0 = time.perf_counter()
    try:
        with interrupts_kept():  # CasADi turns a Ctrl-C / SIGTERM in IPOPT's callbacks into a failed solve
            sol = nlp.solver(x0=x0, **bounds, p=wp[-1])
    except RuntimeError as exc:  # CasADi raises on evaluation errors (NaN) inside IPOPT
        return _failure("evaluation_error", f"IPOPT aborted: {exc}", wp, alpha, options, config,
                        solve_seconds=time.perf_counter() - t0, build_seconds=build_seconds)
    solve_seconds = time.perf_counter() - t0
    stats = nlp.solver.stats()
    status = str(stats.get("return_status", "unknown"))
    iterations = int(stats.get("iter_count", 0))
    if not stats.get("success", False):
        return _failure(status, f"IPOPT did not converge: {status} after {iterations} iterations", wp, alpha,
                        options, config, iterations=iterations, solve_seconds=solve_seconds, build_seconds=build_seconds)
    return _checked_solution(nlp, sol, wp, alpha, options, config, status=status, iterations=iterations,
                             solve_seconds=solve_seconds, build_seconds=build_seconds)


def _checked_request(config, alpha, options):
    """``(config, options)`` with their defaults, or :class:`RefineError` for bad options or alpha."""
    if config is None:
        config = ScaraConfig()
    options = options or RefineOptions()
    if not isinstance(options, RefineOptions):
        raise RefineError(f"options must be a RefineOptions, got {type(options).__name__}")
    if alpha is not None and not (isinstance(alpha, (int, float)) and math.isfinite(alpha)):
        raise RefineError(f"alpha must be None or a finite angle in radians, got {alpha!r}")
    return config, options


def _endpoint_in_margin(nlp: _Nlp, wp: np.ndarray, options: RefineOptions) -> str:
    """Why the start or the goal violates the clearance constraint itself (``""`` when neither does).

    The start knot is fixed and the goal is an equality: IPOPT would only find out after its iteration limit.
    """
    for label, point in (("start", wp[0]), ("goal", wp[-1])):
        c = np.asarray(nlp.clear_fn(1e3 * point)).ravel()
        if c.min() < 0:
            wall = nlp.wall_names[int(np.argmin(c))]
            return (f"{label} ({point[0]:g}, {point[1]:g}) lies within the clearance margin "
                    f"{options.clearance_margin:g} m (square corners) of wall {wall!r}")
    return ""


def _initial_guess(nlp: _Nlp, ws: WarmStart, options: RefineOptions) -> np.ndarray:
    """The decision vector of a warm start: scaled knots, the Hermite midpoints, then ``T``."""
    N = options.n_intervals
    tau_max = np.asarray(options.torque_limit, dtype=float)
    T0 = ws.duration
    q_mid0 = 0.5 * (ws.q[:-1] + ws.q[1:]) + T0 / N / 8 * (ws.qd[:-1] - ws.qd[1:])
    return np.concatenate([np.hstack([ws.q, ws.qd / nlp.v_scale, ws.qdd / nlp.a_scale,
                                      ws.tau / tau_max]).ravel(), q_mid0.ravel(), [T0]])


def _bounds(nlp: _Nlp, q_start: np.ndarray, config, alpha: float | None, options: RefineOptions) -> dict:
    """``lbx, ubx, lbg, ubg`` of one solve: limits, elbow sign, rest at both ends, the start pose, alpha."""
    N = options.n_intervals
    lim = 1.0 - options.derate
    lo, hi = _alpha_range(config) if alpha is None else (float(alpha), float(alpha))
    lbx = np.full(nlp.n_x, -np.inf)
    ubx = np.full(nlp.n_x, np.inf)
    n_knots = _N_PER_KNOT * (N + 1)
    Zl = lbx[:n_knots].reshape(N + 1, _N_PER_KNOT)
    Zu = ubx[:n_knots].reshape(N + 1, _N_PER_KNOT)
    Zl[:, 3:6], Zu[:, 3:6] = -lim, lim
    Zl[:, 9:12], Zu[:, 9:12] = -lim, lim
    if config.arm.elbow > 0:
        Zl[:, 1], Zu[:, 1] = 1e-3, math.pi - 1e-3
    else:
        Zl[:, 1], Zu[:, 1] = -math.pi + 1e-3, -1e-3
    Zl[0, 0:3] = Zu[0, 0:3] = q_start
    Zl[0, 3:6] = Zu[0, 3:6] = 0.0
    Zl[N, 3:6] = Zu[N, 3:6] = 0.0
    if options.duration is not None:
        lbx[-1] = ubx[-1] = options.duration
    else:
        lbx[-1], ubx[-1] = options.min_duration, options.max_duration
    lbg, ubg = nlp.lbg.copy(), nlp.ubg.copy()
    alpha_rows = nlp.alpha_rows
    lbg[alpha_rows], ubg[alpha_rows] = lo, hi
    lbg[alpha_rows[0]], ubg[alpha_rows[0]] = -np.inf, np.inf  # q_0 is fixed: a constant row would be degenerate
    return {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}


def _checked_solution(nlp: _Nlp, sol, wp: np.ndarray, alpha: float | None, options: RefineOptions, config, *,
                      status: str, iterations: int, solve_seconds: float, build_seconds: float) -> RefineResult:
    """The trajectory of a converged solve, judged on the exact clearance, the limits and the goal."""

    N = options.n_intervals
    tau_max = np.asarray(options.torque_limit, dtype=float)
    v_max = np.asarray(options.velocity_limit, dtype=float)
    lim = 1.0 - options.derate
    x = np.asarray(sol["x"]).ravel()
    T = float(x[-1])
    Z = x[:_N_PER_KNOT * (N + 1)].reshape(N + 1, _N_PER_KNOT)
    q = Z[:, 0:3].copy()
    qd = Z[:, 3:6] * nlp.v_scale
    qdd = Z[:, 6:9] * nlp.a_scale
    t = np.linspace(0.0, T, N + 1)
    dyn = nlp.dynamics
    tau = np.stack([np.asarray(dyn.inverse_dynamics(q[k], qd[k], qdd[k], [0.0, 0.0])).ravel() for k in range(N + 1)])

    peg_path = peg_positions(config, q)
    _, q_dense, _ = hermite_resample(t, q, qd, 20)
    min_clear = float(peg_clearance(config, peg_positions(config, q_dense)).min())
    torque_ratio = float(np.max(np.abs(tau) / tau_max))
    velocity_ratio = float(np.max(np.abs(qd) / v_max))
    reasons = []
    if min_clear <= 0:
        reasons.append(f"the resampled path touches a wall (clearance {min_clear:.3g} m)")
    if torque_ratio > lim + 1e-6 or velocity_ratio > lim + 1e-6:
        reasons.append(f"limits exceeded (torque {torque_ratio:.3g}, velocity {velocity_ratio:.3g} of the maximum)")
    goal_err = float(np.linalg.norm(peg_path[-1] - wp[-1]))
    if goal_err > 1e-6:
        reasons.append(f"goal missed by {goal_err:.3g} m")
    return RefineResult(
        success=not reasons, status=status, iterations=iterations, duration=T, t=t, q=q, qd=qd, qdd=qdd,
        tau=tau, peg_path=peg_path, min_clearance=min_clear, solve_seconds=solve_seconds,
        build_seconds=build_seconds, reason="; ".join(reasons), cost=float(sol["f"]),
        max_torque_ratio=torque_ratio, max_velocity_ratio=velocity_ratio, waypoints=wp, alpha=alpha,
        options=options, config=config)
