"""EKF-SLAM over a planar robot pose and a fixed-capacity set of point landmarks.

State ``[x, y, theta, l_0x, l_0y, ..., l_{N-1}x, l_{N-1}y]``; a landmark slot
is used once it is placed (``placed`` mask), so states of many trajectories
stack along a leading axis. The robot moves in two parts per stop, a turn
then a straight drive, both measured by odometry; a virtual landmark is
placed ``offset`` metres ahead of the robot; landmarks are observed by
bearing only, ``h = atan2(l_y - y, l_x - x) - theta`` wrapped to (-pi, pi].

References: Smith, Self & Cheeseman, "Estimating uncertain spatial
relationships in robotics", 1990; Thrun, Burgard & Fox, *Probabilistic
Robotics* (2005), ch. 10 (EKF SLAM); Bailey et al., "Consistency of the
EKF-SLAM algorithm", IROS 2006.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["EkfState", "wrap", "ekf_init", "ekf_turn", "ekf_drive", "ekf_place",
           "bearing_model", "ekf_bearing"]


class EkfState(NamedTuple):
    """Gaussian SLAM belief.

    Attributes:
      mean: ``[3 + 2N]``.
      cov: ``[3 + 2N, 3 + 2N]``.
      placed: bool ``[N]``, landmark slots in use.
    """

    mean: jax.Array
    cov: jax.Array
    placed: jax.Array


def wrap(a):
    """Angle(s) wrapped to (-pi, pi]."""
    return jnp.pi - jnp.mod(jnp.pi - a, 2.0 * jnp.pi)


def ekf_init(pose, pose_var, n_landmarks: int) -> EkfState:
    """Belief with the robot at ``pose [3]`` (variances ``pose_var [3]``) and no landmarks."""
    n = 3 + 2 * n_landmarks
    pose = jnp.asarray(pose)
    mean = jnp.zeros(n, pose.dtype).at[:3].set(pose)
    cov = jnp.zeros((n, n), pose.dtype).at[:3, :3].set(jnp.diag(jnp.asarray(pose_var, pose.dtype)))
    return EkfState(mean, cov, jnp.zeros(n_landmarks, bool))


def ekf_turn(s: EkfState, dtheta, var) -> EkfState:
    """Turn by the measured ``dtheta`` (rad) with heading noise variance ``var`` (rad^2)."""
    mean = s.mean.at[2].set(wrap(s.mean[2] + dtheta))
    return s._replace(mean=mean, cov=s.cov.at[2, 2].add(var))


def ekf_drive(s: EkfState, dist, var) -> EkfState:
    """Drive ``dist`` metres along the heading; ``var`` (m^2) is the along-track noise."""
    th = s.mean[2]
    u = jnp.array([jnp.cos(th), jnp.sin(th)], s.mean.dtype)
    mean = s.mean.at[:2].add(dist * u)
    n = s.mean.shape[0]
    f = jnp.eye(n, dtype=s.mean.dtype).at[:2, 2].set(dist * jnp.array([-u[1], u[0]]))
    cov = f @ s.cov @ f.T
    cov = cov.at[:2, :2].add(var * jnp.outer(u, u))
    return s._replace(mean=mean, cov=cov)


def ekf_place(s: EkfState, k, offset, var) -> EkfState:
    """Place landmark ``k`` at ``offset`` metres ahead of the robot, isotropic noise ``var`` (m^2).

    The new landmark's covariance and its cross-covariance with the rest
    follow from ``l = p + offset * u(theta) + e`` (Jacobian ``G = [I, offset u'(theta)]``).
    """
    th = s.mean[2]
    u = jnp.array([jnp.cos(th), jnp.sin(th)], s.mean.dtype)
    du = jnp.array([-u[1], u[0]])
    l = s.mean[:2] + offset * u
    n = s.mean.shape[0]
    g = jnp.zeros((2, n), s.mean.dtype).at[:, :2].set(jnp.eye(2)).at[:, 2].set(offset * du)
    i = 3 + 2 * k
    rows = g @ s.cov  # [2, n], the robot-only Jacobian applied to every column
    cov = jax.lax.dynamic_update_slice(s.cov, rows, (i, 0))
    cov = jax.lax.dynamic_update_slice(cov, rows.T, (0, i))
    block = g @ s.cov @ g.T + var * jnp.eye(2, dtype=s.mean.dtype)
    cov = jax.lax.dynamic_update_slice(cov, block, (i, i))
    mean = jax.lax.dynamic_update_slice(s.mean, l, (i,))
    return EkfState(mean, cov, s.placed.at[k].set(True))


def bearing_model(x, j):
    """Bearing of landmark ``j`` from the robot, ``[]``, and its Jacobian ``[3 + 2N]``."""
    i = 3 + 2 * j
    lx, ly = jax.lax.dynamic_slice(x, (i,), (2,))
    dx, dy = lx - x[0], ly - x[1]
    r2 = dx * dx + dy * dy
    h = wrap(jnp.arctan2(dy, dx) - x[2])
    jac = jnp.zeros_like(x).at[0].set(dy / r2).at[1].set(-dx / r2).at[2].set(-1.0)
    jac = jax.lax.dynamic_update_slice(jac, jnp.array([-dy / r2, dx / r2], x.dtype), (i,))
    return h, jac


def ekf_bearing(s: EkfState, j, z, var, active) -> EkfState:
    """Update with the bearing ``z`` (rad) of landmark ``j``, noise variance ``var``; no-op if not ``active``."""
    h, jac = bearing_model(s.mean, j)
    ph = s.cov @ jac
    sv = jac @ ph + var
    k = ph / sv
    innov = wrap(z - h)
    mean = s.mean + k * innov
    cov = s.cov - jnp.outer(k, ph)
    cov = 0.5 * (cov + cov.T)
    ok = active & s.placed[j]
    return s._replace(mean=jnp.where(ok, mean, s.mean), cov=jnp.where(ok, cov, s.cov))
