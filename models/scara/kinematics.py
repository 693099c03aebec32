r"""Closed-form kinematics of the planar 3-link SCARA (numpy only).

With ``c1 = cos q1``, ``c12 = cos(q1 + q2)``, ``c123 = cos(q1 + q2 + q3)`` (same for ``s``) and
base ``b``:

.. math::

    x = b_x + l_1 c_1 + l_2 c_{12} + l_3 c_{123},\quad
    y = b_y + l_1 s_1 + l_2 s_{12} + l_3 s_{123},\quad
    \alpha = q_1 + q_2 + q_3 .

``(x, y)`` is the peg (disc) centre. Angles are radians here (the grid uses degrees).
The inverse kinematics takes the elbow branch ``sign(q2) = config.arm.elbow``.

Example
-------
>>> import numpy as np
>>> from models.scara.config import ScaraConfig
>>> cfg = ScaraConfig()
>>> q = inverse(cfg, 0.31, 0.28, np.pi / 2)
>>> np.allclose(forward(cfg, q), [0.31, 0.28, np.pi / 2])
True
"""

from __future__ import annotations

import numpy as np

from models.errors import ModelError
from models.scara.config import ScaraConfig

__all__ = ["forward", "inverse", "jacobian", "mass_matrix", "damping_matrix", "nominal_pose",
           "arm_points", "link_points", "peg_positions", "task_velocity", "UnreachableError"]


class UnreachableError(ModelError):
    """A task-space pose outside the arm's workspace."""


def _q(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (3,):
        raise ModelError(f"joint vector must have shape (3,), got {q.shape}")
    return q


def arm_points(config: ScaraConfig, q) -> np.ndarray:
    """Positions of the base (joint 1), joint 2, joint 3 and the peg centre for joint angles ``q``.

    The one forward kinematics of the arm (numpy): ``q`` of shape ``(3,)`` gives ``(4, 2)``,
    ``(n, 3)`` gives ``(n, 4, 2)``.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (3,) or q.ndim > 2:
        raise ModelError(f"joint angles must have shape (3,) or (n, 3), got {q.shape}")
    a = np.cumsum(q, axis=-1)
    lengths = np.asarray(config.arm.link_lengths, dtype=float)
    base = np.asarray(config.arm.base, dtype=float)
    steps = np.stack([lengths * np.cos(a), lengths * np.sin(a)], axis=-1)  # (..., 3 links, 2)
    pts = base + np.cumsum(steps, axis=-2)
    return np.concatenate([np.broadcast_to(base, pts[..., :1, :].shape), pts], axis=-2)


def link_points(config: ScaraConfig, q) -> np.ndarray:
    """Positions of joint 1, joint 2, joint 3 and the peg centre, shape ``(4, 2)``."""
    return arm_points(config, _q(q))


def peg_positions(config: ScaraConfig, q) -> np.ndarray:
    """Peg centres ``(n, 2)`` of joint angles ``q`` ``(n, 3)`` (or ``(3,)``)."""
    return arm_points(config, np.atleast_2d(np.asarray(q, dtype=float)))[:, 3]


def forward(config: ScaraConfig, q) -> np.ndarray:
    """``[x, y, alpha]`` (m, m, rad) of joint angles ``q`` (rad)."""
    q = _q(q)
    p = link_points(config, q)[3]
    return np.array([p[0], p[1], q.sum()])


def jacobian(config: ScaraConfig, q) -> np.ndarray:
    """``J = d[x, y, alpha]/dq``, shape ``(3, 3)``."""
    q = _q(q)
    l1, l2, l3 = config.arm.link_lengths
    a1, a12, a123 = np.cumsum(q)
    s = np.array([l1 * np.sin(a1), l2 * np.sin(a12), l3 * np.sin(a123)])
    c = np.array([l1 * np.cos(a1), l2 * np.cos(a12), l3 * np.cos(a123)])
    J = np.empty((3, 3))
    for k in range(3):
        J[0, k] = -s[k:].sum()
        J[1, k] = c[k:].sum()
    J[2] = 1.0
    return J


def task_velocity(config: ScaraConfig, q, qdot) -> np.ndarray:
    """``[xdot, ydot, alphadot]`` (m/s, m/s, rad/s) = ``J(q) qdot``."""
    return jacobian(config, q) @ np.asarray(qdot, dtype=float)


def inverse(config: ScaraConfig, x: float, y: float, alpha: float) -> np.ndarray:
    """Joint angles (rad) placing the peg centre at ``(x, y)`` with hand angle ``alpha`` (rad).

    The elbow branch is ``sign(q2) = config.arm.elbow``; ``q3`` is wrapped so that
    ``q1 + q2 + q3 = alpha`` exactly (up to rounding).

    Raises
    ------
    UnreachableError
        The wrist point is out of reach.
    """
    l1, l2, l3 = config.arm.link_lengths
    bx, by = config.arm.base
    wx = x - bx - l3 * np.cos(alpha)
    wy = y - by - l3 * np.sin(alpha)
    d = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    if not np.isfinite(d) or abs(d) > 1.0:
        raise UnreachableError(f"pose (x={x:g}, y={y:g}, alpha={np.degrees(alpha):g} deg) is out of the arm's reach")
    q2 = config.arm.elbow * np.arccos(d)
    q1 = np.arctan2(wy, wx) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
    q3 = alpha - q1 - q2
    return np.array([q1, q2, q3])


def mass_matrix(config: ScaraConfig, q) -> np.ndarray:
    """Joint-space mass matrix ``M(q)`` (3x3) of the inertia model in :mod:`models.scara.config`.

    ``M = sum_b m_b Jv_b^T Jv_b + I_b Jw_b^T Jw_b`` over the three rods (centre at mid-length)
    and the peg disc (at the tip of link 3).
    """
    q = _q(q)
    arm = config.arm
    lengths = np.asarray(arm.link_lengths)
    a = np.cumsum(q)
    du = np.stack([-np.sin(a), np.cos(a)], axis=1)      # d u_k / d a_k
    M = np.zeros((3, 3))
    bodies = [(k, 0.5, arm.link_masses[k], arm.link_inertias[k]) for k in range(3)]
    bodies.append((2, 1.0, arm.peg_mass, arm.peg_inertia))
    for k, frac, m, inertia in bodies:
        Jv = np.zeros((2, 3))
        for j in range(3):  # point on link k at fraction frac; joint j moves links j..k
            for i in range(j, k + 1):
                ln = lengths[i] * (frac if i == k else 1.0)
                Jv[:, j] += ln * du[i]
        Jw = np.zeros(3)
        Jw[: k + 1] = 1.0
        M += m * Jv.T @ Jv + inertia * np.outer(Jw, Jw)
    return M


def nominal_pose(config: ScaraConfig) -> np.ndarray:
    """Joint angles at the middle of the floor below the slot, nominal alpha (where ``Kd`` is tuned)."""
    w = config.walls
    return inverse(config, w.slot_x, 0.5 * (w.floor_y[0] + w.floor_y[1]), np.radians(config.grid.alpha_nominal_deg))


def _sym_sqrt(A: np.ndarray) -> np.ndarray:
    vals, vecs = np.linalg.eigh(0.5 * (A + A.T))
    return (vecs * np.sqrt(np.clip(vals, 0.0, None))) @ vecs.T


def damping_matrix(config: ScaraConfig) -> np.ndarray:
    r"""``Kd`` of Eq. 8 (3x3, N m s/rad).

    ``config.control.kd`` if given; otherwise critically damped at :func:`nominal_pose`:
    :math:`K_D = 2 M^{1/2} (M^{-1/2} K M^{-1/2})^{1/2} M^{1/2}` with :math:`K = J^T K_P J`,
    which makes every mode of the linearised closed loop critically damped there.
    """
    if config.control.kd is not None:
        return np.asarray(config.control.kd, dtype=float).reshape(3, 3)
    q = nominal_pose(config)
    M = mass_matrix(config, q)
    J = jacobian(config, q)
    K = J.T @ np.diag(config.control.kp) @ J
    Mh = _sym_sqrt(M)
    Mih = np.linalg.inv(Mh)
    Kd = 2.0 * Mh @ _sym_sqrt(Mih @ K @ Mih) @ Mh
    return 0.5 * (Kd + Kd.T)
