"""Far-field steering (mode) vectors of a microphone array."""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp

from jaxssl.doa import _validate as v

__all__ = ["steering", "unit_vectors"]


def unit_vectors(azimuths, colatitude=math.pi / 2):
    """Unit direction vectors ``u(θ) = (cos θ sin φ, sin θ sin φ, cos φ)``, ``[n_az, 3]``.

    ``azimuths`` in radians from the x axis (counter-clockwise), ``colatitude`` φ
    in radians from the z axis (π/2 = horizontal plane).
    """
    az = jnp.asarray(azimuths)
    s = jnp.sin(jnp.asarray(colatitude, az.dtype))
    return jnp.stack(
        [jnp.cos(az) * s, jnp.sin(az) * s, jnp.broadcast_to(jnp.cos(colatitude), az.shape)
         .astype(az.dtype)], axis=-1)


@partial(jax.jit, static_argnames=("c",))
def _steering(mic_xyz, azimuths, freqs_hz, colatitude, *, c):
    u = unit_vectors(azimuths, colatitude)  # [A, 3]
    tau = (u @ mic_xyz.T) / c  # [A, M] seconds
    omega = 2.0 * jnp.pi * freqs_hz  # [F]
    return jnp.exp(1j * omega[None, :, None] * tau[:, None, :])


def steering(mic_xyz, azimuths, freqs_hz, *, c=343.0, colatitude=math.pi / 2):
    """Far-field steering vectors ``a_m(θ, f) = exp(+j·2πf·τ_m)``, ``τ_m = u(θ)·r_m / c``.

    The phase reference is the coordinate origin (the positions are used as
    given, not re-centred), exactly like pyroomacoustics' ``ModeVector`` in
    ``mode='far'``, so pseudo-spectra built on it match pyroomacoustics'.

    Args:
      mic_xyz: ``[n_mics, 3]`` (or ``[n_mics, 2]``) microphone positions, metres.
      azimuths: ``[n_az]`` candidate directions, radians from the x axis, CCW.
      freqs_hz: ``[n_freq]`` frequencies, Hz.
      c: speed of sound, m/s.
      colatitude: elevation of the candidate directions, radians from +z
        (π/2 = the horizontal plane).

    Returns:
      complex ``[n_az, n_freq, n_mics]`` (complex64, complex128 under x64).

    References:
      pyroomacoustics ``doa/doa.py`` (``ModeVector``); Van Trees, *Optimum Array
      Processing* (2002), ch. 2.
    """
    mic_xyz = v.mic_positions("mic_xyz", mic_xyz)
    azimuths = v.angles("azimuths", azimuths)
    freqs_hz = v.frequencies("freqs_hz", freqs_hz)
    c = v.speed_of_sound(c)
    if not isinstance(colatitude, jax.core.Tracer):
        colatitude = float(colatitude)
        if not math.isfinite(colatitude):
            raise ValueError(f"colatitude: expected a finite angle, got {colatitude!r}")
    dt = v.real_dtype_of(mic_xyz, azimuths, freqs_hz)
    return _steering(v.xyz3(mic_xyz, dt), jnp.asarray(azimuths, dt), jnp.asarray(freqs_hz, dt),
                     jnp.asarray(colatitude, dt), c=c)
