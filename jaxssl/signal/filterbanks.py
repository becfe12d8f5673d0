"""Frequency-domain filterbanks on the one-sided FFT grid: mel triangles and gammatones.

Filterbanks are static constants: they are computed in NumPy float64 from
Python sizes and returned as ``np.ndarray`` ``[n_bands, n_fft//2 + 1]``;
kernels apply them with ``weights @ power_spectrum`` (``jnp.asarray`` casts
them to the active float dtype). Bin ``k`` is at ``k * fs / n_fft`` Hz.
"""

from __future__ import annotations

import numpy as np

from jaxssl._checks import check_choice, check_int, check_positive

__all__ = [
    "hz_to_mel",
    "mel_to_hz",
    "mel_filterbank",
    "erb",
    "hz_to_erb_number",
    "erb_number_to_hz",
    "erb_space",
    "gammatone_filterbank",
]


def hz_to_mel(f):
    """mel = 1125 * ln(1 + f / 700) (O'Shaughnessy / HTK form used by apkit)."""
    return 1125.0 * np.log1p(np.asarray(f, dtype=np.float64) / 700.0)


def mel_to_hz(m):
    """Inverse of :func:`hz_to_mel`: f = 700 * (exp(m / 1125) - 1)."""
    return 700.0 * np.expm1(np.asarray(m, dtype=np.float64) / 1125.0)


def _check_band(n_fft, fs, fmin, fmax):
    n_fft = check_int("n_fft", n_fft, min_value=2)
    fs = check_positive("fs", fs)
    fmin = check_positive("fmin", fmin, allow_zero=True)
    fmax = fs / 2.0 if fmax is None else check_positive("fmax", fmax)
    if fmax > fs / 2.0 + 1e-9:
        raise ValueError(f"fmax: must be <= fs/2 = {fs / 2.0}, got {fmax}")
    if fmin >= fmax:
        raise ValueError(f"fmin: must be < fmax={fmax}, got {fmin}")
    return n_fft, float(fs), float(fmin), float(fmax)


def mel_filterbank(
    n_mels: int,
    n_fft: int,
    fs: float,
    fmin: float = 0.0,
    fmax: float | None = None,
    *,
    normalize: str | None = "sum",
) -> np.ndarray:
    """Triangular mel filterbank on the one-sided FFT grid.

    ``n_mels + 2`` edge frequencies are equally spaced on the mel scale
    (``mel = 1125 ln(1 + f/700)``) from ``fmin`` to ``fmax``; band ``b`` is the
    triangle ``max(0, min((f - e_b)/(e_{b+1} - e_b), (e_{b+2} - f)/(e_{b+2} - e_{b+1})))``
    evaluated at the bin frequencies ``k * fs / n_fft``.

    Args:
      n_mels: number of bands (>= 1).
      n_fft: FFT length (the grid has ``n_fft//2 + 1`` bins).
      fs: sample rate in Hz.
      fmin, fmax: band edges in Hz, ``0 <= fmin < fmax <= fs/2`` (fmax None: fs/2).
      normalize: ``'sum'`` (each triangle sums to 1 over the bins — what GCCFB
        uses), ``'slaney'`` (area: triangle scaled by ``2 / (e_{b+2} - e_b)``
        per Hz, librosa's default) or None (peak 1).

    Returns:
      float64 ``[n_mels, n_fft//2 + 1]``.

    Raises:
      ValueError: naming the argument; ``n_fft`` when a band holds no FFT bin
        (the grid is too coarse for that many bands).

    References: He, Motlicek, Odobez, ICRA 2018 and apkit
    ``mel_freq_fbank_weight``; Davis & Mermelstein 1980; Lahemer & Rad, Sensors 2024 (MFCC).
    """
    n_mels = check_int("n_mels", n_mels, min_value=1)
    n_fft, fs, fmin, fmax = _check_band(n_fft, fs, fmin, fmax)
    check_choice("normalize", normalize, ("sum", "slaney", None))
    freqs = np.arange(n_fft // 2 + 1) * fs / n_fft
    edges = mel_to_hz(np.linspace(hz_to_mel(fmin), hz_to_mel(fmax), n_mels + 2))
    lo, mid, hi = edges[:-2, None], edges[1:-1, None], edges[2:, None]
    up = (freqs[None, :] - lo) / (mid - lo)
    down = (hi - freqs[None, :]) / (hi - mid)
    w = np.maximum(0.0, np.minimum(up, down))
    sums = w.sum(axis=1)
    if np.any(sums <= 0):
        b = int(np.argmax(sums <= 0))
        raise ValueError(
            f"n_fft: {n_fft} gives no FFT bin inside mel band {b} "
            f"({edges[b]:.1f}-{edges[b + 2]:.1f} Hz); use a larger n_fft or fewer bands"
        )
    if normalize == "sum":
        w = w / sums[:, None]
    elif normalize == "slaney":
        w = w * (2.0 / (edges[2:] - edges[:-2]))[:, None]
    return w


def erb(f):
    """Equivalent rectangular bandwidth (Glasberg & Moore): ERB = 24.7 + 0.108 f, Hz."""
    return 24.7 + 0.108 * np.asarray(f, dtype=np.float64)


def hz_to_erb_number(f):
    """ERB-rate scale, Lahemer & Rad, Sensors 2024, eq. 19: 21.4 * log10(0.00437 f + 1)."""
    return 21.4 * np.log10(0.00437 * np.asarray(f, dtype=np.float64) + 1.0)


def erb_number_to_hz(e):
    """Inverse of :func:`hz_to_erb_number`."""
    return (10.0 ** (np.asarray(e, dtype=np.float64) / 21.4) - 1.0) / 0.00437


def erb_space(n_filters: int, fmin: float, fmax: float) -> np.ndarray:
    """``n_filters`` centre frequencies equally spaced on the ERB-rate scale, fmin..fmax (Hz)."""
    n_filters = check_int("n_filters", n_filters, min_value=1)
    if n_filters == 1:
        mid = 0.5 * (hz_to_erb_number(fmin) + hz_to_erb_number(fmax))
        return np.atleast_1d(erb_number_to_hz(mid))
    return erb_number_to_hz(np.linspace(hz_to_erb_number(fmin), hz_to_erb_number(fmax), n_filters))


def gammatone_filterbank(
    n_filters: int,
    n_fft: int,
    fs: float,
    fmin: float = 50.0,
    fmax: float | None = None,
    *,
    order: int = 4,
    bandwidth_factor: float = 1.019,
    normalize: str | None = "peak",
) -> np.ndarray:
    """Gammatone filterbank as magnitude responses on the one-sided FFT grid.

    Filter ``i`` has centre ``f_i`` (equally spaced on the ERB-rate scale from
    ``fmin`` to ``fmax``, Lahemer & Rad, Sensors 2024, eq. 19), bandwidth ``b_i = 1.019 * ERB(f_i)``
    with ``ERB(f) = 24.7 + 0.108 f`` and order ``n = 4``. The response is the
    magnitude of the Fourier transform of the (complex, analytic) gammatone
    ``t^(n-1) exp(-2 pi b t) exp(j 2 pi f_i t)``:

        |H_i(f)| = (1 + ((f - f_i) / b_i)^2)^(-n/2),

    i.e. the real gammatone of Lahemer & Rad, Sensors 2024, eq. 17 without its negative-frequency
    image (below -60 dB at DC for ``f_i > 3.3 b_i``, i.e. all but the lowest
    few filters). Its -3 dB bandwidth is ``2 b sqrt(2^(1/n) - 1)`` (0.887 b for
    n = 4) and the equivalent rectangular bandwidth of ``|H|^2`` is ERB(f_i)
    when ``bandwidth_factor = 1.019`` (that is what the factor is for).

    Args:
      n_filters: number of filters (>= 1).
      n_fft: FFT length (grid of ``n_fft//2 + 1`` bins at ``k*fs/n_fft`` Hz).
      fs: sample rate in Hz.
      fmin, fmax: lowest / highest centre frequency in Hz (fmax None: fs/2).
      order: gammatone order ``n`` (>= 1).
      bandwidth_factor: ``b / ERB`` (1.019 per Patterson et al.).
      normalize: ``'peak'`` (unit gain at the centre frequency), ``'sum'``
        (each row sums to 1 over the bins) or None (same as 'peak' here: the
        analytic response is 1 at ``f_i``).

    Returns:
      float64 ``[n_filters, n_fft//2 + 1]`` magnitude responses (apply to a
      power spectrum with ``weights**2``, see :func:`jaxssl.signal.gfcc`).

    References: Patterson et al. 1992 (gammatone, b = 1.019 ERB); Glasberg &
    Moore 1990 (ERB); Lahemer & Rad, "An audio-based SLAM for indoor environments: a
    robotic mixed reality presentation", Sensors, 2024, eqs. 17-19; Holdsworth et al. 1988
    (the base-band response).
    """
    n_filters = check_int("n_filters", n_filters, min_value=1)
    n_fft, fs, fmin, fmax = _check_band(n_fft, fs, fmin, fmax)
    order = check_int("order", order, min_value=1)
    bandwidth_factor = check_positive("bandwidth_factor", bandwidth_factor)
    check_choice("normalize", normalize, ("peak", "sum", None))
    fc = erb_space(n_filters, fmin, fmax)
    b = bandwidth_factor * erb(fc)
    freqs = np.arange(n_fft // 2 + 1) * fs / n_fft
    h = (1.0 + ((freqs[None, :] - fc[:, None]) / b[:, None]) ** 2) ** (-order / 2.0)
    if normalize == "sum":
        h = h / h.sum(axis=1, keepdims=True)
    return h
