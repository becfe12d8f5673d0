"""Frame features of one utterance for speaker identification: MFCC or GFCC, deltas, CMN.

The recipe that keeps models on the voice rather than the recording chain:
unit-RMS gain, the energy coefficient c0 dropped, an energy gate that keeps
frames within ``gate_db`` of the loudest, and cepstral mean normalisation
(the utterance mean of every static coefficient removed). Deltas are taken on
the static coefficients of the valid frames only (edge frames replicated).

References: Reynolds & Rose, "Robust text-independent speaker identification
using Gaussian mixture speaker models", IEEE TSAP 1995 (CMN, frame gating);
Zhao & Wang, "CASA-based robust speaker identification", IEEE TASLP 2013 (GFCC).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl import signal

__all__ = ["FeatureConfig", "FEATURE_SETS", "frame_features", "corpus_features"]

#: feature set name -> (cepstrum kind, delta orders)
FEATURE_SETS = {"mfcc": ("mfcc", 0), "mfcc_d_dd": ("mfcc", 2),
                "gfcc": ("gfcc", 0), "gfcc_d_dd": ("gfcc", 2)}


class FeatureConfig(NamedTuple):
    """Static settings of :func:`frame_features` (hashable, so they can be jit-static)."""

    fs: int
    kind: str = "mfcc"  # 'mfcc' or 'gfcc'
    n_coef: int = 13  # coefficients kept after c0 is dropped
    n_bands: int = 26  # mel bands / gammatone channels
    n_deltas: int = 0  # 0 or 2 (delta + delta-delta)
    win_s: float = 0.025
    hop_s: float = 0.010
    gate_db: float = 30.0
    cmn: bool = True

    @property
    def win(self) -> int:
        return int(round(self.win_s * self.fs))

    @property
    def hop(self) -> int:
        return int(round(self.hop_s * self.fs))

    @property
    def nfft(self) -> int:
        return int(2 ** np.ceil(np.log2(self.win)))

    @property
    def dim(self) -> int:
        return self.n_coef * (1 + self.n_deltas)

    def n_frames(self, n_samples: int) -> int:
        """Number of analysis frames (window ``win``, hop ``hop``) of ``n_samples`` samples."""
        return 1 + max(n_samples - self.win, 0) // self.hop


def frame_features(x, length, cfg: FeatureConfig):
    """Cepstral frame features of one zero-padded utterance.

    Args:
      x: float ``[T]`` waveform, zero after ``length``.
      length: int scalar, valid samples (traced is fine).
      cfg: :class:`FeatureConfig` (static).

    Returns:
      ``(feat, mask)``: float ``[n_frames, cfg.dim]`` (static coefficients,
      then deltas, then delta-deltas) and bool ``[n_frames]``, the frames that
      lie inside the utterance and pass the energy gate. Masked frames hold
      finite values to be ignored.
    """
    length = jnp.asarray(length)
    t = jnp.arange(x.shape[-1])
    valid_x = t < length
    rms = jnp.sqrt(jnp.sum(jnp.where(valid_x, x * x, 0.0)) / jnp.maximum(length, 1))
    x = jnp.where(valid_x, x / jnp.maximum(rms, 1e-8), 0.0)
    common = dict(fs=cfg.fs, nfft=cfg.nfft, win_length=cfg.win, hop=cfg.hop)
    if cfg.kind == "mfcc":
        c = signal.mfcc(x, n_mfcc=cfg.n_coef + 1, n_mels=cfg.n_bands, **common)
    else:
        c = signal.gfcc(x, n_gfcc=cfg.n_coef + 1, n_filters=cfg.n_bands, **common)
    power = signal.power_frames(x, **common)  # [F, n_frames]
    c = c[1:].T  # drop c0 -> [n_frames, n_coef]
    n = c.shape[0]
    frame = jnp.arange(n)
    n_valid = jnp.clip(1 + (length - cfg.win) // cfg.hop, 1, n)
    inside = frame < n_valid
    energy_db = 10.0 * jnp.log10(jnp.sum(power, axis=0) + 1e-12)
    loudest = jnp.max(jnp.where(inside, energy_db, -jnp.inf))
    mask = inside & (energy_db >= loudest - cfg.gate_db)
    c = c[jnp.minimum(frame, n_valid - 1)]  # edge-replicate past the end
    if cfg.cmn:
        w = mask.astype(c.dtype)[:, None]
        c = c - jnp.sum(c * w, axis=0) / jnp.maximum(jnp.sum(w), 1.0)
    parts = [c]
    if cfg.n_deltas:
        d = c.T
        for order in range(1, cfg.n_deltas + 1):
            parts.append(_valid_deltas(d, n_valid, order).T)
    return jnp.concatenate(parts, axis=-1), mask


def _valid_deltas(c, n_valid, order):
    """signal.deltas on the first ``n_valid`` frames of ``c [D, n]`` (edges replicated)."""
    n = c.shape[-1]
    d = c
    for _ in range(order):
        idx = jnp.arange(n)
        nxt = d[:, jnp.minimum(idx + 1, n_valid - 1)]
        prv = d[:, jnp.maximum(jnp.minimum(idx - 1, n_valid - 1), 0)]
        d = (nxt - prv) / 2
    return d


_batched = jax.jit(jax.vmap(frame_features, in_axes=(0, 0, None)), static_argnums=2)


def corpus_features(audio, lengths, cfg: FeatureConfig, *, chunk: int = 256):
    """:func:`frame_features` of every utterance, in chunks (bounded memory).

    Args:
      audio: float ``[n_utt, T]`` zero-padded waveforms.
      lengths: int ``[n_utt]``.
      cfg: :class:`FeatureConfig`.

    Returns:
      ``(feat, mask)``: float32 ``[n_utt, n_frames, dim]`` and bool ``[n_utt, n_frames]``.
    """
    audio = np.asarray(audio, np.float32)
    lengths = np.asarray(lengths)
    if cfg.kind not in ("mfcc", "gfcc"):
        raise ValueError(f"features.kind: expected 'mfcc' or 'gfcc', got {cfg.kind!r}")
    feats, masks = [], []
    n = audio.shape[0]
    for i in range(0, n, chunk):
        a = audio[i: i + chunk]
        pad = chunk - a.shape[0]
        if pad and n > chunk:  # one compiled shape for every chunk
            a = np.concatenate([a, np.zeros((pad, a.shape[1]), a.dtype)])
        ln = np.concatenate([lengths[i: i + chunk], np.ones(pad if n > chunk else 0, int)])
        f, m = _batched(jnp.asarray(a), jnp.asarray(ln), cfg)
        k = min(chunk, n - i)
        feats.append(np.asarray(f[:k], np.float32))
        masks.append(np.asarray(m[:k]))
    return np.concatenate(feats), np.concatenate(masks)
