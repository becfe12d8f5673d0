"""Flight sessions: a ground robot with a pan-tilt camera follows a teleoperated quadrotor.

Every trajectory is a smooth random function of time (a sum of random
sinusoids, i.e. band-limited noise), so a session is evaluated at any frame
time without a sequential scan. The robot drives slowly in the free middle of
the lab; the quadrotor flies 3-D paths within ``max_range`` of the robot; the
turret tracks the quadrotor with a lag and a smooth pointing error, so the
quadrotor sometimes leaves the field of view (those frames are dropped, as in
the paper). Rotor speeds follow the motion: the collective thrust balances
gravity plus the acceleration, and the attitude change is made by a speed
difference across the rotors.

References: M. Nava et al., "Learning Visual Localization of a Quadrotor Using
Its Noise as Self-Supervision", IEEE RA-L 7(2), 2022 (sessions of teleoperated
flight within 3 m of a RoboMaster S1); R. Mahony, V. Kumar, P. Corke,
"Multirotor Aerial Vehicles", IEEE Robotics & Automation Magazine 19(3), 2012
(thrust proportional to the squared rotor speed).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxssl.experiments.sound_pretext.camera import Camera, Drone

__all__ = ["Motion", "FlightParams", "random_motion", "state_at", "GRAVITY", "N_TERMS"]

GRAVITY = 9.81
#: Sinusoids per random trajectory component.
N_TERMS = 5


class FlightParams(NamedTuple):
    """Static flight-model constants (documented defaults).

    ``robot_speed`` m/s (RoboMaster S1 indoor teleoperation), ``min_range``/``max_range`` m
    (quadrotor distance from the camera), ``lag`` s (turret tracking lag), ``aim_error``
    rad (s.d. of the turret pointing error), ``cam_height`` m (S1 turret camera),
    ``hover_rpm`` (rotor speed at hover), ``tilt_gain`` (relative rotor speed difference per
    g of horizontal acceleration).
    """
    robot_speed: float = 0.25
    min_range: float = 0.5
    max_range: float = 3.0
    lag: float = 0.4
    aim_error: float = 0.30
    cam_height: float = 0.35
    hover_rpm: float = 16000.0
    tilt_gain: float = 0.15


class Motion(NamedTuple):
    """Random sinusoid coefficients of one session: each ``[n_comp, N_TERMS]``
    (``amp``, ``freq`` Hz, ``phase`` rad); components: robot x, y (2), drone range,
    azimuth, elevation (3), aim error yaw, pitch (2), yaw of the quadrotor (1)."""
    amp: jax.Array
    freq: jax.Array
    phase: jax.Array


def random_motion(key) -> Motion:
    """Draw a session's random trajectory coefficients (8 components).

    Args:
      key: PRNG key.

    Returns:
      :class:`Motion` with arrays ``[8, N_TERMS]``; amplitudes are unit-sum per
      component (the scale is applied in :func:`state_at`).
    """
    ka, kf, kp = jax.random.split(key, 3)
    # slow components for the robot base, faster for the quadrotor and the aim error
    lo = jnp.array([0.005, 0.005, 0.02, 0.02, 0.03, 0.08, 0.08, 0.02])[:, None]
    hi = jnp.array([0.03, 0.03, 0.15, 0.12, 0.2, 0.5, 0.5, 0.1])[:, None]
    freq = lo + (hi - lo) * jax.random.uniform(kf, (8, N_TERMS))
    amp = jax.random.uniform(ka, (8, N_TERMS), minval=0.2, maxval=1.0)
    amp = amp / amp.sum(-1, keepdims=True)
    phase = jax.random.uniform(kp, (8, N_TERMS), maxval=2 * jnp.pi)
    return Motion(amp=amp, freq=freq, phase=phase)


def _wave(m: Motion, t):
    """The 8 components ``[8]`` in [-1, 1] at time ``t`` (s)."""
    return jnp.sum(m.amp * jnp.sin(2 * jnp.pi * m.freq * t + m.phase), axis=-1)


def _drone_pos(m: Motion, t, room, fp: FlightParams):
    w = _wave(m, t)
    margin = 1.4
    center = room[:2] / 2
    half = jnp.maximum(room[:2] / 2 - margin, 0.1)
    robot = jnp.concatenate([center + half * w[0:2], jnp.array([fp.cam_height])])
    rng = fp.min_range + (fp.max_range - fp.min_range) * (0.5 + 0.5 * w[2])
    az = jnp.pi * w[3] * 2.0
    el = 0.55 * w[4] + 0.25
    rel = rng * jnp.stack([jnp.cos(el) * jnp.cos(az), jnp.cos(el) * jnp.sin(az), jnp.sin(el)])
    lo = jnp.array([0.25, 0.25, 0.2])
    hi = room - jnp.array([0.25, 0.25, 0.4])
    return robot, jnp.clip(robot + rel, lo, hi), w


def state_at(m: Motion, t, room, fp: FlightParams = FlightParams()):
    """Camera, quadrotor and rotor speeds of a session at time ``t``.

    Args:
      m: the session's :class:`Motion`; t: time (s); room: ``[3]`` lab size (m);
      fp: :class:`FlightParams`.

    Returns:
      ``(camera, drone, rotor_rpm [4], robot_speed)``: the turret camera pose,
      the quadrotor pose, the four rotor speeds (rpm) and the robot's ground
      speed (m/s, drives the ego-noise).
    """
    robot, pos, w = _drone_pos(m, t, room, fp)
    robot_l, pos_l, _ = _drone_pos(m, t - fp.lag, room, fp)
    # the turret aims where the quadrotor was `lag` seconds ago, with a smooth error
    rel = pos_l - robot_l
    yaw = jnp.arctan2(rel[1], rel[0]) + fp.aim_error * 1.6 * w[5]
    pitch = jnp.arctan2(rel[2], jnp.linalg.norm(rel[:2])) + 0.6 * fp.aim_error * w[6]
    cam = Camera(pos=robot, yaw=yaw, pitch=pitch)
    # acceleration and the robot's velocity by central differences
    h = 0.05
    p_prev = _drone_pos(m, t - h, room, fp)[1]
    p_next = _drone_pos(m, t + h, room, fp)[1]
    acc = (p_next - 2 * pos + p_prev) / h ** 2
    r_prev = _drone_pos(m, t - h, room, fp)[0]
    r_next = _drone_pos(m, t + h, room, fp)[0]
    speed = jnp.linalg.norm(r_next - r_prev) / (2 * h)
    yaw_d = 1.2 * jnp.pi * w[7]
    thrust = acc + jnp.array([0.0, 0.0, GRAVITY])
    tilt = jnp.stack([jnp.arctan2(-thrust[1], thrust[2]), jnp.arctan2(thrust[0], thrust[2])])
    drone = Drone(pos=pos, yaw=yaw_d, tilt=tilt)
    # rotor speeds: collective thrust ~ sum(omega^2), attitude by a speed difference
    arms = jnp.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]]) / jnp.sqrt(2.0)
    cy, sy = jnp.cos(yaw_d), jnp.sin(yaw_d)
    arm_xy = jnp.stack([arms[:, 0] * cy - arms[:, 1] * sy, arms[:, 0] * sy + arms[:, 1] * cy], -1)
    collective = jnp.sqrt(jnp.linalg.norm(thrust) / GRAVITY)
    diff = -fp.tilt_gain * (arm_xy @ acc[:2]) / GRAVITY
    rpm = fp.hover_rpm * collective * (1.0 + diff)
    return cam, drone, rpm, speed
