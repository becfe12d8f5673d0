"""The robot's motion: AV-SSLT's motion module (eq. 10), differential-drive steps that keep
clear of walls and people, and the camera's face-verification model.

``motion_direction`` is eq. 10 of the paper,
``(x, y) = V (W ⊙ ζ̄) / ||V (W ⊙ ζ̄)||``, with ``V`` the unit vector toward the target and
the unit vectors *away from* each interferer (the paper: "a weighted sum of the direction of
the target sound source and the opposite directions of the other interfering sound
sources"), ``ζ̄`` their MUSIC responses and ``W`` the weights. ``drive`` integrates a
differential-drive robot (turn-rate and speed limits) toward that direction with
``lax.scan``; one episode per call, ``vmap`` for batches.

Vision is not simulated from images: there is no camera image here. Face verification is a
detector whose hit probability falls with the face's angle to the camera and with distance
(:func:`face_hit_probability`); people (bodies) inside the field of view are always seen.

References: Z. Shi, L. Zhang, D. Wang, Applied Sciences 13(10), 6056, 2023 (eqs. 9-11);
R. Siegwart, I. Nourbakhsh, "Introduction to Autonomous Mobile Robots", 2004 (kinematics).
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["Drive", "DriveState", "motion_direction", "drive", "face_hit_probability"]


def motion_direction(target_az, interf_az, interf_on, zeta_t, zeta_i, w_target: float,
                     w_interf: float):
    """Eq. 10: unit heading ``[2]`` from the target and interferer directions (world, rad).

    Args:
      target_az: scalar azimuth of the target; interf_az: ``[N]`` interferers'.
      interf_on: bool ``[N]`` (absent slots contribute nothing).
      zeta_t, zeta_i: MUSIC responses ``ζ̄`` of the target and ``[N]`` interferers.
      w_target, w_interf: the weights ``W``.
    """
    v_t = jnp.stack([jnp.cos(target_az), jnp.sin(target_az)])
    v_i = -jnp.stack([jnp.cos(interf_az), jnp.sin(interf_az)], axis=-1)  # away from them
    wz = jnp.where(interf_on, w_interf * zeta_i, 0.0)
    d = w_target * zeta_t * v_t + wz @ v_i
    return d / jnp.maximum(jnp.linalg.norm(d), 1e-12)


class Drive(NamedTuple):
    """Static driving parameters: speed (m/s), dt (s), turn rate (rad/s), clearances (m)."""

    speed: float = 0.5
    dt: float = 0.25
    turn_rate: float = 1.5
    wall_clearance: float = 0.4
    person_clearance: float = 0.6


class DriveState(NamedTuple):
    """Robot pose and progress: pose ``[3]`` (x, y, heading), done (bool), path (m)."""

    pose: jax.Array
    done: jax.Array
    path: jax.Array


@partial(jax.jit, static_argnames=("n_steps", "params"))
def drive(state: DriveState, goal, stop_distance, people, interf_az, interf_on, zeta_t,
          zeta_i, w_target, w_interf, room, *, n_steps: int, params: Drive):
    """``n_steps`` differential-drive steps toward ``goal`` by eq. 10 (one episode).

    The target direction is re-measured every step from the pose (the camera tracks the
    locked person); the interferers' world directions are held between DoA updates. The
    robot turns toward the commanded direction at most ``turn_rate·dt`` per step and
    advances ``speed·dt·max(cos(error), 0)``; positions are clipped to the walls minus
    ``wall_clearance`` and pushed out of a ``person_clearance`` disc around each person.
    It stops (done) once within ``stop_distance`` of the goal, and then faces it.

    Args:
      state: :class:`DriveState`; goal: ``[2]`` m; stop_distance: m.
      people: ``[P, 2]`` positions the robot must not run into.
      interf_az, interf_on, zeta_t, zeta_i, w_target, w_interf: as :func:`motion_direction`
        (``w_interf = 0``: straight to the target).
      room: ``[2]`` room size (m).

    Returns:
      the final :class:`DriveState` and the positions ``[n_steps, 2]`` visited.
    """
    lo = params.wall_clearance
    hi = room - params.wall_clearance

    def step(s: DriveState, _):
        p, h = s.pose[:2], s.pose[2]
        to_goal = goal - p
        dist = jnp.linalg.norm(to_goal)
        reached = s.done | (dist <= stop_distance)
        d = motion_direction(jnp.arctan2(to_goal[1], to_goal[0]), interf_az, interf_on,
                             zeta_t, zeta_i, w_target, w_interf)
        err = jnp.angle(jnp.exp(1j * (jnp.arctan2(d[1], d[0]) - h)))
        turn = jnp.clip(err, -params.turn_rate * params.dt, params.turn_rate * params.dt)
        h2 = h + turn
        adv = params.speed * params.dt * jnp.maximum(jnp.cos(err - turn), 0.0)
        adv = jnp.minimum(adv, jnp.maximum(dist - stop_distance, 0.0) + 1e-3)
        q = p + adv * jnp.stack([jnp.cos(h2), jnp.sin(h2)])
        off = q[None] - people
        r = jnp.linalg.norm(off, axis=-1, keepdims=True)
        push = jnp.where(r < params.person_clearance,
                         off / jnp.maximum(r, 1e-6) * (params.person_clearance - r), 0.0)
        q = jnp.clip(q + jnp.sum(push, axis=0), lo, hi)
        new_p = jnp.where(reached, p, q)
        to_goal2 = goal - new_p
        face = jnp.arctan2(to_goal2[1], to_goal2[0])
        new_h = jnp.where(reached, face, h2)
        path = s.path + jnp.linalg.norm(new_p - p)
        done2 = reached | (jnp.linalg.norm(to_goal2) <= stop_distance)
        new_h = jnp.where(done2, face, new_h)
        return DriveState(jnp.concatenate([new_p, new_h[None]]), done2, path), new_p

    return jax.lax.scan(step, state, None, length=n_steps)


def face_hit_probability(yaw_to_robot, distance, *, p_max: float, max_yaw: float,
                         full_range: float, max_range: float):
    """Probability that face verification recognises a person facing ``yaw_to_robot``.

    ``p = p_max · cos(yaw)·[|yaw| < max_yaw] · g(d)``, ``g = 1`` up to ``full_range`` m,
    falling linearly to 0 at ``max_range``: a frontal face close by is recognised with
    ``p_max``, a profile rarely, a back never (the paper's failure case); a small face far
    away neither. ``yaw_to_robot`` is the angle (rad) between the person's facing direction
    and the direction from the person to the robot.
    """
    yaw = np.abs(np.asarray(yaw_to_robot, np.float64))
    d = np.asarray(distance, np.float64)
    g = np.clip((max_range - d) / max(max_range - full_range, 1e-9), 0.0, 1.0)
    return p_max * np.where(yaw < max_yaw, np.cos(yaw), 0.0) * g
