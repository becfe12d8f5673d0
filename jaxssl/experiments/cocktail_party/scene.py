"""The cocktail-party office: random episodes (talkers, TV, robot pose), the source signals
of one recording, and the robot's microphone arrays.

An episode is a 10.5 x 10.5 m office (AV-SSLT's room) with ``n_talkers`` people in
conversation at random positions (at least ``min_separation_m`` apart, facing the group's
centre), a TV against a random wall, and the robot at a random position and heading with
the target (the talker who says the keyword) outside the camera's field of view. Every
draw comes from ``numpy.random.default_rng([seed, episode, stream])``, so an episode is the
same whatever the batch size or the number of episodes.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxssl import arrays

__all__ = ["Episode", "draw_episode", "array_offsets", "ARRAYS", "talk_signal", "tv_signal",
           "rng_of", "bearing", "wrap"]

#: Mic arrays in the robot frame (x forward, y left), metres: the PlayStation-Eye-like
#: 4-mic linear array (2 cm pitch, across the robot, so its broadside looks forward) and
#: the 16-mic uniform circular array (radius 9 cm).
ARRAYS = {
    "ps_eye": lambda: arrays.ula(4, 0.02, heading=np.pi / 2),
    "uca16": lambda: arrays.uca(16, 0.09),
}


def array_offsets(kind: str) -> np.ndarray:
    """``[n_mics, 3]`` mic offsets from the array centre in the robot frame (z = 0)."""
    return np.asarray(ARRAYS[kind](), np.float64)


def wrap(a):
    """Angle(s) wrapped to (-π, π]."""
    return np.angle(np.exp(1j * np.asarray(a, np.float64)))


def bearing(src_xy, pos_xy):
    """World-frame azimuth (rad) from ``pos_xy [..., 2]`` to ``src_xy [..., 2]``."""
    d = np.asarray(src_xy) - np.asarray(pos_xy)
    return np.arctan2(d[..., 1], d[..., 0])


def rng_of(seed: int, episode: int, stream: int) -> np.random.Generator:
    """The NumPy generator of one (episode, stream): independent of batching."""
    return np.random.default_rng([int(seed), int(episode), int(stream)])


class Episode(NamedTuple):
    """One drawn episode (NumPy).

    Attributes:
      talkers: ``[n_talkers, 2]`` positions (m); facing: ``[n_talkers]`` yaw (rad).
      speakers: ``[n_talkers]`` indices into the speaker list; target: index of the
        keyword talker in ``talkers``.
      tv: ``[2]`` TV position (m).
      start: ``[3]`` robot pose ``(x, y, heading)``.
    """

    talkers: np.ndarray
    facing: np.ndarray
    speakers: np.ndarray
    target: int
    tv: np.ndarray
    start: np.ndarray


def draw_episode(rng: np.random.Generator, *, size, n_talkers: int, n_speakers: int,
                 min_separation: float, wall_margin: float, fov: float,
                 target_speaker: int | None = None, max_tries: int = 10000) -> Episode:
    """Draw talkers, TV and the robot's start pose (rejection sampling).

    Args:
      rng: NumPy generator.
      size: ``(Lx, Ly)`` room size, m.
      n_talkers: people in the room; n_speakers: voices to choose them from.
      min_separation: least distance between any two of talkers, TV and robot (m).
      wall_margin: least distance of talkers and robot from a wall (m).
      fov: camera field of view (rad): the target starts outside ``±fov/2``.
      target_speaker: force this voice to be the keyword talker (None: random).
    """
    lx, ly = float(size[0]), float(size[1])
    lo, hi = np.array([wall_margin, wall_margin]), np.array([lx - wall_margin, ly - wall_margin])
    for _ in range(max_tries):
        t = rng.uniform(lo, hi, size=(n_talkers, 2))
        d = np.linalg.norm(t[:, None] - t[None], axis=-1) + np.eye(n_talkers) * 1e9
        if d.min() >= min_separation:
            break
    else:
        raise ValueError(f"sources.min_separation_m: cannot place {n_talkers} talkers "
                         f"{min_separation} m apart in a {lx} x {ly} m room")
    centre = t.mean(axis=0)
    facing = bearing(centre, t) + rng.normal(0.0, np.deg2rad(30.0), n_talkers)
    if target_speaker is None:
        spk = rng.choice(n_speakers, n_talkers, replace=False)
        target = int(rng.integers(n_talkers))
    else:
        others = np.setdiff1d(np.arange(n_speakers), [target_speaker])
        spk = np.concatenate([[target_speaker], rng.choice(others, n_talkers - 1,
                                                          replace=False)])
        perm = rng.permutation(n_talkers)
        spk, target = spk[perm], int(np.argmax(perm == 0))
    for _ in range(max_tries):  # the TV stands 0.3 m in front of a random wall
        wall = rng.integers(4)
        u = rng.uniform(1.0, (lx if wall % 2 == 0 else ly) - 1.0)
        tv = [np.array([u, 0.3]), np.array([lx - 0.3, u]), np.array([u, ly - 0.3]),
              np.array([0.3, u])][wall]
        if np.linalg.norm(t - tv, axis=-1).min() >= min_separation:
            break
    else:
        raise ValueError("sources: no room for the TV away from the talkers")
    people = np.vstack([t, tv[None]])
    for _ in range(max_tries):
        p = rng.uniform(lo, hi)
        if np.linalg.norm(people - p, axis=-1).min() < min_separation:
            continue
        h = rng.uniform(-np.pi, np.pi)
        if abs(wrap(bearing(t[target], p) - h)) > fov / 2:
            break
    else:
        raise ValueError("robot: no start pose away from the sources")
    return Episode(t, facing, np.asarray(spk, np.int64), target, tv, np.array([p[0], p[1], h]))


def talk_signal(rng: np.random.Generator, words: list[np.ndarray], n: int, start: int,
                first: np.ndarray | None = None, gap=(0.05, 0.2), fs: int = 16000):
    """A continuous talk stream ``[n]``: random words from ``words`` from sample ``start`` on.

    Words follow each other with uniform gaps of ``gap`` seconds; ``first`` (e.g. the
    keyword) is said first. Unit RMS per word.
    """
    out = np.zeros(n, np.float32)
    pos = start
    queue = [first] if first is not None else []
    while pos < n:
        w = queue.pop() if queue else words[int(rng.integers(len(words)))]
        m = min(len(w), n - pos)
        out[pos:pos + m] = w[:m]
        pos += m + int(rng.uniform(*gap) * fs)
    return out


def tv_signal(rng: np.random.Generator, clips: list[np.ndarray], n: int, *,
              music_db: float = -6.0):
    """A TV programme ``[n]``: a random speech clip (not one of the talkers' voices, unit
    RMS) over pink noise ``music_db`` dB below it, from the first sample on."""
    clip = clips[int(rng.integers(len(clips)))]
    off = int(rng.integers(max(len(clip) - n, 1)))
    s = np.zeros(n, np.float64)
    m = min(n, len(clip) - off)
    s[:m] = clip[off:off + m]
    white = rng.standard_normal(n)
    f = np.fft.rfftfreq(n)
    pink = np.fft.irfft(np.fft.rfft(white) / np.sqrt(np.maximum(f, 1.0 / n)), n)
    pink /= np.sqrt(np.mean(pink**2))
    s = s / max(np.sqrt(np.mean(s**2)), 1e-12) + 10 ** (music_db / 20) * pink
    return (s / np.sqrt(np.mean(s**2))).astype(np.float32)
