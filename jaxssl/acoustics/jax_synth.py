"""Signal parts of the JAX acoustic backend: fractional delays, octave bands, high-pass,
and the tail noise (coherent across mics, overlap-add synthesis).

The fractional-delay kernel, the octave-band filter bank and the high-pass
filter follow pyroomacoustics 0.10.1 (``libroom.rir_builder``,
``AntoniOctaveFilterBank``, ``design_highpass_filter_sos`` + ``sosfiltfilt``)
so the two backends agree sample by sample; the tail's energy envelope is
:mod:`.jax_decay`'s.

References: R. Scheibler et al., "Pyroomacoustics", ICASSP 2018; J. Antoni,
"Orthogonal-like fractional-octave-band filters", JASA 127(2), 2010;
C. F. Eyring, "Reverberation time in 'dead' rooms", JASA 1, 1930;
H. Kuttruff, "Room Acoustics", 5th ed., 2009 (diffuse-field energy density,
mean free path 4V/S, reflection rate cS/4V).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal

__all__ = [
    "FDL",
    "LUT_GRAN",
    "AIR_ABSORPTION_20C",
    "AIR_CENTERS",
    "octave_centers",
    "band_values",
    "antoni_windows",
    "frac_delay_kernel",
    "build_trains",
    "band_filter",
    "highpass_sos",
    "sosfiltfilt",
    "coherence_mixing",
    "coherent_noise",
    "ola_envelope",
    "ola_noise",
]

#: Fractional-delay filter length (pyroomacoustics ``frac_delay_length``).
FDL = 81
#: Points per unit of the sinc look-up table (``sinc_lut_granularity``).
LUT_GRAN = 20
#: Air absorption (energy, 1/m) at 20 °C, 30–50 % RH, octave bands 125 Hz … 8 kHz
#: (Vorländer, "Auralization", 2008, annex; pyroomacoustics' default table).
AIR_ABSORPTION_20C = (0.1e-3, 0.3e-3, 0.6e-3, 1.0e-3, 1.9e-3, 5.8e-3, 20.3e-3)
#: Octave-band centres (Hz) of :data:`AIR_ABSORPTION_20C`.
AIR_CENTERS = (125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)


def octave_centers(fs: float, base: float = 125.0) -> np.ndarray:
    """Octave-band centres ``base * 2**i`` for the ``floor(log2(fs / base))`` bands."""
    n = math.floor(np.log2(fs / base))
    return base * 2.0 ** np.arange(n)


def band_values(coeffs, center_freqs, centers) -> np.ndarray:
    """Coefficients resampled to octave bands: linear in log2 frequency, extrapolated, clipped to [0, 1].

    Matches pyroomacoustics' ``OctaveBandsFactory.__call__`` (``interp1d``
    with ``fill_value='extrapolate'``). One coefficient is flat.
    """
    coeffs = np.asarray(coeffs, np.float64).ravel()
    centers = np.asarray(centers, np.float64)
    if coeffs.size == 1:
        return np.full(centers.shape, coeffs[0])
    x = np.log2(np.asarray(center_freqs, np.float64)[: coeffs.size])
    xq = np.log2(centers)
    # piecewise-linear with the end segments extended
    j = np.clip(np.searchsorted(x, xq, side="right") - 1, 0, x.size - 2)
    w = (xq - x[j]) / (x[j + 1] - x[j])
    out = coeffs[j] + w * (coeffs[j + 1] - coeffs[j])
    return np.clip(out, 0.0, 1.0)


@functools.lru_cache(maxsize=32)
def antoni_windows(fs: float, n_fft: int, n_bands: int, base: float = 125.0) -> np.ndarray:
    """Antoni band windows ``G [n_bands, n_fft // 2 + 1]`` (overlap 0.5, slope 0).

    Band ``b`` of a signal ``x`` is ``irfft(G[b]**2 * rfft(x, n_fft))``; the
    squares sum to one over bands (perfect reconstruction).
    """
    centers = base * 2.0 ** np.arange(n_bands)
    fd = 2.0**0.5
    lo, hi = centers / fd, centers * fd
    n_freq = n_fft // 2 + 1
    k1 = np.round(lo / fs * n_fft).astype(int)
    km = np.round(centers / fs * n_fft).astype(int)
    k2 = np.round(hi / fs * n_fft).astype(int)
    g = np.ones((n_bands, n_freq))
    p_len = np.round(0.5 * (k2 - km)).astype(int)
    k1[0] = 0
    for band in range(1, n_bands):
        p = p_len[band]
        if p > 0:
            phi = 0.5 * (np.arange(-p, p + 1) / p + 1)
            sl = slice(k1[band] - p, k1[band] + p + 1)
            g[band - 1, sl] = np.cos(np.pi / 2 * phi)
            g[band, sl] = np.sin(np.pi / 2 * phi)
        g[band - 1, k1[band] + p :] = 0.0
        g[band, : k1[band] - p] = 0.0
    g.setflags(write=False)
    return g


@functools.lru_cache(maxsize=1)
def _sinc_lut() -> np.ndarray:
    """pyroomacoustics' sinc table, built the same way (float32, accumulated abscissa)."""
    half = (FDL - 1) // 2
    size = (FDL + 2) * LUT_GRAN
    delta = np.float32(1.0 / LUT_GRAN)
    n = np.float32(-half - 1)
    xs = np.empty(size, np.float32)
    for i in range(size):
        xs[i] = n
        n = np.float32(n + delta)
    pi = np.float32(np.pi)
    with np.errstate(invalid="ignore", divide="ignore"):
        lut = np.where(xs == 0, np.float32(1), np.sin(pi * xs) / (pi * xs)).astype(np.float32)
    lut.setflags(write=False)
    return lut


_HANN = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(FDL) / (FDL - 1))


@jax.custom_jvp
def _lut_taps(fp):
    """Taps ``[..., FDL]`` for fractional parts ``fp`` read from the table as libroom does.

    The derivative is that of the exact windowed sinc ``hann_k sinc(k - 40 - fp)``
    (the table's piecewise-linear slope is off by up to ~15 % within a cell).
    """
    x_off_frac = (1.0 - fp) * LUT_GRAN
    gran_off = jnp.floor(x_off_frac)
    x_off = x_off_frac - gran_off
    lut = jnp.asarray(_sinc_lut(), fp.dtype)
    pos = gran_off.astype(jnp.int32)[..., None] + LUT_GRAN * jnp.arange(FDL)
    s0 = lut[pos]
    s1 = lut[pos + 1]
    return jnp.asarray(_HANN, fp.dtype) * (s0 + x_off[..., None] * (s1 - s0))


@_lut_taps.defjvp
def _lut_taps_jvp(primals, tangents):
    (fp,), (dfp,) = primals, tangents
    half = (FDL - 1) // 2
    u = jnp.arange(FDL, dtype=fp.dtype) - half - fp[..., None]
    safe = jnp.where(jnp.abs(u) < 1e-6, 1.0, u)
    dsinc = jnp.where(jnp.abs(u) < 1e-6, 0.0, (jnp.cos(jnp.pi * safe) - jnp.sinc(safe)) / safe)
    return _lut_taps(fp), -jnp.asarray(_HANN, fp.dtype) * dsinc * dfp[..., None]


def _sinc_taps(fp):
    """Exact Hann-windowed sinc taps ``hann_k sinc(k - 40 - fp)`` (no table)."""
    half = (FDL - 1) // 2
    u = jnp.arange(FDL, dtype=fp.dtype) - half - fp[..., None]
    return jnp.asarray(_HANN, fp.dtype) * jnp.sinc(u)


def frac_delay_kernel(tau, fs: float, exact: bool = False):
    """Windowed-sinc fractional-delay taps of arrivals at times ``tau``.

    Same kernel as pyroomacoustics' ``rir_builder``: an 81-tap Hann-windowed
    sinc read from a look-up table with 20 points per sample and linear
    interpolation between table points.

    Args:
      tau: ``[...]`` arrival times in seconds (already including the
        40-sample filter delay).
      fs: sample rate in Hz.
      exact: evaluate the windowed sinc exactly instead of from the table.

    Returns:
      ``(first [...] int32, taps [..., 81])``: tap ``k`` goes to sample
      ``first + k``.
    """
    half = (FDL - 1) // 2
    frac = fs * tau
    ip = jnp.floor(frac)
    taps = _sinc_taps(frac - ip) if exact else _lut_taps(frac - ip)
    return ip.astype(jnp.int32) - half, taps


def build_trains(tau, amp, n_taps: int, fs: float, exact: bool = False):
    """Sum of fractional-delay pulses per band.

    Args:
      tau: ``[N]`` arrival times (s, including the filter delay).
      amp: ``[N, B]`` amplitudes per band (0 for masked arrivals).
      n_taps: output length.
      fs: sample rate.
      exact: exact windowed sinc instead of pyroomacoustics' table.

    Returns:
      ``[n_taps, B]``; taps past the end are dropped.
    """
    first, taps = frac_delay_kernel(tau, fs, exact)
    vals = taps[:, :, None] * amp[:, None, :]  # [N, FDL, B]
    # one [FDL, B] window per arrival (far fewer scatter indices than one per tap), into a
    # buffer padded by FDL on both sides so that every window inside [0, n_taps) lands
    # whole; windows entirely outside are clamped into the padding and cut off
    out = jnp.zeros((n_taps + 2 * FDL, amp.shape[1]), amp.dtype)
    dims = jax.lax.ScatterDimensionNumbers(update_window_dims=(1, 2), inserted_window_dims=(),
                                           scatter_dims_to_operand_dims=(0,))
    start = jnp.clip(first + FDL, 0, n_taps + FDL)[:, None]
    out = jax.lax.scatter_add(out, start, vals, dims, mode=jax.lax.GatherScatterMode.CLIP)
    return out[FDL : FDL + n_taps]


def band_filter(x, fs: float, n_fft: int | None = None):
    """Sum over bands of octave-band filtered signals (zero-phase, as pyroomacoustics).

    Args:
      x: ``[..., n_taps, B]`` one signal per band.
      fs: sample rate.
      n_fft: FFT size (default ``2**ceil(log2(2 n_taps))``, pyroomacoustics'
        choice for a signal of that length).

    Returns:
      ``[..., n_taps]``; with ``B == 1`` the signal itself.
    """
    n_taps, n_bands = x.shape[-2], x.shape[-1]
    if n_bands == 1:
        return x[..., 0]
    if n_fft is None:
        n_fft = 2 ** math.ceil(math.log2(2 * n_taps))
    g2 = jnp.asarray(antoni_windows(float(fs), int(n_fft), n_bands) ** 2, x.dtype)
    spec = jnp.fft.rfft(jnp.swapaxes(x, -1, -2), n=n_fft, axis=-1)  # [..., B, F]
    y = jnp.fft.irfft(jnp.sum(spec * g2, axis=-2), n=n_fft, axis=-1)
    return y[..., :n_taps]


@functools.lru_cache(maxsize=16)
def highpass_sos(fs: float, fc: float = 10.0) -> np.ndarray:
    """pyroomacoustics' RIR high-pass: 2nd-order Butterworth at ``fc`` Hz, SOS form."""
    return scipy.signal.iirfilter(2, Wn=2.0 * fc / fs, rp=5.0, rs=60.0, btype="highpass",
                                  ftype="butter", output="sos")


#: Block length of :func:`_sosfilt` (samples).
SOS_BLOCK = 32


@functools.lru_cache(maxsize=16)
def _biquad_blocks(section: tuple, block: int):
    """Block matrices of one biquad in its real modal state basis, float64.

    The DF-II-transposed state ``z`` (``z' = A z + B x``, ``y = C z + D x``, ``A = [[-a1, 1],
    [-a2, 0]]``, ``B = [b1 - a1 b0, b2 - a2 b0]``, ``C = [1, 0]``, ``D = b0``) is carried
    as ``w = V^-1 z`` with ``V = [Re v, Im v]`` of an eigenvector ``v`` of ``A`` (for real
    poles the eigenvectors), so the state matrix ``V^-1 A V`` is a scaled rotation: with
    poles near 1 (a 10 Hz high-pass) the companion ``A^L`` has entries ~30 that cancel
    (~1e-3 float32 error), the modal one has norm ``|pole|^L <= 1`` (~2e-5). A block of
    ``L`` inputs gives ``y = T x + O w0`` and ``w_L = A_m^L w0 + G x`` (``T [L, L]`` the
    lower Toeplitz impulse-response matrix, ``O [L, 2]``, ``G [2, L]``).

    Returns:
      ``(T, O, A_m^L, G, V^-1)``.
    """
    b0, b1, b2, _, a1, a2 = section
    a = np.array([[-a1, 1.0], [-a2, 0.0]])
    b = np.array([b1 - a1 * b0, b2 - a2 * b0])
    lam, vec = np.linalg.eig(a)
    if abs(lam[0].imag) > 0:
        v = np.stack([vec[:, 0].real, vec[:, 0].imag], axis=1)
    else:
        v = vec.real if np.linalg.cond(vec.real) < 1e6 else np.eye(2)  # repeated pole
    v_inv = np.linalg.inv(v)
    a_m, b_m, c_m = v_inv @ a @ v, v_inv @ b, v[0]
    powers = [np.eye(2)]
    for _ in range(block):
        powers.append(a_m @ powers[-1])
    h = np.array([b0] + [c_m @ powers[k] @ b_m for k in range(block - 1)])
    k = np.arange(block)
    toe = np.where(k[:, None] >= k[None, :], h[np.abs(k[:, None] - k[None, :])], 0.0)
    obs = np.stack([c_m @ powers[i] for i in range(block)])
    gain = np.stack([powers[block - 1 - j] @ b_m for j in range(block)], axis=1)
    return toe, obs, powers[block], gain, v_inv


def _sosfilt(sos, x, zi, block: int = SOS_BLOCK):
    """Direct-form-II-transposed biquads along the last axis; ``zi [n_sec, ..., 2]``.

    Block-recursive: within a block of ``block`` samples the output is a matrix product
    with the section's impulse response, and only the 2-value state runs sequentially,
    block to block, in the section's modal basis (:func:`_biquad_blocks`). The recurrence
    of ``scipy.signal.sosfilt``, to round-off (float32: ~2e-5 of the input's scale for
    the RIR high-pass, against ~1e-3 for a per-sample scan), ~3x faster on CPU.

    References: G. E. Blelloch, "Prefix sums and their applications", CMU-CS-90-190, 1990
    (blocked linear recurrences); T. Kailath, "Linear Systems", 1980 (modal form).
    """
    n = x.shape[-1]
    n_blk = -(-n // block)
    dt = x.dtype
    out = jnp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, n_blk * block - n)])
    for i in range(sos.shape[0]):
        toe, obs, a_l, gain, v_inv = (jnp.asarray(m, dt) for m in
                                      _biquad_blocks(tuple(float(v) for v in sos[i]), block))
        xb = out.reshape(out.shape[:-1] + (n_blk, block))  # [..., n_blk, L]
        drive = xb @ gain.T  # [..., n_blk, 2]: each block's input pushed to its end

        def step(w, u, a_l=a_l):
            return w @ a_l.T + u, w

        _, starts = jax.lax.scan(step, zi[i] @ v_inv.T, jnp.moveaxis(drive, -2, 0))
        starts = jnp.moveaxis(starts, 0, -2)  # [..., n_blk, 2]: state at each block start
        yb = xb @ toe.T + starts @ obs.T
        out = yb.reshape(out.shape)
    return out[..., :n]


def sosfiltfilt(sos, x):
    """``scipy.signal.sosfiltfilt(sos, x, axis=-1)`` (odd padding, default padlen) in JAX."""
    sos = np.asarray(sos, np.float64)
    n_sec = sos.shape[0]
    padlen = 3 * (2 * n_sec + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum())))
    if x.shape[-1] <= padlen:
        raise ValueError(f"x: needs more than {padlen} samples for sosfiltfilt")
    left = 2 * x[..., :1] - x[..., padlen:0:-1]
    right = 2 * x[..., -1:] - x[..., -2 : -padlen - 2 : -1]
    ext = jnp.concatenate([left, x, right], axis=-1)
    zi = jnp.asarray(scipy.signal.sosfilt_zi(sos), x.dtype)  # [n_sec, 2]
    zi = zi.reshape((n_sec,) + (1,) * (x.ndim - 1) + (2,))
    y = _sosfilt(sos, ext, zi * ext[..., 0][None, ..., None])
    y = y[..., ::-1]
    y = _sosfilt(sos, y, zi * y[..., 0][None, ..., None])
    return y[..., ::-1][..., padlen:-padlen]


def coherence_mixing(mic_xyz, fs: float, n_fft: int, c: float, n_coarse: int = 257):
    """Mixing matrices imposing the diffuse-field coherence ``sinc(k d_ij)`` between mics.

    Args:
      mic_xyz: ``[M, 3]`` metres.
      fs, n_fft: the frequency grid ``rfftfreq(n_fft, 1 / fs)``.
      c: speed of sound (m/s).
      n_coarse: frequencies at which the matrices are computed (nearest
        neighbour in between; the coherence varies on a scale of ``c / d``).

    Returns:
      ``[n_fft // 2 + 1, M, M]`` real ``L(f)`` with ``L L^T = Gamma(f)``.
    """
    d = jnp.linalg.norm(mic_xyz[:, None, :] - mic_xyz[None, :, :], axis=-1)
    fc = jnp.linspace(0.0, fs / 2.0, n_coarse, dtype=mic_xyz.dtype)
    gamma = jnp.sinc(2.0 * fc[:, None, None] * d[None] / c)
    lam, vec = jnp.linalg.eigh(gamma)
    mix = vec * jnp.sqrt(jnp.clip(lam, 0.0, None))[:, None, :]
    f = np.fft.rfftfreq(n_fft, 1.0 / fs)
    near = np.clip(np.round(f / (fs / 2.0) * (n_coarse - 1)).astype(int), 0, n_coarse - 1)
    return mix[near]


def coherent_noise(key, mix, n_taps: int, n_fft: int, dtype=jnp.float32):
    """Unit-variance Gaussian noise ``[M, n_taps]`` whose cross-spectra are ``mix mix^T``.

    Args:
      key: PRNG key.
      mix: ``[F, M, M]`` from :func:`coherence_mixing`.
      n_taps: output length; n_fft: the FFT size of ``mix``'s grid.
    """
    m = mix.shape[-1]
    z = jax.random.normal(key, (m, n_fft), dtype)
    spec = jnp.fft.rfft(z, axis=-1)  # [M, F]
    mixed = jnp.einsum("fij,jf->if", mix.astype(dtype), spec)
    return jnp.fft.irfft(mixed, n=n_fft, axis=-1)[:, :n_taps]


def ola_envelope(env, fs: float, frame: int, delay: int):
    """Split a per-band tail envelope into a broadband gain and per-frame spectral shapes.

    Args:
      env: ``[n_taps, B]`` standard deviation per sample and octave band
        (:func:`tail_envelope`).
      fs: sample rate; frame: overlap-add frame length ``L`` (hop ``L / 2``).
      delay: unused (kept for symmetry with :func:`tail_envelope`).

    Returns:
      ``(gain [n_taps], spec [n_frames, L // 2 + 1])``: ``gain^2`` is the band mean of
      ``env^2``; ``spec`` is ``sqrt(sum_b G_b^2(f) env_b^2 / gain^2)`` at the frame
      centres (samples ``k L / 2``), ``G_b`` the Antoni windows on the frame's grid, so
      that band ``b`` of the synthesised tail has the variance ``env_b^2`` times its
      share of the spectrum, as band-filtering ``noise * env_b`` would give.
    """
    del delay
    n_taps, n_bands = env.shape
    hop = frame // 2
    n_frames = -(-n_taps // hop) + 1
    e2 = env**2
    gain2 = jnp.mean(e2, axis=-1)
    centres = np.minimum(np.arange(n_frames) * hop, n_taps - 1)
    ratio = _band_share(e2[centres], gain2[centres, None])  # [n_frames, B]
    if n_bands == 1:
        g2 = np.ones((1, frame // 2 + 1))
    else:
        g2 = antoni_windows(float(fs), int(frame), n_bands) ** 2
    spec = safe_sqrt(ratio @ jnp.asarray(g2, env.dtype))
    spec = spec.at[:, 0].set(0.0).at[:, -1].set(0.0)  # no DC / Nyquist
    return safe_sqrt(gain2), spec


@jax.custom_jvp
def _band_share(e2, gain2):
    """``(e2 + 1e-30) / (gain2 + 1e-30)``: a band's share of the mean tail energy.

    The derivative is ``(de2 - share dgain2) / (gain2 + 1e-30)`` (custom JVP): the default
    rule of the quotient squares the denominator, which underflows to 0 in float32 where the
    envelope is ~0 (before the tail's onset) and made the absorption gradients NaN.
    """
    return (e2 + 1e-30) / (gain2 + 1e-30)


@_band_share.defjvp
def _band_share_jvp(primals, tangents):
    e2, gain2 = primals
    de2, dgain2 = tangents
    den = gain2 + 1e-30
    share = (e2 + 1e-30) / den
    return share, (de2 - share * dgain2) / den


def safe_sqrt(x):
    """``sqrt(x)`` for ``x >= 0`` with a zero (not infinite) gradient at ``x = 0``.

    Same values as ``jnp.sqrt`` bit for bit; where ``x == 0`` (a tail envelope before its
    onset, a frequency no band window covers) the derivative ``1 / (2 sqrt(x))`` would be
    infinite and turn the zero cotangent from the masked samples into NaN gradients
    (``0 * inf``), so the square root is taken of 1 there and masked (the "double where").
    """
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def ola_noise(key, mix, spec, n_taps: int, dtype=jnp.float32):
    """Diffuse-field noise ``[M, n_taps]`` with a time-varying spectrum, by overlap-add.

    Frames of length ``L`` (hop ``L / 2``, frame ``k`` centred on sample ``k L / 2``)
    hold unit-magnitude random-phase spectra, mixed between mics by ``mix`` (so the
    cross-spectra are ``mix mix^T``, the diffuse-field sinc), shaped by ``spec[k]``,
    inverse-FFT'd, windowed by a square-root periodic Hann window and overlap-added
    (the squared windows sum to one). The variance at a frame centre is the mean of
    ``spec[k]^2`` over the frequencies; between centres it is interpolated.

    Args:
      key: PRNG key.
      mix: ``[L // 2 + 1, M, M]`` from :func:`coherence_mixing` on the frame grid.
      spec: ``[n_frames, L // 2 + 1]`` from :func:`ola_envelope`.
      n_taps: output length.

    References: J. B. Allen, "Short term spectral analysis, synthesis, and modification
    by discrete Fourier transform", IEEE TASSP 25(3), 1977.
    """
    n_freq, m, _ = mix.shape
    frame = 2 * (n_freq - 1)
    hop = frame // 2
    n_frames = spec.shape[0]
    phi = jax.random.uniform(key, (m, n_frames, n_freq), dtype, 0.0, 2.0 * np.pi)
    a = mix.astype(dtype)
    scale = math.sqrt(frame) * spec.astype(dtype)[None]
    re = jnp.einsum("fij,jkf->ikf", a, jnp.cos(phi)) * scale  # real mixing of both parts
    im = jnp.einsum("fij,jkf->ikf", a, jnp.sin(phi)) * scale
    mixed = jax.lax.complex(re, im)
    y = jnp.fft.irfft(mixed, n=frame, axis=-1)  # [M, n_frames, L]
    win = np.sqrt(0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(frame) / frame))
    y = y * jnp.asarray(win, dtype)
    first, second = y[..., :hop], y[..., hop:]
    zero = jnp.zeros_like(first[:, :1])
    ola = jnp.concatenate([first, zero], 1) + jnp.concatenate([zero, second], 1)
    return ola.reshape(m, -1)[:, hop : hop + n_taps]
