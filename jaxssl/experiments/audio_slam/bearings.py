"""Speaker bearings from a ReSpeaker-like circular array by GCC-PHAT over mic pairs.

Each pair's GCC-PHAT delay (:func:`jaxssl.doa.tdoa`) gives the cosine of the
angle between the source direction and the pair's axis, hence two candidate
azimuths (front/back). Pairs without a valid delay (a silent or dead mic:
``tdoa(..., with_valid=True)``) are dropped. The candidate of the valid pairs
whose predicted delays fit every valid pair best picks the side; each valid
pair's candidate nearest to it is kept and the circular median over them is the
bearing (the paper's median over pairs). A pool of bearing errors is rendered per robot pose with the
project's acoustics (image sources in a shoebox, diffuse noise) and real
speech.

References: Knapp & Carter, IEEE TASSP 1976 (GCC-PHAT); Seeed ReSpeaker
``mic_array.py`` (pairwise GCC-PHAT DOA); Lahemer & Rad, "An audio-based SLAM for
indoor environments: a robotic mixed reality presentation", Sensors 24, 2024, eqs. 8-12.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal

from jaxssl import arrays, doa
from jaxssl.acoustics import render_polygon
from jaxssl.scene.noise import diffuse_noise

__all__ = ["ArrayConfig", "array_bearing", "BearingPool", "render_bearing_pool", "MAX_MISSES"]

#: :func:`render_bearing_pool` gives up after this many poses in a row with no valid pair.
MAX_MISSES = 50


class ArrayConfig(NamedTuple):
    """The robot's array and the rendering settings."""

    n_mics: int = 6
    radius: float = 0.0463  # ReSpeaker 6-mic circular array
    height: float = 0.55  # array above the floor on a Nao-size robot (m)
    fs: int = 16000
    interp: int = 8
    c: float = 343.0
    room_height: float = 2.7
    absorption: float = 0.35
    ism_order: int = 6
    snr_db: float = 20.0
    clip_s: float = 0.5
    talker_height: float = 1.6


@partial(jax.jit, static_argnames=("fs", "max_lag", "interp", "c", "with_valid"))
def array_bearing(x, mic_xy, pairs, *, fs: int, max_lag: int, interp: int, c: float = 343.0,
                  with_valid: bool = False):
    """Azimuth of one source from GCC-PHAT delays of mic pairs (array frame).

    Only the pairs whose delay is valid (``jaxssl.doa.tdoa(..., with_valid=True)``: a
    non-zero, finite correlation peak; a silent or dead mic gives ``tau = 0`` and False)
    take part: in picking the side and in the median. With no valid pair the azimuth is
    NaN.

    Args:
      x: ``[M, T]`` mic signals.
      mic_xy: ``[M, 2]`` mic positions relative to the array centre (m).
      pairs: int ``[P, 2]`` mic index pairs.
      fs: sample rate (Hz); max_lag: largest delay searched (samples);
      interp: GCC interpolation; c: speed of sound (m/s).
      with_valid: also return the pairs' validity flags.

    Returns:
      ``(azimuth, taus)``: radians in (-pi, pi] (0 = +x of ``mic_xy``) and the
      pair delays ``[P]`` in seconds; with ``with_valid``, ``(azimuth, taus, valid)`` with
      ``valid`` bool ``[P]``.
    """
    i, j = pairs[:, 0], pairs[:, 1]
    taus, valid = jax.vmap(lambda a, b: doa.tdoa(a, b, fs=fs, max_lag=max_lag, interp=interp,
                                                 with_valid=True))(x[i], x[j])
    axis = mic_xy[j] - mic_xy[i]
    d = jnp.sqrt(jnp.sum(axis * axis, axis=1))
    alpha = jnp.arctan2(axis[:, 1], axis[:, 0])
    off = jnp.arccos(jnp.clip(c * taus / d, -1.0, 1.0))
    cand = jnp.concatenate([alpha + off, alpha - off])  # [2P]
    u = jnp.stack([jnp.cos(cand), jnp.sin(cand)], -1)  # [2P, 2]
    pred = (u @ axis.T) / c  # [2P, P]
    fit = jnp.sum(jnp.where(valid, (pred - taus) ** 2, 0.0), axis=1)  # over valid pairs
    fit = jnp.where(jnp.concatenate([valid, valid]), fit, jnp.inf)  # valid pairs' candidates
    best = cand[jnp.argmin(fit)]
    near = jnp.where(jnp.abs(_wrap(alpha + off - best)) <= jnp.abs(_wrap(alpha - off - best)),
                     alpha + off, alpha - off)
    dev = jnp.where(valid, _wrap(near - best), jnp.nan)
    az = jnp.where(jnp.any(valid), _wrap(best + jnp.nanmedian(dev)), jnp.nan)
    return (az, taus, valid) if with_valid else (az, taus)


def _wrap(a):
    return jnp.pi - jnp.mod(jnp.pi - a, 2.0 * jnp.pi)


class BearingPool(NamedTuple):
    """Rendered bearing estimates: errors ``[P]`` (rad), true bearings, distances (m)."""

    error: np.ndarray
    truth: np.ndarray
    distance: np.ndarray


def render_bearing_pool(seed: int, n: int, room, speech, cfg: ArrayConfig, *,
                        progress=None) -> BearingPool:
    """Render ``n`` robot poses with a talker 1-4 m away and estimate the bearing.

    Args:
      seed: poses, clip draws and noise.
      n: number of poses.
      room: ``(Lx, Ly)`` metres of the shoebox floor.
      speech: list of 1-D float clips at ``cfg.fs``.
      cfg: :class:`ArrayConfig`.
      progress: optional callable ``update(1)`` per pose (a tqdm bar).

    Returns:
      :class:`BearingPool`. A pose where no mic pair has a valid delay (a silent excerpt)
      is drawn again; :data:`MAX_MISSES` such poses in a row raise ``ValueError``.
    """
    rng = np.random.default_rng(seed)
    lx, ly = room
    corners = np.array([[0, 0], [lx, 0], [lx, ly], [0, ly]], float)
    a = cfg.absorption
    settings = dict(ism_order=cfg.ism_order, ray_tracing=False, air_absorption=True,
                    rir_max_len_s=0.3)
    local = arrays.uca(cfg.n_mics, cfg.radius)[:, :2]
    pairs = arrays.mic_pairs(cfg.n_mics)
    max_lag = int(np.ceil(2 * cfg.radius / cfg.c * cfg.fs)) + 1
    n_clip = int(cfg.clip_s * cfg.fs)
    err, tru, dist = [], [], []
    misses = 0  # poses in a row with no valid mic pair (a silent excerpt): drawn again
    while len(err) < n:
        p = rng.uniform([0.5, 0.5], [lx - 0.5, ly - 0.5])
        head = rng.uniform(-np.pi, np.pi)
        r, phi = rng.uniform(1.0, 4.0), rng.uniform(-np.pi, np.pi)
        s = p + r * np.array([np.cos(phi), np.sin(phi)])
        if not (0.3 <= s[0] <= lx - 0.3 and 0.3 <= s[1] <= ly - 0.3):
            continue
        mics = arrays.uca(cfg.n_mics, cfg.radius, center=(p[0], p[1], cfg.height),
                          heading=head)
        h = render_polygon(corners, cfg.room_height, [a] * 4, a, a, mics,
                           np.array([[s[0], s[1], cfg.talker_height]]), fs=cfg.fs,
                           settings=settings)[0]
        clip = speech[rng.integers(len(speech))]
        start = rng.integers(0, max(clip.size - n_clip, 1))
        src = clip[start: start + n_clip]
        y = np.stack([scipy.signal.fftconvolve(src, hm)[: src.size] for hm in h])
        noise = diffuse_noise(rng, mics, y.shape[1], cfg.fs)
        y = y + noise * np.sqrt(np.mean(y**2) / 10 ** (cfg.snr_db / 10))
        est, _ = array_bearing(jnp.asarray(y, jnp.float32), jnp.asarray(local, jnp.float32),
                               jnp.asarray(pairs), fs=cfg.fs, max_lag=max_lag,
                               interp=cfg.interp, c=cfg.c)
        if not np.isfinite(float(est)):
            misses += 1
            if misses >= MAX_MISSES:
                raise ValueError(f"speech: {misses} rendered poses in a row have no mic pair "
                                 f"with a valid GCC-PHAT delay; expected clips with speech")
            continue
        misses = 0
        true_b = np.arctan2(s[1] - p[1], s[0] - p[0]) - head
        err.append(float(_wrap(float(est) - true_b)))
        tru.append(float(_wrap(true_b)))
        dist.append(float(r))
        if progress is not None:
            progress(1)
    return BearingPool(np.asarray(err), np.asarray(tru), np.asarray(dist))
