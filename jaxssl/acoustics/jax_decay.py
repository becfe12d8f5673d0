"""Decay of the JAX backend's diffuse tail: rates, energy densities and the envelope.

Single exponentials (Fitzroy, Eyring), the direction-resolved (non-exponential) decay of
a box-like volume, the 2.5-D layered density (exact floor/ceiling images times an
in-plane response), pyroomacoustics' tail-synthesis gain, and the per-band amplitude
envelope of the tail joined to the image-source part (:func:`tail_envelope`).

References: C. F. Eyring, "Reverberation time in 'dead' rooms", JASA 1, 1930;
D. Fitzroy, "Reverberation formula which seems to be more accurate with nonuniform
distribution of absorption", JASA 31, 1959; H. Kuttruff, "Room Acoustics", 5th ed.,
2009 (diffuse-field energy density, mean free path 4V/S, reflection rate cS/4V);
R. Scheibler et al., "Pyroomacoustics", ICASSP 2018.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

__all__ = [
    "decay_rates",
    "directional_rates",
    "direction_average",
    "directional_density",
    "plane_rates",
    "vertical_stack",
    "layered_density",
    "pra_sequence_gain",
    "tail_envelope",
]


def decay_rates(volume, surface, areas, alphas, air, c: float, model: str = "fitzroy"):
    """Energy decay rates (1/s) per band of the diffuse tail.

    Args:
      volume, surface: room volume (m^3) and total surface (m^2).
      areas: ``[3]`` surface per axis group (plan x, plan y, floor + ceiling);
        a wall of area ``A`` with unit normal ``n`` counts ``A n_x^2`` to x and
        ``A n_y^2`` to y.
      alphas: ``[3, B]`` area-weighted absorption of each group.
      air: ``[B]`` air energy absorption (1/m).
      c: speed of sound.
      model: ``'eyring'`` (one mean absorption) or ``'fitzroy'`` (the
        reverberation time is the area-weighted mean of the Eyring times of
        the three axis groups, which follows rooms with very uneven absorption,
        e.g. an absorbing floor between reflective walls, much better);
        ``'directional'`` gives Fitzroy's rate here (its non-exponential density is
        :func:`directional_density`).

    Returns:
      ``[B]`` decay rates ``delta`` with energy ``~ exp(-delta t)``.

    References: C. F. Eyring, JASA 1, 1930; D. Fitzroy, "Reverberation formula
    which seems to be more accurate with nonuniform distribution of absorption",
    JASA 31, 1959.
    """
    if model == "eyring":
        mean_alpha = jnp.sum(areas[:, None] * alphas, axis=0) / surface
        rate = c * surface * -jnp.log1p(-mean_alpha) / (4.0 * volume)
    elif model in ("fitzroy", "directional"):
        rate_axis = c * surface * -jnp.log1p(-alphas) / (4.0 * volume)  # [3, B]
        t_mean = jnp.sum((areas / surface)[:, None] / rate_axis, axis=0)
        rate = 1.0 / t_mean
    else:
        raise ValueError(f"model: expected 'eyring' or 'fitzroy', got {model!r}")
    return rate + c * air


def _fibonacci_dirs(n_dir: int) -> np.ndarray:
    """``|u|`` of ``n_dir`` Fibonacci directions on the unit sphere, ``[D, 3]``."""
    k = np.arange(n_dir) + 0.5
    uz = 1.0 - 2.0 * k / n_dir
    phi = np.pi * (1.0 + 5.0**0.5) * k
    rxy = np.sqrt(1.0 - uz**2)
    return np.abs(np.stack([rxy * np.cos(phi), rxy * np.sin(phi), uz], axis=-1))


def directional_rates(volume, areas, alphas, air, c: float, n_dir: int = 512):
    """Energy decay rates ``[D, B]`` (1/s) of sound travelling along each of ``n_dir``
    directions ``u``: ``c sum_g |u_g| S_g / (2 V) (-ln(1 - alpha_g)) + c m`` (``alpha_g``
    clipped to 0.999; see
    :func:`directional_density`; arguments as :func:`decay_rates`)."""
    u = _fibonacci_dirs(n_dir)
    hits = jnp.asarray(u, alphas.dtype) * (areas / (2.0 * volume))[None]  # [D, 3] per metre
    # a fully absorbing group (alpha 1, e.g. carpet extrapolated to 8 kHz) would give an
    # infinite rate: clip as the coupled rooms do
    return c * hits @ -jnp.log1p(-jnp.clip(alphas, 0.0, 0.999)) + c * air[None]


def direction_average(t, rate, offset=None):
    """``<exp(-(rate_u - offset) t)>_u`` ``[T, B]`` over the directions of ``rate [D, B]``
    (``offset [B]``, default 0), ``t [T]`` clipped at 0."""
    tp = jnp.clip(t, 0.0, None)
    if offset is not None:
        rate = rate - offset[None]
    n_dir = rate.shape[0]
    acc = jnp.zeros((t.shape[0], rate.shape[-1]), rate.dtype)
    for d0 in range(0, n_dir, 64):  # chunks: [T, 64, B] at a time
        acc = acc + jnp.sum(jnp.exp(-rate[None, d0 : d0 + 64] * tp[:, None, None]), axis=1)
    return acc / n_dir


def directional_density(t, volume, surface, areas, alphas, air, c: float, n_dir: int = 512):
    """Direction-averaged energy density ``[T, B]`` (1/m^3) per unit injected energy.

    Sound travelling along the unit direction ``u`` meets the surfaces of axis group ``g``
    (area ``S_g``, both sides) ``c |u_g| S_g / (2 V)`` times per second (exact for a box:
    ``c |u_x| / L_x``), each time keeping ``1 - alpha_g``; with the energy spread evenly
    over directions,
    ``E(t) = <exp(-c t sum_g |u_g| S_g / (2 V) (-ln(1 - alpha_g)))>_u exp(-c m t) / V``
    (quadrature over ``n_dir`` Fibonacci directions, :func:`directional_rates`). The mean
    rate over ``u`` is
    Eyring's with area-weighted ``-ln(1 - alpha)``; the spread of rates keeps the grazing
    energy between reflective walls alive (the slow late decay Fitzroy's formula aims at)
    while the energy towards an absorbing ceiling dies early. A single exponential with
    Fitzroy's rate puts that energy into the first ~150 ms instead: in a 6 x 5 x 2.7 m box
    (plasterboard walls, linoleum floor, ceiling tiles) it is 4-7 dB above order-60 image
    sources at 25-150 ms.

    Args:
      t: ``[T]`` seconds (negative: before the direct sound, density 0).
      volume, surface, areas, alphas, air, c: as :func:`decay_rates`.
      n_dir: directions of the quadrature.

    References: H. Kuttruff, "Room Acoustics", 2009, ch. 5 (decay in a specular
    rectangular room); D. Fitzroy, JASA 31, 1959.
    """
    del surface
    rate = directional_rates(volume, areas, alphas, air, c, n_dir)  # [D, B]
    return direction_average(t, rate) / volume * (t > 0)[:, None]


def plane_rates(volume, areas, alphas, n_phi: int = 64):
    """In-plane absorption exponents ``[P, B]`` per metre of horizontal travel along
    ``n_phi`` plan directions ``phi`` (midpoints of ``[0, pi / 2]``; ``|cos|``, ``|sin|``
    make the quarter enough): ``sum_g |u_g(phi)| S_g / (2 V) (-ln(1 - alpha_g))`` over the
    plan-x and plan-y wall groups (``alpha`` clipped to 0.999; arguments as
    :func:`decay_rates`; floor and ceiling are left to :func:`layered_density`). In a box
    ``S_x / (2 V) = 1 / L_x``: a horizontal path of length ``rho`` meets ``rho |cos phi| / L_x``
    x-walls."""
    phi = (np.arange(n_phi) + 0.5) * (0.5 * np.pi / n_phi)
    u = np.stack([np.abs(np.cos(phi)), np.abs(np.sin(phi))], axis=-1)  # [P, 2]
    hits = jnp.asarray(u, alphas.dtype) * (areas[:2] / (2.0 * volume))[None]  # [P, 2] per m
    return hits @ -jnp.log1p(-jnp.clip(alphas[:2], 0.0, 0.999))


@functools.lru_cache(maxsize=16)
def vertical_stack(n_vert: int):
    """All floor/ceiling image sources of order ``<= n_vert`` in closed form (NumPy,
    static): ``(k [V], sign [V], n_floor [V], n_ceil [V])``, the image of a source at height
    ``z`` (room height ``h``) lying at ``2 k h + sign z`` (``sign = +1``: ``|k|`` floor and
    ``|k|`` ceiling reflections; ``-1``: ``|k| + 1`` floor and ``|k|`` ceiling for ``k <= 0``,
    ``k - 1`` and ``k`` for ``k >= 1``), the same images as ``jax_ism.vertical_images``."""
    rows = []
    for k in range(-n_vert, n_vert + 1):
        rows.append((k, 1, abs(k), abs(k)))
        rows.append((k, -1, abs(k) + 1, abs(k)) if k <= 0 else (k, -1, k - 1, k))
    out = np.array([r for r in rows if r[2] + r[3] <= n_vert], np.int64)
    out = tuple(np.ascontiguousarray(out[:, i]) for i in range(4))
    for a in out:
        a.setflags(write=False)
    return out


def layered_density(t, src_z, rcv_z, height, g_plane, d_rho, floor_alpha, ceil_alpha, air,
                    c: float, n_vert: int, *, order: int | None = None, nu_plane=None):
    """Energy density ``[T, B]`` (1/m^3 per unit injected energy) of a 2.5-D room: the exact
    sum over its floor/ceiling image sources times an in-plane (horizontal) response.

    Walls are vertical and span floor to ceiling, so a path of length ``d = c t`` to the
    floor/ceiling image ``k`` (height offset ``dz_k`` from the receiver, ``n_f`` floor and
    ``n_c`` ceiling reflections) travels ``rho_k = sqrt(d^2 - dz_k^2)`` horizontally, and the
    wall reflections depend on that horizontal path only. Horizontal images lie in the plane
    with a density of one per plan area ``A``: the ring of width ``d dd / rho`` at ``rho_k``
    holds ``2 pi d dd / A`` of them, each of energy ``1 / d^2``, so
    ``E(t) = sum_k (1 - alpha_f)^n_f (1 - alpha_c)^n_c g(rho_k) / (2 d) exp(-m d)``
    with ``g(rho) = <exp(-rho b(phi))>_phi / A`` (1/m^2) for one room
    (:func:`plane_rates`), or the direction-resolved coupled rooms' in-plane response
    (``jax_rooms.plane_modes``). It averages to ``1 / V`` when nothing absorbs (the
    ``|dz_k| < d`` images are ``~ 2 d / h``). Unlike :func:`directional_density`, floor and
    ceiling keep their own coefficients (no mean of the two) and the grazing paths with
    few floor/ceiling reflections are counted image by image (a continuous ``|u_z|`` gives
    them a mean ``exp`` of the count): in a 6 x 5 x 2.7 m box with a carpet floor and a
    tile ceiling this sum is within 0.2 dB of the box's image sources at 50-390 ms in
    every band, ``directional_density`` 0.6 (1-2 kHz) to 5.5 dB (8 kHz) low.

    Args:
      t: ``[T]`` seconds since emission (density 0 for ``t <= 0``).
      src_z, rcv_z, height: source and receiver heights, room height (m).
      g_plane: ``[N, B]`` in-plane response at ``rho = 0, d_rho, 2 d_rho, ...`` (1/m^2);
        linear in between, the last value beyond.
      d_rho: its spacing (m).
      floor_alpha, ceil_alpha, air: ``[B]`` (alphas clipped to 0.999; air 1/m).
      c: speed of sound; n_vert: floor/ceiling orders summed (static; cover ``c t / h``).
      order: optional image-source order already rendered: image ``k`` then counts only
        paths with more than ``order - n_f - n_c`` wall reflections, their number being
        Poisson with mean ``nu_plane rho_k`` (``nu_plane = P / (pi A)`` per metre: the
        plan's 2-D mean free path ``pi A / P``, perimeter ``P``).

    References: J. B. Allen, D. A. Berkley, JASA 65(4), 1979 (image sources of a box);
    H. Kuttruff, "Room Acoustics", 2009, ch. 4-5 (image-source density, 2-D mean free path
    ``pi A / P``).
    """
    k, sign, n_f, n_c = (np.asarray(a) for a in vertical_stack(int(n_vert)))
    dtype = g_plane.dtype
    dz = 2.0 * height * jnp.asarray(k, dtype) + jnp.asarray(sign, dtype) * src_z - rcv_z  # [V]
    d = c * jnp.clip(t, 0.0, None)  # [T]
    rho2 = d[:, None] ** 2 - dz[None] ** 2  # [T, V]
    on = (rho2 > 0.0) & (t > 0.0)[:, None]
    rho = jnp.where(on, jnp.sqrt(jnp.where(on, rho2, 1.0)), 0.0)  # (finite gradients)
    x = rho / d_rho
    n_g = g_plane.shape[0]
    i0 = jnp.clip(jnp.floor(x), 0, n_g - 2).astype(jnp.int32)
    w = jnp.clip(x - i0, 0.0, 1.0)[..., None]
    # (coupled responses can dip below 0 by round-off near rho = 0: clip)
    g = jnp.clip(g_plane[i0] * (1.0 - w) + g_plane[i0 + 1] * w, 0.0, None)  # [T, V, B]
    lq = (jnp.asarray(n_f, dtype)[:, None] * jnp.log1p(-jnp.clip(floor_alpha, 0.0, 0.999))[None]
          + jnp.asarray(n_c, dtype)[:, None] * jnp.log1p(-jnp.clip(ceil_alpha, 0.0, 0.999))[None])
    terms = g * jnp.exp(lq)[None]  # [T, V, B]
    if order is not None:
        left = int(order) - (n_f + n_c)  # wall reflections the early part has rendered
        nu = nu_plane * rho
        term = jnp.exp(-nu)
        cdf = jnp.zeros_like(nu)
        for j in range(max(int(order), 0) + 1):
            cdf = cdf + jnp.where(jnp.asarray(j <= left)[None], term, 0.0)
            term = term * nu / (j + 1)
        terms = terms * jnp.clip(1.0 - cdf, 0.0, 1.0)[..., None]
    terms = jnp.where(on[..., None], terms, 0.0)
    dens = jnp.sum(terms, axis=1) / (2.0 * jnp.maximum(d, 1e-9))[:, None]
    return dens * jnp.exp(-air[None] * d[:, None])


def pra_sequence_gain(t, volume, fs: float, c: float, max_rate: float = 10000.0, t0=0.0):
    """Energy gain ``[T]`` of pyroomacoustics' ray-tracing tail over its own histogram:
    ``mu / (1 - exp(-mu))``, ``mu = min(4 pi c^3 t^2 / V, max_rate) / fs`` pulses per sample.

    ``simulation.rt.compute_rt_rir`` (0.10-0.11) scales a Poisson pulse train of rate
    ``min(4 pi c^3 t^2 / V, 10000)`` to unit energy per histogram bin with
    ``seq_rolling_power`` of ``binary_sequence``, which writes one +-1 per *occupied* sample,
    while ``directional_sequence`` *adds* the pulses that share a sample: the synthesised tail
    carries ``E[N] / P(N > 0)`` times the histogram's energy, ``N ~ Poisson(mu)`` per sample,
    i.e. +1.29 dB at 16 kHz and +0.44 dB at 48 kHz once the rate saturates (measured on the
    sequence itself: +1.32 / +0.44 dB). pyroomacoustics' hybrid RIRs therefore sit that much
    above their own deep image sources in a box; the ``'2.5d'`` tail applies the same gain so
    that the two backends' direct-to-reverberant ratios agree.

    ``t0``: pyroomacoustics' ``poisson_sequence`` starts its pulses at the direct sound
    ``t0`` and evaluates the rate at ``t0 + times``, ``times`` being already measured from
    emission, i.e. at ``t + t0`` (``simulation/rt.py``, 0.10.1); ``t0 = |src - mic| / c``
    reproduces that (the sequence, and so the gain, starts only at ``t = t0``; default 0:
    the rate at ``t``).

    Args:
      t: ``[T]`` seconds since emission (gain 1 for ``t <= 0``); volume: m^3 (the plan's, as
        pyroomacoustics' ``room.get_volume()``); fs: sample rate; c: speed of sound.
    """
    if isinstance(t0, float) and t0 == 0.0:  # (the historic expression, bit for bit)
        rate = jnp.minimum(4.0 * jnp.pi * c**3 * jnp.clip(t, 0.0, None) ** 2 / volume,
                           max_rate)
    else:
        tp = jnp.clip(t, 0.0, None)
        rate = jnp.where(tp > 0.0, jnp.minimum(4.0 * jnp.pi * c**3 * (tp + t0) ** 2 / volume,
                                               max_rate), 0.0)
    mu = jnp.maximum(rate / fs, 1e-6)
    return mu / -jnp.expm1(-mu)


def tail_envelope(n_taps: int, fs: float, volume, surface, delta, order: int, c: float,
                  delay: int, density=None, weighted: bool = False):
    """Standard deviation per sample and band of the diffuse late tail.

    Single-volume model: the expected energy per sample of a diffuse
    reverberant field driven by a unit impulse, with pyroomacoustics'
    amplitude convention (direct path ``1 / d``), is
    ``4 pi c / (V fs) * exp(-delta_b t)`` (image-source density
    ``4 pi r^2 dr / V``), with decay rates from :func:`decay_rates`. The
    image sources rendered explicitly (orders ``<= K``) are removed on
    average by the factor ``1 - P(N <= K)``, ``N ~ Poisson(c S t / (4 V))``
    (reflections met by a path of length ``c t``), so the tail joins the
    early part without a gap or a double count.

    Args:
      n_taps, fs: output grid.
      volume, surface: room volume (m^3) and surface (m^2).
      delta: ``[B]`` energy decay rates (1/s).
      order: image-source order already rendered.
      c: speed of sound.
      delay: samples of delay of every arrival (the fractional filter centre).
      density: optional ``[n_taps, B]`` energy density per unit injected energy (1/m^3)
        replacing the single volume's ``exp(-delta t) / V``, e.g. the coupled-room
        response of :func:`jax_rooms.coupled_response` at ``t``.
      weighted: ``density`` already leaves out the rendered orders (e.g.
        :func:`layered_density` with ``order``): no Poisson factor.

    Returns:
      ``[n_taps, B]`` standard deviations.
    """
    t = (jnp.arange(n_taps, dtype=volume.dtype) - delay) / fs
    tp = jnp.clip(t, 0.0, None)
    nu = c * surface / (4.0 * volume) * tp
    cdf = jnp.zeros_like(tp)
    term = jnp.exp(-nu)
    for n in range(order + 1):
        cdf = cdf + term
        term = term * nu / (n + 1)
    weight = jnp.clip(1.0 - cdf, 0.0, 1.0) * (t > 0)
    if weighted:
        weight = (t > 0).astype(tp.dtype)
    if density is None:
        density = jnp.exp(-delta[None] * tp[:, None]) / volume
    energy = 4.0 * jnp.pi * c / fs * weight[:, None] * density
    return jnp.sqrt(energy + 1e-30) * (t > 0)[:, None]
