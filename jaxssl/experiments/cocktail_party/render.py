"""Room responses along the robot's path and the recordings made from them.

The office is a shoebox rendered by one of the project's acoustic backends: ``'jax'``
(:func:`jaxssl.acoustics.jax_backend.render_layout`, image sources plus a diffuse tail,
jitted and ``vmap``-ped over a batch of robot poses) or ``'pyroomacoustics'``
(``render_shoebox_reference``: its shoebox ISM plus ray tracing, one pose at a time). The
wall absorption comes from the RT60 by Sabine's formula (``pyroomacoustics.inverse_sabine``).

Levels: a source of ``L`` dB SPL at ``r0`` m has a direct-path RMS of ``10^((L-94)/20)``
at ``r0`` (94 dB SPL = 1 Pa = 1.0 in the recording); both backends give a path of length
``d`` the amplitude ``1/d``.

Kernels here (:func:`convolve`, :func:`delay_and_sum`, :func:`si_sdr`) work on one
recording and are ``vmap``-ped by the caller.

References: W. C. Sabine, "Collected papers on acoustics", 1922; E. Vincent et al. /
J. Le Roux et al., "SDR - half-baked or well done?", ICASSP 2019 (SI-SDR).
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pyroomacoustics as pra

from jaxssl.acoustics import jax_backend
from jaxssl.acoustics.pyroom import render_shoebox_reference

__all__ = ["Renderer", "convolve", "delay_and_sum", "si_sdr", "spl_gain", "BACKENDS",
           "RIR_DELAY"]

BACKENDS = ("jax", "pyroomacoustics")
#: Samples every arrival is delayed by in both backends (the fractional-delay filter centre).
RIR_DELAY = 40


def spl_gain(spl_db: float, r0: float) -> float:
    """Gain of a unit-RMS source so that its direct path is ``spl_db`` dB SPL at ``r0`` m."""
    return 10 ** ((spl_db - 94.0) / 20.0) * r0


class Renderer:
    """RIRs ``[B, S, M, taps]`` of a batch of (array, sources) placements in the office.

    Args:
      size: ``(Lx, Ly, Lz)`` m; rt60: seconds (Sabine); fs: Hz; n_taps: RIR length;
      backend: ``'jax'`` or ``'pyroomacoustics'``; ism_order: image-source order (the
      rest of the decay is the backend's diffuse tail / ray tracing); seed: tail noise.
    """

    def __init__(self, size, rt60: float, *, fs: int, n_taps: int, backend: str,
                 ism_order: int, seed: int = 0):
        if backend not in BACKENDS:
            raise ValueError(f"room.backend: expected one of {list(BACKENDS)}, got {backend!r}")
        self.size = tuple(float(s) for s in size)
        absorption, _ = pra.inverse_sabine(float(rt60), list(self.size))
        self.material = {"absorption": float(min(absorption, 0.99)), "scattering": 0.1}
        self.fs, self.n_taps, self.backend = int(fs), int(n_taps), backend
        self.order, self.seed = int(ism_order), int(seed)
        self.settings = {"ism_order": self.order, "ray_tracing": True, "air_absorption": False,
                         "rir_max_len_s": self.n_taps / self.fs, "n_rays": 1000}
        if backend == "jax":
            lx, ly, lz = self.size
            corners = np.array([[0, 0], [lx, 0], [lx, ly], [0, ly]], float)
            mat = self.material
            lay = jax_backend.prepare_layout(corners, lz, [mat] * 4, mat, mat, fs=self.fs,
                                             air_absorption=False)
            self._layout = jax_backend.as_arrays(lay)
            src_caps, caps = jax_backend.default_caps(4, self.order)
            self._cfg = jax_backend.make_config(
                fs=self.fs, order=self.order, n_walls=4,
                n_bands=self._layout.wall_alpha.shape[1], n_taps=self.n_taps, caps=caps,
                src_caps=src_caps, tail=True, highpass=False)

    @functools.cached_property
    def _jax_fn(self):
        lay, cfg = self._layout, self._cfg
        one = lambda mic, src, key: jax_backend.render_layout(lay, mic, src, key, cfg)  # noqa: E731
        return jax.jit(jax.vmap(one))

    def __call__(self, mic_xyz, src_xyz, tags) -> np.ndarray:
        """RIRs for ``mic_xyz [B, M, 3]``, ``src_xyz [B, S, 3]``; ``tags [B]`` ints pick the
        tail noise of each placement (same tag, same noise), float32 ``[B, S, M, taps]``."""
        mic_xyz, src_xyz = np.asarray(mic_xyz), np.asarray(src_xyz)
        if self.backend == "jax":
            keys = jax.vmap(lambda t: jax.random.fold_in(jax.random.PRNGKey(self.seed), t))(
                jnp.asarray(tags, jnp.uint32))
            rirs, _, overflow = self._jax_fn(jnp.asarray(mic_xyz, jnp.float32),
                                             jnp.asarray(src_xyz, jnp.float32), keys)
            if bool(jnp.any(overflow)):
                raise RuntimeError("room: image-source slots overflowed; lower room.ism_order")
            return np.asarray(rirs)
        out = np.zeros(src_xyz.shape[:2] + (mic_xyz.shape[1], self.n_taps), np.float32)
        for b in range(mic_xyz.shape[0]):
            pra.random.seed(self.seed + int(tags[b]))
            h = render_shoebox_reference(self.size, self.material, mic_xyz[b], src_xyz[b],
                                         fs=self.fs, settings=self.settings)
            n = min(h.shape[-1], self.n_taps)
            out[b, :, :, :n] = h[..., :n]
        return out

    def t30(self, rir) -> float:
        """Decay time (s) of one RIR ``[taps]`` (Schroeder integration, -5 to -35 dB)."""
        return float(jax_backend.t30(np.asarray(rir), self.fs))


@jax.jit
def convolve(rirs, sig):
    """Source images at the mics: ``rirs [S, M, L] ⊛ sig [S, T]`` -> ``[S, M, T]`` (the first
    ``T`` samples of the linear convolution)."""
    n_t = sig.shape[-1]
    n = 2 ** math.ceil(math.log2(n_t + rirs.shape[-1]))
    y = jnp.fft.irfft(jnp.fft.rfft(rirs, n) * jnp.fft.rfft(sig, n)[:, None, :], n)
    return y[..., :n_t]


@functools.partial(jax.jit, static_argnames=("fs",))
def delay_and_sum(x, mic_rel, azimuth, *, fs: float, c: float = 343.0):
    """Far-field delay-and-sum beam ``[T]`` of ``x [M, T]`` toward ``azimuth`` (rad).

    ``y = irfft( Σ_m conj(a_m) X_m / M )``, ``a_m = exp(+jω u·r_m / c)`` with ``mic_rel
    [M, 3]`` the mic offsets from the array centre (same frame as ``azimuth``); the output
    is aligned to a plane wave's arrival at the centre. Exact fractional delays (circular
    over the recording, which is padded to twice its length).
    """
    n_t = x.shape[-1]
    n = 2 * n_t
    X = jnp.fft.rfft(x, n)
    w = 2 * jnp.pi * jnp.fft.rfftfreq(n, 1.0 / fs)
    u = jnp.stack([jnp.cos(azimuth), jnp.sin(azimuth), jnp.zeros_like(azimuth)])
    tau = mic_rel @ u / c  # [M] s, positive = arrives earlier than at the centre
    Y = jnp.mean(X * jnp.exp(-1j * w[None] * tau[:, None]), axis=0)
    return jnp.fft.irfft(Y, n)[:n_t]


@functools.partial(jax.jit, static_argnames=("fs",))
def si_sdr(est, ref, delay_s, *, fs: float):
    """Scale-invariant SDR (dB) of ``est [T]`` against ``ref [T]`` delayed by ``delay_s``.

    ``ref`` is shifted by the (fractional) propagation delay first, then
    ``SI-SDR = 10 log10(|α r|² / |α r - e|²)``, ``α = <e, r> / |r|²``.
    """
    n_t = est.shape[-1]
    n = 2 * n_t
    w = 2 * jnp.pi * jnp.fft.rfftfreq(n, 1.0 / fs)
    r = jnp.fft.irfft(jnp.fft.rfft(ref, n) * jnp.exp(-1j * w * delay_s), n)[:n_t]
    alpha = jnp.dot(est, r) / jnp.maximum(jnp.dot(r, r), 1e-20)
    t = alpha * r
    return 10 * jnp.log10(jnp.dot(t, t) / jnp.maximum(jnp.dot(t - est, t - est), 1e-20))
