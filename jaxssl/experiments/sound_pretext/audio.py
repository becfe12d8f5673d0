"""Quadrotor noise at a coincident XY pair of cardioids in a shoebox room, in JAX.

The drone is a stationary source over one 0.15 s window, so the received
signal is rendered in the frequency domain on an ``n_fft``-point grid (the
exact steady state of a periodic source): ``Y_c(f) = H_c(f) X(f) + late_c(f) +
room noise + ego noise``, then ``y_c = irfft(Y_c)`` and the first
``n_window`` samples are the window that the features see.

* ``X``: four rotors, each a blade-pass harmonic series (``blades * rpm / 60``
  Hz and its multiples, random phases) plus broadband noise, both scaled by
  ``(rpm / hover_rpm)^3`` (rotor noise pressure grows with tip speed cubed); the
  rotors sit within 6 cm of each other, so they share one transfer function.
* ``H_c``: image sources of a shoebox (Allen & Berkley) up to ``ism_order``,
  each with amplitude ``prod(beta^n) / (4 pi r)``, delay ``r / c`` and the
  cardioid gain ``p + (1 - p) cos(theta)`` of capsule ``c`` (capsules at
  +-45 deg yaw of the camera axis, pitched with the camera).
* ``late_c``: the energy of the images of order ``ism_order+1 .. late_order``
  (per capsule, with directivity) as incoherent noise shaped by ``X``, with
  the diffuse-field coherence of two coincident cardioids 90 deg apart
  (0.75) between the capsules.
* room noise: diffuse pink noise (ventilation); ego-noise: the robot's wheel
  motors, a harmonic series rising with speed plus low-pass noise, the same
  in both capsules (structure-borne, at the mount).

References: J. B. Allen, D. A. Berkley, "Image method for efficiently
simulating small-room acoustics", JASA 65(4), 1979; R. Scheibler et al.,
"Pyroomacoustics", ICASSP 2018 (same amplitude convention and cardioid
pattern); G. W. Elko, "Spatial coherence functions for differential
microphones in isotropic noise fields", in Microphone Arrays, Springer 2001.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.experiments.sound_pretext.camera import Camera, camera_axes

__all__ = [
    "AudioParams",
    "RoomAcoustics",
    "image_table",
    "image_sources",
    "capsule_axes",
    "cardioid_gain",
    "transfer",
    "late_energy",
    "xy_coherence",
    "rotor_spectrum",
    "render_window",
    "spl_to_pa",
]


class AudioParams(NamedTuple):
    """Static audio constants (documented defaults).

    ``fs`` Hz, ``n_fft`` (steady-state period, samples), ``n_window`` (0.15 s), ``f_max`` Hz
    (capsule/ADC band limit), ``blades`` per rotor, ``drone_db`` (rotor noise at 1 m, free
    field, at hover, dB SPL), ``tonal_share`` (harmonic share of the rotor power),
    ``room_db`` / ``ego_db`` (room noise, and ego-noise at ``ego_speed`` m/s, dB SPL),
    ``ism_order`` / ``late_order`` (coherent / energy-only image orders), ``c`` m/s,
    ``pattern`` (first-order pattern ``p``: 0.5 cardioid), ``capsule_deg`` (capsule yaw
    off the camera axis).
    """
    fs: float = 44100.0
    n_fft: int = 8192
    n_window: int = 6615
    f_max: float = 16000.0
    blades: int = 2
    drone_db: float = 68.0
    tonal_share: float = 0.5
    room_db: float = 40.0
    ego_db: float = 52.0
    ego_speed: float = 0.5
    ism_order: int = 3
    late_order: int = 12
    c: float = 343.0
    pattern: float = 0.5
    capsule_deg: float = 45.0


class RoomAcoustics(NamedTuple):
    """A shoebox: ``size [3]`` m and wall pressure reflection factors ``beta [6]``
    (x=0, x=Lx, y=0, y=Ly, floor, ceiling), ``beta = sqrt(1 - alpha)``."""
    size: jax.Array
    beta: jax.Array


def spl_to_pa(db):
    """RMS pressure (Pa) of a level in dB SPL (re 20 uPa)."""
    return 20e-6 * 10.0 ** (jnp.asarray(db) / 20.0)


@functools.lru_cache(maxsize=16)
def image_table(order_lo: int, order_hi: int) -> np.ndarray:
    """Shoebox image indices with ``order_lo <= reflections <= order_hi``.

    Returns:
      int32 ``[n_images, 6]``: ``(n_x, q_x, n_y, q_y, n_z, q_z)``; per axis the
      image is at ``(1 - 2q) s + 2 n L`` and has ``|n - q|`` reflections on the
      wall at 0 and ``|n|`` on the wall at ``L``.
    """
    rows = []
    rng = range(-(order_hi // 2) - 1, order_hi // 2 + 2)
    for nx in rng:
        for qx in (0, 1):
            ox = abs(nx - qx) + abs(nx)
            if ox > order_hi:
                continue
            for ny in rng:
                for qy in (0, 1):
                    oy = abs(ny - qy) + abs(ny)
                    if ox + oy > order_hi:
                        continue
                    for nz in rng:
                        for qz in (0, 1):
                            o = ox + oy + abs(nz - qz) + abs(nz)
                            if order_lo <= o <= order_hi:
                                rows.append((nx, qx, ny, qy, nz, qz))
    return np.asarray(rows, dtype=np.int32).reshape(-1, 6)


def image_sources(src, room: RoomAcoustics, table):
    """Image positions ``[n, 3]`` (m) and reflection gains ``[n]`` of a source ``[3]``."""
    t = jnp.asarray(table)
    n, q = t[:, 0::2], t[:, 1::2]
    pos = (1 - 2 * q) * src + 2 * n * room.size
    counts = jnp.stack([jnp.abs(n - q), jnp.abs(n)], axis=-1).reshape(-1, 6)  # x0,xL,y0,...
    gain = jnp.prod(room.beta ** counts, axis=-1)
    return pos, gain


def capsule_axes(cam: Camera, capsule_deg: float = 45.0):
    """Unit axes ``[2, 3]`` of the left and right capsules of an XY pair on the camera."""
    fwd, right, _ = camera_axes(cam.yaw, cam.pitch)
    a = np.deg2rad(capsule_deg)
    return jnp.stack([np.cos(a) * fwd - np.sin(a) * right, np.cos(a) * fwd + np.sin(a) * right])


def cardioid_gain(direction, axes, p: float = 0.5):
    """First-order pattern gains ``[2, n]``: ``p + (1 - p) cos`` of the angle to each axis.

    Args:
      direction: ``[n, 3]`` vectors from the capsule towards the (image) sources.
      axes: ``[2, 3]`` unit capsule axes; p: 0.5 cardioid, 1 omni, 0 figure-of-eight.
    """
    u = direction / jnp.maximum(jnp.linalg.norm(direction, axis=-1, keepdims=True), 1e-9)
    return p + (1 - p) * (axes @ u.T)


def transfer(src, mic, axes, room: RoomAcoustics, freqs, *, order: int, c: float = 343.0,
             p: float = 0.5):
    """Frequency response ``[2, n_freqs]`` (complex, 1/m) from a source to the two capsules.

    Args:
      src, mic: ``[3]`` positions (m) inside the room; axes: ``[2, 3]`` capsule axes.
      room: :class:`RoomAcoustics`; freqs: ``[n_freqs]`` Hz.
      order: highest image order (static); c: speed of sound; p: capsule pattern.

    Returns:
      ``H[c, f] = sum_i beta_i D_c(u_i) exp(-j 2 pi f r_i / c) / (4 pi r_i)``.
    """
    pos, gain = image_sources(src, room, image_table(0, order))
    rel = pos - mic
    r = jnp.linalg.norm(rel, axis=-1)
    amp = cardioid_gain(rel, axes, p) * (gain / (4 * jnp.pi * r))  # [2, n]
    phase = -2 * jnp.pi * freqs[None, :] * (r / c)[:, None]  # [n, F]
    e = jax.lax.complex(jnp.cos(phase), jnp.sin(phase))
    return amp.astype(e.dtype) @ e


def late_energy(src, mic, axes, room: RoomAcoustics, *, order_lo: int, order_hi: int,
                p: float = 0.5):
    """Energy ``[2]`` (1/m^2) of the images of order ``order_lo..order_hi`` at each capsule.

    ``sum_i (beta_i D_c(u_i) / (4 pi r_i))^2``: the power gain of the late
    reverberation for a stationary source (incoherent sum over images).
    """
    pos, gain = image_sources(src, room, image_table(order_lo, order_hi))
    rel = pos - mic
    r = jnp.linalg.norm(rel, axis=-1)
    amp = cardioid_gain(rel, axes, p) * (gain / (4 * jnp.pi * r))
    return jnp.sum(amp ** 2, axis=-1)


def xy_coherence(p: float = 0.5, angle_deg: float = 90.0) -> float:
    """Diffuse-field coherence of two coincident first-order capsules ``angle_deg`` apart.

    ``(p^2 + (1-p)^2 cos(angle) / 3) / (p^2 + (1-p)^2 / 3)`` (Elko 2001); 0.75 for XY cardioids.
    """
    ca = float(np.cos(np.deg2rad(angle_deg)))
    return (p * p + (1 - p) ** 2 * ca / 3) / (p * p + (1 - p) ** 2 / 3)


def _cnoise(key, shape):
    kr, ki = jax.random.split(key)
    return jax.lax.complex(jax.random.normal(kr, shape), jax.random.normal(ki, shape)) / np.sqrt(2)


def _rms_of(spec, n_fft):
    """RMS of the real signal ``irfft(spec, n_fft)`` (Parseval, one-sided, DC/Nyquist ignored)."""
    return jnp.sqrt(2 * jnp.sum(jnp.abs(spec) ** 2)) / n_fft


def rotor_spectrum(key, rpm, ap: AudioParams, hover_rpm: float):
    """One-sided spectrum ``[n_fft//2 + 1]`` (Pa at 1 m, free field) of the four rotors.

    Args:
      key: PRNG key (phases, harmonic levels, broadband noise).
      rpm: ``[4]`` rotor speeds; ap: :class:`AudioParams`; hover_rpm: the reference speed
        at which the rotors together give ``ap.drone_db`` at 1 m.
    """
    n_bins = ap.n_fft // 2 + 1
    df = ap.fs / ap.n_fft
    freqs = jnp.arange(n_bins) * df
    kp, kl, kn = jax.random.split(key, 3)
    bpf = ap.blades * rpm / 60.0  # [4]
    n_harm = int(ap.f_max // (ap.blades * 0.6 * hover_rpm / 60.0))
    k = jnp.arange(1, n_harm + 1)
    f_h = bpf[:, None] * k[None, :]  # [4, K]
    lvl = k ** -0.7 * jnp.exp(0.3 * jax.random.normal(kl, f_h.shape))
    lvl = lvl * (f_h < ap.f_max)
    bins = jnp.clip(jnp.round(f_h / df).astype(jnp.int32), 0, n_bins - 1)
    ph = jax.random.uniform(kp, f_h.shape, maxval=2 * jnp.pi)
    tones = jnp.zeros(n_bins, jnp.complex64).at[bins.reshape(-1)].add(
        (lvl * jax.lax.complex(jnp.cos(ph), jnp.sin(ph))).reshape(-1).astype(jnp.complex64))
    # broadband: flat to 2 kHz, then -3 dB/octave, band-limited
    shape = jnp.where(freqs < 2000.0, 1.0, jnp.sqrt(2000.0 / jnp.maximum(freqs, 1.0)))
    shape = shape * (freqs >= 50.0) * (freqs <= ap.f_max)
    scale_r = (rpm / hover_rpm) ** 3  # [4]
    bb = _cnoise(kn, (4, n_bins)) * shape * scale_r[:, None]
    tones_ref = _rms_of(tones, ap.n_fft)
    target = spl_to_pa(ap.drone_db)
    # calibrate at hover: tones and broadband each carry their share of the power
    bb_ref = jnp.sqrt(2 * 4 * jnp.sum(shape ** 2)) / ap.n_fft
    tone_gain = jnp.sqrt(ap.tonal_share) * target / jnp.maximum(tones_ref, 1e-12)
    bb_gain = jnp.sqrt(1 - ap.tonal_share) * target / bb_ref
    tone_lvl = jnp.mean(scale_r)
    return tone_gain * tone_lvl * tones + bb_gain * bb.sum(0)


def _pink(key, ap: AudioParams, n_ch: int):
    n_bins = ap.n_fft // 2 + 1
    freqs = jnp.arange(n_bins) * ap.fs / ap.n_fft
    shape = (freqs >= 50.0) * (freqs <= ap.f_max) / jnp.sqrt(jnp.maximum(freqs, 50.0))
    spec = _cnoise(key, (n_ch, n_bins)) * shape
    return spec, jnp.sqrt(2 * jnp.sum(shape ** 2)) / ap.n_fft


def _ego(key, speed, ap: AudioParams):
    """Ego-noise spectrum ``[n_bins]`` (Pa at the mount) of the robot's wheel motors."""
    n_bins = ap.n_fft // 2 + 1
    df = ap.fs / ap.n_fft
    freqs = jnp.arange(n_bins) * df
    kp, kn = jax.random.split(key)
    rel = jnp.clip(speed / ap.ego_speed, 0.0, 2.0)
    f0 = 90.0 + 400.0 * rel
    k = jnp.arange(1, 13)
    bins = jnp.clip(jnp.round(f0 * k / df).astype(jnp.int32), 0, n_bins - 1)
    ph = jax.random.uniform(kp, (12,), maxval=2 * jnp.pi)
    tones = jnp.zeros(n_bins, jnp.complex64).at[bins].add(
        (k ** -1.0 * jax.lax.complex(jnp.cos(ph), jnp.sin(ph))).astype(jnp.complex64))
    lp = 1.0 / jnp.sqrt(1.0 + (freqs / 1500.0) ** 4) * (freqs >= 30.0)
    bb = _cnoise(kn, (n_bins,)) * lp
    spec = tones / _rms_of(tones, ap.n_fft) + bb / (jnp.sqrt(2 * jnp.sum(lp ** 2)) / ap.n_fft)
    # level: ap.ego_db at ego_speed, 20 dB lower at standstill (gimbal and electronics)
    level = spl_to_pa(ap.ego_db - 20.0 + 20.0 * jnp.minimum(rel, 1.0)) / np.sqrt(2.0)
    return level * spec


def render_window(key, src, cam: Camera, room: RoomAcoustics, rpm, robot_speed,
                  ap: AudioParams = AudioParams(), hover_rpm: float = 16000.0):
    """The stereo window ``[2, n_window]`` (Pa) heard by the XY pair on the camera.

    Args:
      key: PRNG key; src: ``[3]`` quadrotor position (m); cam: the camera (the pair sits at
        ``cam.pos``, capsules yawed +-``ap.capsule_deg`` and pitched with the camera);
      room: :class:`RoomAcoustics`; rpm: ``[4]`` rotor speeds; robot_speed: m/s;
      ap: :class:`AudioParams`; hover_rpm: rotor speed at hover.

    Returns:
      float32 ``[2, n_window]`` (left, right).
    """
    kx, kl, kr, ke = jax.random.split(key, 4)
    n_bins = ap.n_fft // 2 + 1
    freqs = jnp.arange(n_bins) * ap.fs / ap.n_fft
    axes = capsule_axes(cam, ap.capsule_deg)
    x = rotor_spectrum(kx, rpm, ap, hover_rpm)
    band = freqs <= ap.f_max
    h = transfer(src, cam.pos, axes, room, freqs, order=ap.ism_order, c=ap.c, p=ap.pattern)
    y = h * x[None, :] * band
    e_late = late_energy(src, cam.pos, axes, room, order_lo=ap.ism_order + 1,
                         order_hi=ap.late_order, p=ap.pattern)
    rho = xy_coherence(ap.pattern, 2 * ap.capsule_deg)
    n = _cnoise(kl, (2, n_bins))
    mixed = jnp.stack([n[0], rho * n[0] + np.sqrt(1 - rho * rho) * n[1]])
    y = y + jnp.sqrt(e_late)[:, None] * x[None, :] * mixed
    pink, pink_rms = _pink(kr, ap, 2)
    pink = jnp.stack([pink[0], rho * pink[0] + np.sqrt(1 - rho * rho) * pink[1]])
    y = y + spl_to_pa(ap.room_db) / pink_rms * pink
    y = y + _ego(ke, robot_speed, ap)[None, :] * jnp.array([[1.0], [0.9]])
    sig = jnp.fft.irfft(y, n=ap.n_fft, axis=-1)
    return sig[:, :ap.n_window].astype(jnp.float32)
