"""Voice activity detection with WebRTC VAD, and the wake-word cut of the thesis.

The thesis cut each recording at the speech onset found by WebRTC VAD (20 ms
frames) and kept the next 0.5 s. These are host-side (NumPy) functions: the
VAD is a C library working on 16-bit PCM frames.

References: WebRTC VAD (Google, via the ``webrtcvad-wheels`` package);
Zhang, M.S. thesis, UCLA 2019 ("VAD").
"""

from __future__ import annotations

import numpy as np

from jaxssl._checks import check_array, check_finite

__all__ = ["NoSpeechError", "VAD_RATES", "vad_frames", "speech_onset", "vad_segment"]

#: Sample rates WebRTC VAD accepts.
VAD_RATES = (8000, 16000, 32000, 48000)


class NoSpeechError(ValueError):
    """Raised when WebRTC VAD finds no speech in a signal."""


def _to_pcm16(x, fs):
    """16-bit PCM of ``x`` at a VAD rate (resampled to 16 kHz otherwise).

    Floats are full scale 1 (``x * 32767``; scaled down only if the peak exceeds 1, so
    nothing clips); integers are taken as 16-bit PCM values. The scale is kept, not
    peak-normalised: WebRTC VAD calls any loud enough noise "speech", and a noise-only
    recording normalised to full scale would pass.
    """
    x = np.asarray(x)
    if x.dtype.kind in "iu":
        x = x.astype(np.float64) / 32767.0
    x = np.asarray(x, dtype=np.float64)
    if fs not in VAD_RATES:
        from math import gcd

        from scipy.signal import resample_poly

        g = gcd(int(fs), 16000)
        x = resample_poly(x, 16000 // g, int(fs) // g)
        fs = 16000
    peak = np.max(np.abs(x)) if x.size else 0.0
    x = x * 32767.0 / max(peak, 1.0)
    return np.clip(np.round(x), -32768, 32767).astype("<i2"), fs


def vad_frames(x, fs: int, *, aggressiveness: int = 2, frame_ms: int = 20) -> np.ndarray:
    """Speech flags of consecutive ``frame_ms`` frames of one channel.

    Args:
      x: ``[T]`` samples, floats at full scale 1 or 16-bit integers. Rates other than
        8/16/32/48 kHz are resampled to 16 kHz for the detector.
      fs: sample rate (Hz).
      aggressiveness: WebRTC VAD mode 0 (least) … 3 (most aggressive in rejecting non-speech).
      frame_ms: 10, 20 or 30 ms.

    Returns:
      ``bool [n_frames]``, frame ``i`` covering ``[i, i + 1) * frame_ms`` ms; a partial last
      frame is dropped.
    """
    import webrtcvad

    x = check_array("x", x, ndim=1, dtype_kind="fiu")
    check_finite("x", x)
    if aggressiveness not in (0, 1, 2, 3):
        raise ValueError(f"aggressiveness: expected 0, 1, 2 or 3, got {aggressiveness!r}")
    if frame_ms not in (10, 20, 30):
        raise ValueError(f"frame_ms: expected 10, 20 or 30, got {frame_ms!r}")
    if not isinstance(fs, (int, np.integer)) or fs <= 0:
        raise ValueError(f"fs: expected a positive integer rate, got {fs!r}")
    pcm, vfs = _to_pcm16(x, int(fs))
    n = vfs * frame_ms // 1000
    vad = webrtcvad.Vad(int(aggressiveness))
    n_frames = len(pcm) // n
    if np.max(np.abs(pcm), initial=0) == 0:
        return np.zeros(n_frames, dtype=bool)
    return np.array(
        [vad.is_speech(pcm[i * n : (i + 1) * n].tobytes(), vfs) for i in range(n_frames)],
        dtype=bool,
    )


def speech_onset(
    x,
    fs: int,
    *,
    aggressiveness: int = 2,
    frame_ms: int = 20,
    min_frames: int = 3,
    warmup_s: float = 0.2,
) -> float | None:
    """Time (s) where the first run of at least ``min_frames`` speech frames starts, or ``None``.

    WebRTC VAD flags the first few frames of any signal while its noise model settles;
    a run that ends within the first ``warmup_s`` is therefore ignored (speech that
    starts early and lasts longer still gives its true onset).
    """
    flags = vad_frames(x, fs, aggressiveness=aggressiveness, frame_ms=frame_ms)
    if min_frames < 1:
        raise ValueError(f"min_frames: must be >= 1, got {min_frames}")
    warm = int(round(warmup_s * 1000 / frame_ms))
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for a, b in zip(starts, ends, strict=True):
        if b - a >= min_frames and b > warm:
            return float(a * frame_ms / 1000.0)
    return None


def vad_segment(
    x,
    fs: int,
    segment: float = 0.5,
    *,
    channel: int = 0,
    aggressiveness: int = 2,
    frame_ms: int = 20,
    min_frames: int = 3,
    warmup_s: float = 0.2,
    name: str = "recording",
):
    """Cut the first ``segment`` seconds after the speech onset of ``x``.

    Args:
      x: ``[T]`` or ``[n_channels, T]``; the onset is detected on ``x[channel]`` and every
        channel is cut at the same samples.
      fs: sample rate (Hz).
      segment: length of the cut (s).
      name: used in the error message.

    Returns:
      ``(cut [..., round(segment * fs)], onset_sample)``; zero-padded at the end if the
      signal ends before the segment does.

    Raises:
      NoSpeechError (a ValueError) if no speech is found.
    """
    x = np.asarray(x)
    one = x[channel] if x.ndim == 2 else x
    t = speech_onset(
        one,
        fs,
        aggressiveness=aggressiveness,
        frame_ms=frame_ms,
        min_frames=min_frames,
        warmup_s=warmup_s,
    )
    if t is None:
        raise NoSpeechError(
            f"{name}: WebRTC VAD (aggressiveness {aggressiveness}, {frame_ms} ms frames) found "
            f"no speech in {one.shape[-1] / fs:.3f} s"
        )
    start = int(round(t * fs))
    n = int(round(segment * fs))
    cut = x[..., start : start + n]
    if cut.shape[-1] < n:
        pad = [(0, 0)] * (x.ndim - 1) + [(0, n - cut.shape[-1])]
        cut = np.pad(cut, pad)
    return cut, start
