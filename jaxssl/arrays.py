"""Microphone array geometry: uniform circular / linear arrays, subsets, pairs.

All functions return **NumPy** arrays (float64 positions in metres, int64
indices). Geometry is a static configuration, not a traced value: compute it
once in Python and pass it to the jitted kernels (``jnp.asarray`` happens
there, in whatever float dtype is active).

Coordinate frame: x forward (azimuth 0), y left, z up; azimuth is measured
counter-clockwise from +x seen from above (right-handed, the convention of
pyroomacoustics' ``circular_2D_array`` and of ``jaxssl.doa.steering``).

References: pyroomacoustics ``beamforming.circular_2D_array`` /
``linear_2D_array``; the thesis 16-mic UCA (Zhang, M.S. thesis, UCLA 2019).
"""

from __future__ import annotations

import numpy as np

from jaxssl._checks import check_array, check_finite, check_int, check_positive

__all__ = ["uca", "ula", "uniform_subset", "mic_pairs"]


def _center(center) -> np.ndarray:
    c = check_array("center", np.asarray(center), ndim=1, dtype_kind="fiu")
    if c.shape[0] not in (2, 3):
        raise ValueError(f"center: expected 2 or 3 coordinates, got shape {c.shape}")
    check_finite("center", c.astype(np.float64))
    c = c.astype(np.float64)
    if c.shape[0] == 2:
        c = np.concatenate([c, [0.0]])
    return c


def _heading(heading) -> float:
    if isinstance(heading, bool) or not np.isscalar(heading) or not np.isfinite(heading):
        raise ValueError(f"heading: expected a finite angle in radians, got {heading!r}")
    return float(heading)


def uca(n_mics: int, radius: float, center=(0.0, 0.0, 0.0), *, heading: float = 0.0) -> np.ndarray:
    """Uniform circular array in the horizontal plane.

    Mic ``m`` sits at azimuth ``heading + 2*pi*m/n_mics`` (mic 0 at azimuth
    ``heading``, i.e. on +x for ``heading=0``; counter-clockwise numbering).

    Args:
      n_mics: number of microphones (>= 1).
      radius: circle radius in metres (> 0).
      center: array centre ``(x, y, z)`` or ``(x, y)`` (z = 0) in metres.
      heading: rotation of the whole array (radians, CCW), e.g. the robot yaw.

    Returns:
      float64 ``[n_mics, 3]`` mic positions in metres.

    References: pyroomacoustics ``circular_2D_array(center, M, phi0, radius)``
    (same ordering and orientation, transposed and lifted to 3-D).
    """
    n_mics = check_int("n_mics", n_mics, min_value=1)
    radius = check_positive("radius", radius)
    c = _center(center)
    phi = _heading(heading) + 2.0 * np.pi * np.arange(n_mics) / n_mics
    xyz = np.zeros((n_mics, 3), dtype=np.float64)
    xyz[:, 0] = c[0] + radius * np.cos(phi)
    xyz[:, 1] = c[1] + radius * np.sin(phi)
    xyz[:, 2] = c[2]
    return xyz


def ula(n_mics: int, spacing: float, center=(0.0, 0.0, 0.0), *, heading: float = 0.0) -> np.ndarray:
    """Uniform linear array in the horizontal plane, centred on ``center``.

    The array axis points at azimuth ``heading`` (0 = +x); mic 0 is at the
    negative end, mic ``n_mics-1`` at the positive end:
    ``p_m = center + (m - (n_mics-1)/2) * spacing * (cos heading, sin heading, 0)``.

    Args:
      n_mics: number of microphones (>= 1).
      spacing: distance between neighbouring mics in metres (> 0).
      center: array centre ``(x, y, z)`` or ``(x, y)`` in metres.
      heading: azimuth of the array axis (radians, CCW from +x).

    Returns:
      float64 ``[n_mics, 3]`` mic positions in metres.

    References: pyroomacoustics ``linear_2D_array(center, M, phi, d)``.
    """
    n_mics = check_int("n_mics", n_mics, min_value=1)
    spacing = check_positive("spacing", spacing)
    c = _center(center)
    h = _heading(heading)
    offs = (np.arange(n_mics) - (n_mics - 1) / 2.0) * spacing
    u = np.array([np.cos(h), np.sin(h), 0.0])
    return c[None, :] + offs[:, None] * u[None, :]


def uniform_subset(n_mics: int, k: int) -> np.ndarray:
    """Indices of ``k`` uniformly spaced mics out of ``n_mics`` (every ``n/k``-th).

    ``uniform_subset(16, 4) == [0, 4, 8, 12]``: the thesis's 2/4/8-of-16
    comparison, which keeps a UCA uniform.

    Args:
      n_mics: total number of mics (>= 1).
      k: subset size, 1 <= k <= n_mics, must divide ``n_mics``.

    Returns:
      int64 ``[k]`` indices, increasing, starting at 0.

    Raises:
      ValueError: naming ``k`` if it does not divide ``n_mics``.
    """
    n_mics = check_int("n_mics", n_mics, min_value=1)
    k = check_int("k", k, min_value=1, max_value=n_mics)
    if n_mics % k:
        raise ValueError(f"k: must divide n_mics={n_mics} for a uniform subset, got {k}")
    return np.arange(0, n_mics, n_mics // k, dtype=np.int64)


def mic_pairs(n_mics: int) -> np.ndarray:
    """All unordered mic pairs ``(i, j)``, ``i < j``, in lexicographic order.

    Args:
      n_mics: number of mics (>= 2).

    Returns:
      int64 ``[n_mics*(n_mics-1)//2, 2]``, e.g. ``mic_pairs(3) ==
      [[0, 1], [0, 2], [1, 2]]``.
    """
    n_mics = check_int("n_mics", n_mics, min_value=2)
    i, j = np.triu_indices(n_mics, k=1)
    return np.stack([i, j], axis=1).astype(np.int64)
