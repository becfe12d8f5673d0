"""Ellipsoidal set-membership SLAM: a guaranteed outer bound under bounded noise.

The belief is the ellipsoid ``E(c, Q) = {x : (x - c)^T Q^+ (x - c) <= 1}`` over
the same state as :mod:`.ekf` (``Q`` may be degenerate: unplaced landmark
slots have zero rows). Each step keeps an ellipsoid that contains every state
consistent with the bounded noises:

* motion: the outer Minkowski sum ``(1 + p) A Q A^T + (1 + 1/p) W`` with the
  trace-minimal ``p = sqrt(tr W / tr A Q A^T)``, one sum per bounded error
  term; the linearisation remainder of the drive and of the landmark
  placement (``|d| dtheta^2 / 2``, ``offset dtheta^2 / 2`` over the heading
  half-width ``dtheta``) is added as a ball, so the bound stays guaranteed;
* bearing ``|z - h(x)| <= gamma``: the linearised strip, widened by the
  second-order remainder ``s^2 / (2 (r - s)^2)`` (``|nabla^2 atan2| = 1/r^2``,
  ``s`` the half-width of the landmark-robot offset), intersected with the
  ellipsoid by the one-parameter outer bound
  ``Q+ = (1 + rho)(1 - delta^2) (Q - Q H^T H Q / (H Q H^T + gamma^2 / rho))``,
  ``rho >= 0`` chosen on a grid to minimise the trace (the sum of squared
  semi-axes; ``rho = 0`` keeps the prior, so the trace never grows). The
  volume criterion of Fogel & Huang inflates the directions orthogonal to a
  single strip in this 3 + 2N-dimensional state, so the trace is used.

References: Schweppe, "Recursive state estimation: unknown but bounded errors
and system inputs", IEEE TAC 1968; Fogel & Huang, "On the value of
information in system identification - bounded noise case", Automatica 1982;
Kurzhanski & Valyi, *Ellipsoidal Calculus for Estimation and Control*, 1997;
Di Marco, Garulli, Lacroix & Vicino, "Set membership localization and mapping
for autonomous navigation", Int. J. Robust Nonlinear Control 2001.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxssl.experiments.audio_slam.ekf import bearing_model, wrap

__all__ = ["EllipsoidState", "outer_sum", "strip_update", "ell_init", "ell_turn",
           "ell_drive", "ell_place", "ell_bearing", "contains"]

_RHO = jnp.concatenate([jnp.zeros(1), jnp.logspace(-4.0, 3.0, 71)])


class EllipsoidState(NamedTuple):
    """Set-membership SLAM belief: centre ``[3 + 2N]``, shape ``[3 + 2N, 3 + 2N]``, ``placed [N]``."""

    center: jax.Array
    shape: jax.Array
    placed: jax.Array


def outer_sum(q1, q2):
    """Trace-minimal outer ellipsoid of the Minkowski sum ``E(0, q1) + E(0, q2)``."""
    t1, t2 = jnp.trace(q1), jnp.trace(q2)
    p = jnp.sqrt(t2 / jnp.maximum(t1, 1e-300))
    out = (1.0 + p) * q1 + (1.0 + 1.0 / jnp.maximum(p, 1e-300)) * q2
    return jnp.where(t2 <= 0, q1, jnp.where(t1 <= 0, q2, out))


def strip_update(c, q, h, y, gamma, weight=None):
    """Outer ellipsoid of ``E(c, q) ∩ {x : |y - h.x| <= gamma}`` (``h [n]``, ``y`` = innovation + h.c).

    Args:
      c: ``[n]`` centre; q: ``[n, n]`` shape.
      h: ``[n]`` measurement row.
      y: scalar measurement (of ``h.x``).
      gamma: noise bound (> 0).
      weight: optional ``[n]`` weights of the trace criterion (default all 1),
        e.g. 1 on the coordinates the measurement involves and 0 elsewhere.

    Returns:
      ``(c+, q+, empty)``: the new ellipsoid (the prior if the strip misses it,
      flagged by ``empty``).
    """
    e = y - h @ c
    qh = q @ h
    g = h @ qh
    r = gamma * gamma
    rho = _RHO
    delta2 = rho * e * e / ((1.0 + rho) * (r + rho * g))
    wt = jnp.ones_like(c) if weight is None else weight
    shrink = jnp.sum(wt * qh * qh) / (g + r / jnp.maximum(rho, 1e-300))
    size = (1.0 + rho) * (1.0 - delta2) * (jnp.sum(wt * jnp.diagonal(q))
                                           - jnp.where(rho > 0, shrink, 0.0))
    size = jnp.where(delta2 < 1.0, size, jnp.inf)
    best = jnp.argmin(size)
    rb, d2 = rho[best], delta2[best]
    denom = g + r / jnp.maximum(rb, 1e-300)
    k = qh / denom
    c_new = c + k * e
    q_new = (1.0 + rb) * (1.0 - d2) * (q - jnp.outer(qh, qh) / denom)
    q_new = 0.5 * (q_new + q_new.T)
    keep = rb <= 0
    empty = jnp.all(delta2[1:] >= 1.0)
    return (jnp.where(keep, c, c_new), jnp.where(keep, q, q_new), empty)


def ell_init(pose, pose_halfwidth, n_landmarks: int) -> EllipsoidState:
    """Robot inside the box-bounding ellipsoid of ``pose +- pose_halfwidth [3]`` (sqrt(3) x the box)."""
    n = 3 + 2 * n_landmarks
    pose = jnp.asarray(pose)
    c = jnp.zeros(n, pose.dtype).at[:3].set(pose)
    hw = jnp.asarray(pose_halfwidth, pose.dtype)
    q = jnp.zeros((n, n), pose.dtype).at[:3, :3].set(jnp.diag(3.0 * hw * hw))
    return EllipsoidState(c, q, jnp.zeros(n_landmarks, bool))


def _theta_halfwidth(q):
    return jnp.sqrt(jnp.maximum(q[2, 2], 0.0))


def ell_turn(s: EllipsoidState, dtheta, bound) -> EllipsoidState:
    """Turn by the measured ``dtheta``; the heading error is within ``+- bound`` rad."""
    n = s.center.shape[0]
    w = jnp.zeros((n, n), s.center.dtype).at[2, 2].set(bound * bound)
    return s._replace(center=s.center.at[2].set(wrap(s.center[2] + dtheta)),
                      shape=outer_sum(s.shape, w))


def _ball(n, idx, radius, dtype):
    e = jnp.zeros((n, n), dtype)
    return jax.lax.dynamic_update_slice(e, radius * radius * jnp.eye(2, dtype=dtype), (idx, idx))


def ell_drive(s: EllipsoidState, dist, bound) -> EllipsoidState:
    """Drive the measured ``dist`` (m) along the heading; the distance error is within ``+- bound`` m."""
    th = s.center[2]
    u = jnp.array([jnp.cos(th), jnp.sin(th)], s.center.dtype)
    n = s.center.shape[0]
    a = jnp.eye(n, dtype=s.center.dtype).at[:2, 2].set(dist * jnp.array([-u[1], u[0]]))
    dth = _theta_halfwidth(s.shape)
    lin = 0.5 * jnp.abs(dist) * dth * dth + bound * dth  # remainder of the linearisation
    # one Minkowski sum (each sum inflates every axis): the along-track error and the
    # remainder together lie in a disc of radius bound + lin
    q = outer_sum(a @ s.shape @ a.T, _ball(n, 0, bound + lin, s.center.dtype))
    return s._replace(center=s.center.at[:2].add(dist * u), shape=q)


def ell_place(s: EllipsoidState, k, offset, bound) -> EllipsoidState:
    """Place landmark ``k`` ``offset`` m ahead; its placement error is within a ball of radius ``bound``."""
    th = s.center[2]
    u = jnp.array([jnp.cos(th), jnp.sin(th)], s.center.dtype)
    n = s.center.shape[0]
    i = 3 + 2 * k
    g = jnp.zeros((2, n), s.center.dtype).at[:, :2].set(jnp.eye(2)).at[:, 2].set(
        offset * jnp.array([-u[1], u[0]]))
    a = jax.lax.dynamic_update_slice(jnp.eye(n, dtype=s.center.dtype), g, (i, 0))
    a = jax.lax.dynamic_update_slice(a, jnp.zeros((2, 2), s.center.dtype), (i, i))
    dth = _theta_halfwidth(s.shape)
    radius = bound + 0.5 * offset * dth * dth
    q = outer_sum(a @ s.shape @ a.T, _ball(n, i, radius, s.center.dtype))
    c = jax.lax.dynamic_update_slice(s.center, s.center[:2] + offset * u, (i,))
    return EllipsoidState(c, q, s.placed.at[k].set(True))


def ell_bearing(s: EllipsoidState, j, z, bound, active) -> EllipsoidState:
    """Intersect with the bearing strip ``|z - h(x)| <= bound`` of landmark ``j`` (no-op if not ``active``)."""
    h, jac = bearing_model(s.center, j)
    i = 3 + 2 * j
    n = s.center.shape[0]
    sel = jnp.zeros((2, n), s.center.dtype).at[:, :2].set(-jnp.eye(2))
    sel = jax.lax.dynamic_update_slice(sel, jnp.eye(2, dtype=s.center.dtype), (0, i))
    blk = sel @ s.shape @ sel.T
    half = jnp.sqrt(jnp.maximum(jnp.linalg.eigvalsh(blk)[-1], 0.0))
    d = jax.lax.dynamic_slice(s.center, (i,), (2,)) - s.center[:2]
    r = jnp.sqrt(jnp.sum(d * d))
    ok = active & s.placed[j] & (half < 0.5 * r)
    gamma = bound + 0.5 * half * half / jnp.maximum(r - half, 1e-9) ** 2
    y = wrap(z - h) + jac @ s.center
    robot = (jnp.arange(n) < 3).astype(s.center.dtype)  # criterion: the robot pose's trace
    c, q, _ = strip_update(s.center, s.shape, jac, y, gamma, robot)
    return s._replace(center=jnp.where(ok, c, s.center), shape=jnp.where(ok, q, s.shape))


def contains(s: EllipsoidState, x, tol: float = 1e-9):
    """Whether the state ``x`` lies in the ellipsoid (over the robot and the placed landmarks).

    Degenerate directions are handled with the pseudo-inverse: ``x`` must lie
    in the ellipsoid's affine hull (within ``tol``) and have
    ``(x - c)^T Q^+ (x - c) <= 1 + tol``.
    """
    used = jnp.concatenate([jnp.ones(3, bool), jnp.repeat(s.placed, 2)])
    e = jnp.where(used, x - s.center, 0.0)
    e = e.at[2].set(wrap(e[2]))
    q = jnp.where(used[:, None] & used[None, :], s.shape, 0.0) + jnp.diag(
        jnp.where(used, 0.0, 1.0))
    w, v = jnp.linalg.eigh(q)
    proj = v.T @ e
    big = w > tol * jnp.max(w)
    val = jnp.sum(jnp.where(big, proj * proj / jnp.where(big, w, 1.0), 0.0))
    off = jnp.sum(jnp.where(big, 0.0, proj * proj))
    return (val <= 1.0 + tol) & (off <= tol)
