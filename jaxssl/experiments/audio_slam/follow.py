"""One speaker-following run: the truth, the odometry, the observations and three estimators.

At every stop the robot (1) hears the speaker and turns by the estimated
bearing (an error drawn from the rendered GCC-PHAT bearing errors), (2) places
a virtual landmark ``offset`` metres ahead (placement noise), (3) measures
the bearing of every placed landmark within range, then (4) drives towards
the speaker, stopping ``follow_distance`` short (a sonar-like range check).
The speaker walks a persistent random path inside the room.

Odometry drift is IMU-like: each turn's heading error is ``b_k + w_k`` with a
bias ``b_0 ~ N(0, gyro_bias^2)`` that random-walks (``b_{k+1} = b_k +
N(0, gyro_walk^2)``) plus white noise ``w_k ~ N(0, gyro_white^2)``; the
driven distance has a per-run scale error ``N(0, scale_sd^2)`` and white
noise ``N(0, dist_sd^2)``. Every noise is a normal truncated at ``trunc``
standard deviations, so the set-membership filter's bounds hold exactly
(``trunc`` x each deviation, summed); the EKF gets the matching variances
(bias and walk treated as white, ``gyro_bias^2 + k gyro_walk^2``).

The whole run is a ``lax.scan`` over stops of one trajectory; ``jax.vmap``
over keys runs many.

References: Cadena et al., "Past, present, and future of SLAM", IEEE T-RO
2016; :mod:`.ekf`, :mod:`.ellipsoid`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxssl.experiments.audio_slam.ekf import (
    ekf_bearing,
    ekf_drive,
    ekf_init,
    ekf_place,
    ekf_turn,
    wrap,
)
from jaxssl.experiments.audio_slam.ellipsoid import (
    contains,
    ell_bearing,
    ell_drive,
    ell_init,
    ell_place,
    ell_turn,
)

__all__ = ["FollowConfig", "FollowRun", "follow_run"]


class FollowConfig(NamedTuple):
    """Scenario and noise settings (static; angles in radians, lengths in metres)."""

    n_stops: int = 23
    room: tuple = (8.0, 6.0)
    start: tuple = (1.0, 3.0, 0.0)
    speaker_start: float = 2.5  # m ahead of the robot
    speaker_step: float = 0.6
    speaker_turn_sd: float = 0.6
    offset: float = 2.0
    follow_distance: float = 1.5
    step_max: float = 0.8
    max_range: float = 6.0
    place_sd: float = 0.02
    bearing_sd: float = 0.0175  # landmark bearing noise (~1 degree)
    dist_sd: float = 0.02
    scale_sd: float = 0.03
    gyro_bias: float = 0.0175
    gyro_walk: float = 0.0035
    gyro_white: float = 0.0087
    trunc: float = 3.0


class FollowRun(NamedTuple):
    """Per-stop outputs of one run (``K = n_stops``, ``N = K`` landmark slots).

    Attributes:
      truth, dead_reckoning, ekf, ellipsoidal: poses ``[K, 3]`` at each stop
        after its observations.
      ekf_cov, ell_shape: position blocks ``[K, 2, 2]`` (EKF covariance,
        ellipsoid shape matrix).
      landmarks: true landmark positions ``[N, 2]``.
      lm_dead_reckoning, lm_ekf, lm_ellipsoidal: final landmark estimates ``[N, 2]``.
      speaker: speaker positions ``[K, 2]``.
      audio_error: bearing error used at each stop ``[K]`` (rad).
      contained: bool ``[K]``, truth inside the ellipsoid after each stop.
    """

    truth: jax.Array
    dead_reckoning: jax.Array
    ekf: jax.Array
    ellipsoidal: jax.Array
    ekf_cov: jax.Array
    ell_shape: jax.Array
    landmarks: jax.Array
    lm_dead_reckoning: jax.Array
    lm_ekf: jax.Array
    lm_ellipsoidal: jax.Array
    speaker: jax.Array
    audio_error: jax.Array
    contained: jax.Array


def _tn(key, shape, sd, trunc):
    return sd * jax.random.truncated_normal(key, -trunc, trunc, shape)


def _u(th):
    return jnp.array([jnp.cos(th), jnp.sin(th)])


def follow_run(key, audio_errors, cfg: FollowConfig) -> FollowRun:
    """Simulate one speaker-following run and run dead reckoning, EKF-SLAM and ellipsoidal SLAM.

    Args:
      key: PRNG key of the run.
      audio_errors: ``[P]`` pool of GCC-PHAT bearing errors (rad); each stop
        draws one at random.
      cfg: :class:`FollowConfig` (static).

    Returns:
      :class:`FollowRun`.
    """
    k_n = cfg.n_stops
    t = cfg.trunc
    keys = jax.random.split(key, 4)
    bias0 = _tn(keys[0], (), cfg.gyro_bias, t)
    scale = _tn(keys[1], (), cfg.scale_sd, t)
    pose0 = jnp.asarray(cfg.start, jnp.float32)
    spk0 = pose0[:2] + cfg.speaker_start * _u(pose0[2])
    lx, ly = cfg.room
    eps = 1e-4  # known start, a tiny box around it
    ekf0 = ekf_init(pose0, jnp.full(3, eps**2), k_n)
    ell0 = ell_init(pose0, jnp.full(3, eps), k_n)
    n_lm = k_n
    carry0 = (pose0, spk0, pose0[2], bias0, jnp.zeros((n_lm, 2)), pose0, jnp.zeros((n_lm, 2)),
              ekf0, ell0)

    def stop(carry, xs):
        k, kk = xs
        pose, spk, spk_dir, bias, lms, dr, lm_dr, ekf, ell = carry
        ks = jax.random.split(kk, 8)
        # (1) hear and turn
        rel = spk - pose[:2]
        beta = wrap(jnp.arctan2(rel[1], rel[0]) - pose[2])
        a_err = audio_errors[jax.random.randint(ks[0], (), 0, audio_errors.shape[0])]
        turn = wrap(beta + a_err)
        head_err = bias + _tn(ks[1], (), cfg.gyro_white, t)
        pose = pose.at[2].set(wrap(pose[2] + turn + head_err))
        var_th = cfg.gyro_bias**2 + k * cfg.gyro_walk**2 + cfg.gyro_white**2
        bnd_th = t * (cfg.gyro_bias + k * cfg.gyro_walk + cfg.gyro_white)
        ekf = ekf_turn(ekf, turn, var_th)
        ell = ell_turn(ell, turn, bnd_th)
        dr = dr.at[2].set(wrap(dr[2] + turn))
        # (2) place landmark k
        lm = pose[:2] + cfg.offset * _u(pose[2]) + _tn(ks[2], (2,), cfg.place_sd, t)
        lms = lms.at[k].set(lm)
        lm_dr = lm_dr.at[k].set(dr[:2] + cfg.offset * _u(dr[2]))
        ekf = ekf_place(ekf, k, cfg.offset, cfg.place_sd**2)
        ell = ell_place(ell, k, cfg.offset, t * cfg.place_sd * jnp.sqrt(2.0))
        # (3) bearings of the placed landmarks in range
        d = lms - pose[:2]
        rng = jnp.sqrt(jnp.sum(d * d, axis=1))
        z = wrap(jnp.arctan2(d[:, 1], d[:, 0]) - pose[2]
                 + _tn(ks[3], (n_lm,), cfg.bearing_sd, t))
        seen = (jnp.arange(n_lm) <= k) & (rng <= cfg.max_range)

        def obs(c, j):
            e, s = c
            e = ekf_bearing(e, j, z[j], cfg.bearing_sd**2, seen[j])
            s = ell_bearing(s, j, z[j], t * cfg.bearing_sd, seen[j])
            return (e, s), None

        (ekf, ell), _ = jax.lax.scan(obs, (ekf, ell), jnp.arange(n_lm))
        x_true = jnp.concatenate([pose, lms.reshape(-1)])
        inside = contains(ell, x_true, tol=1e-6)
        out = (pose, dr, ekf.mean[:3], ell.center[:3], ekf.cov[:2, :2], ell.shape[:2, :2], spk,
               a_err, inside)
        # (4) drive towards the speaker
        rel = spk - pose[:2]
        dist = jnp.clip(jnp.sqrt(jnp.sum(rel * rel)) - cfg.follow_distance, 0.0, cfg.step_max)
        meas = dist * (1.0 + scale) + _tn(ks[4], (), cfg.dist_sd, t)
        pose = pose.at[:2].add(dist * _u(pose[2]))
        ekf = ekf_drive(ekf, meas, (dist * cfg.scale_sd) ** 2 + cfg.dist_sd**2)
        d_bound = (t * cfg.scale_sd * (meas + t * cfg.dist_sd) / (1.0 - t * cfg.scale_sd)
                   + t * cfg.dist_sd)
        ell = ell_drive(ell, meas, d_bound)
        dr = dr.at[:2].add(meas * _u(dr[2]))
        bias = bias + _tn(ks[5], (), cfg.gyro_walk, t)
        # the speaker walks on, reflected at the walls (0.5 m margin)
        spk_dir = spk_dir + cfg.speaker_turn_sd * jax.random.normal(ks[6])
        nxt = spk + cfg.speaker_step * _u(spk_dir)
        lo, hi = jnp.array([0.5, 0.5]), jnp.array([lx - 0.5, ly - 0.5])
        nxt = jnp.where(nxt < lo, 2 * lo - nxt, jnp.where(nxt > hi, 2 * hi - nxt, nxt))
        bounced = jnp.any((spk + cfg.speaker_step * _u(spk_dir) < lo)
                          | (spk + cfg.speaker_step * _u(spk_dir) > hi))
        spk_dir = jnp.where(bounced, spk_dir + jnp.pi, spk_dir)
        return (pose, nxt, spk_dir, bias, lms, dr, lm_dr, ekf, ell), out

    xs = (jnp.arange(k_n), jax.random.split(keys[2], k_n))
    final, outs = jax.lax.scan(stop, carry0, xs)
    pose, dr_p, ekf_p, ell_p, ekf_c, ell_q, spk, a_err, inside = outs
    _, _, _, _, lms, _, lm_dr, ekf_f, ell_f = final
    return FollowRun(pose, dr_p, ekf_p, ell_p, ekf_c, ell_q, lms, lm_dr,
                     ekf_f.mean[3:].reshape(n_lm, 2), ell_f.center[3:].reshape(n_lm, 2), spk,
                     a_err, inside)
