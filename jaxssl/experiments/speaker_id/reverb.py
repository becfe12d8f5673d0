"""Utterances as a robot's microphone hears them in a room: RIR + diffuse noise at an SNR.

A bank of room impulse responses is rendered once with the project's
acoustics (:func:`jaxssl.acoustics.render_polygon`, image sources in a
shoebox room, no ray tracing) from talker positions 1-4 m from one
microphone; each utterance is convolved with a seeded draw from the bank and
noise (the project's diffuse-noise generator, one channel) is added at
``snr_db`` below the reverberant speech power.

References: Allen & Berkley, "Image method for efficiently simulating
small-room acoustics", JASA 1979; Habets & Gannot, JASA 2007 (diffuse noise).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.signal

from jaxssl.acoustics import render_polygon
from jaxssl.scene.noise import diffuse_noise

__all__ = ["RoomConfig", "rir_bank", "reverberate"]


class RoomConfig(NamedTuple):
    """The listening room.

    Attributes:
      size: ``(Lx, Ly, Lz)`` metres.
      absorption: energy absorption of every surface (0-1).
      mic: ``(x, y, z)`` of the microphone, metres.
      min_distance, max_distance: talker range, metres.
      talker_height: metres.
      n_rirs: positions rendered.
      ism_order: image-source order.
      noise_color: 'white' or 'pink'.
    """

    size: tuple = (6.0, 5.0, 2.7)
    absorption: float = 0.35
    mic: tuple = (3.0, 2.5, 1.0)
    min_distance: float = 1.0
    max_distance: float = 4.0
    talker_height: float = 1.6
    n_rirs: int = 32
    ism_order: int = 10
    noise_color: str = "pink"


def rir_bank(seed: int, room: RoomConfig, fs: int):
    """Render ``room.n_rirs`` RIRs from random talker positions 1-4 m from the mic.

    Returns:
      ``(rirs [n_rirs, taps] float32, distances [n_rirs] m)``.
    """
    rng = np.random.default_rng(seed)
    lx, ly, lz = room.size
    mic = np.asarray(room.mic, float)
    pos, dist = [], []
    while len(pos) < room.n_rirs:
        r = rng.uniform(room.min_distance, room.max_distance)
        a = rng.uniform(-np.pi, np.pi)
        p = np.array([mic[0] + r * np.cos(a), mic[1] + r * np.sin(a), room.talker_height])
        if 0.3 <= p[0] <= lx - 0.3 and 0.3 <= p[1] <= ly - 0.3:
            pos.append(p)
            dist.append(np.linalg.norm(p - mic))
    corners = np.array([[0, 0], [lx, 0], [lx, ly], [0, ly]], float)
    a = float(room.absorption)
    settings = dict(ism_order=room.ism_order, ray_tracing=False, air_absorption=True,
                    rir_max_len_s=0.5)
    h = render_polygon(corners, lz, [a] * 4, a, a, mic[None], np.asarray(pos), fs=fs,
                       settings=settings)
    return np.asarray(h[:, 0], np.float32), np.asarray(dist)


def reverberate(seed: int, audio, lengths, rirs, *, fs: int, snr_db: float,
                noise_color: str = "pink"):
    """Convolve each utterance with a random RIR of the bank and add noise at ``snr_db``.

    Args:
      seed: which RIR each utterance gets, and the noise.
      audio: ``[n_utt, T]`` zero-padded clean utterances; lengths: ``[n_utt]``.
      rirs: ``[n_rirs, taps]``.
      fs: sample rate (Hz).
      snr_db: speech-to-noise power ratio over each utterance, dB.

    Returns:
      ``(audio [n_utt, T + taps - 1], lengths [n_utt], rir_index [n_utt])``
      float32; each utterance keeps its reverberant tail.
    """
    rng = np.random.default_rng(seed)
    audio = np.asarray(audio)
    n, t = audio.shape
    taps = rirs.shape[1]
    pick = rng.integers(0, rirs.shape[0], n)
    out = np.zeros((n, t + taps - 1), np.float32)
    new_len = np.asarray(lengths) + taps - 1
    mic = np.zeros((1, 3))
    for i in range(n):
        y = scipy.signal.fftconvolve(audio[i, : lengths[i]], rirs[pick[i]])
        p_speech = np.mean(y**2)
        v = diffuse_noise(rng, mic, y.size, fs, color=noise_color, nfft=256)[0]
        y = y + v * np.sqrt(p_speech / 10.0 ** (snr_db / 10.0))
        out[i, : y.size] = y
    return out, new_len, pick
