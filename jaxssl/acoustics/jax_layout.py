"""One room layout as arrays for the JAX kernel: walls, materials per octave band, rooms.

:func:`prepare_layout` turns ``render_polygon``'s plan arguments into a :class:`Layout`
(NumPy), :func:`stack_layouts` stacks layouts of one wall count for ``vmap`` and
:func:`as_arrays` moves them to JAX. Materials are read with
:func:`jaxssl.acoustics.pyroom.to_pra_material` (the pyroomacoustics backend's
interpretation) and resampled to octave bands as pyroomacoustics does.

References: R. Scheibler et al., "Pyroomacoustics", ICASSP 2018.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl._checks import check_array, check_finite, check_positive
from jaxssl.acoustics import jax_ism, jax_rooms, jax_synth
from jaxssl.acoustics.pyroom import to_pra_material

__all__ = ["Layout", "prepare_layout", "as_arrays", "stack_layouts", "check_inside"]


class Layout(NamedTuple):
    """One room layout as arrays (stackable along a leading axis for ``vmap``).

    Attributes:
      walls: :class:`jax_ism.Walls` padded to ``W`` walls.
      height: ceiling height (m).
      wall_alpha, wall_scatter: ``[W, B]`` energy absorption / scattering.
      floor_alpha, ceil_alpha, floor_scatter, ceil_scatter: ``[B]``.
      air: ``[B]`` air energy absorption (1/m), zeros when disabled.
      area: floor area (m^2); perimeter: total wall length (m).
      rooms: optional :class:`jax_rooms.Rooms`: the tail then follows the coupled-room
        model (source room -> array room through the doors) instead of one volume.
    """

    walls: jax_ism.Walls
    height: jax.Array
    wall_alpha: jax.Array
    wall_scatter: jax.Array
    floor_alpha: jax.Array
    ceil_alpha: jax.Array
    floor_scatter: jax.Array
    ceil_scatter: jax.Array
    air: jax.Array
    area: jax.Array
    perimeter: jax.Array
    rooms: jax_rooms.Rooms | None = None


def _material_bands(m, centers, name):
    """``(alpha [B], scatter [B], flat)`` of a material at the octave centres."""
    pm = to_pra_material(m, name=name)
    ab = pm.energy_absorption
    sc = pm.scattering
    flat = len(ab["coeffs"]) == 1 and len(sc["coeffs"]) == 1
    alpha = jax_synth.band_values(ab["coeffs"], ab.get("center_freqs", centers), centers)
    scat = jax_synth.band_values(sc["coeffs"], sc.get("center_freqs", centers), centers)
    return alpha, scat, flat


def _resolve_materials(wall_materials, floor_material, ceiling_material, fs, air_absorption):
    centers = jax_synth.octave_centers(fs)
    mats = [_material_bands(m, centers, f"wall_materials[{i}]")
            for i, m in enumerate(wall_materials)]
    fl = _material_bands(floor_material, centers, "floor_material")
    ce = _material_bands(ceiling_material, centers, "ceiling_material")
    multi = air_absorption or not all(x[2] for x in mats + [fl, ce])
    if not multi:
        centers = centers[:1]
    nb = len(centers)
    wall_alpha = np.stack([m[0][:nb] for m in mats])
    wall_scatter = np.stack([m[1][:nb] for m in mats])
    if air_absorption:
        air = jax_synth.band_values(jax_synth.AIR_ABSORPTION_20C, jax_synth.AIR_CENTERS,
                                    centers)
    else:
        air = np.zeros(nb)
    return wall_alpha, wall_scatter, fl[0][:nb], fl[1][:nb], ce[0][:nb], ce[1][:nb], air


def _ccw(corners):
    c = np.asarray(corners, np.float64)
    x, y = c[:, 0], c[:, 1]
    area2 = np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    # pyroomacoustics reverses clockwise corners (keeping the material list as given)
    return (c[::-1].copy() if area2 <= 0 else c), abs(area2) / 2.0


def prepare_layout(corners, height, wall_materials, floor_material, ceiling_material, *, fs,
                   air_absorption=True, n_walls=None, n_bands=None, rooms=None) -> Layout:
    """A :class:`Layout` (NumPy arrays) from ``render``'s plan arguments.

    Args:
      corners: ``[k, 2]`` metres (clockwise corners are reversed, as
        pyroomacoustics does).
      height: ceiling height (m).
      wall_materials: ``k`` materials (anything ``pyroom.to_pra_material`` takes).
      floor_material, ceiling_material: materials.
      fs: sample rate (fixes the octave bands).
      air_absorption: include air absorption.
      n_walls: pad to this many walls (default ``k``).
      n_bands: force the band count (``1`` only allowed for flat materials
        without air absorption; default: 1 if so, else all octave bands).
      rooms: optional :class:`jax_rooms.Rooms` (``wall_room`` labels the edges of
        ``corners`` as given) for the coupled-room tail.
    """
    corners = check_array("corners", corners, ndim=2, shape=(None, 2), dtype_kind="fiu")
    check_finite("corners", corners)
    if corners.shape[0] < 3:
        raise ValueError(f"corners: need at least 3 corners, got {corners.shape[0]}")
    check_positive("height", height)
    if len(wall_materials) != corners.shape[0]:
        raise ValueError(f"wall_materials: one material per wall edge needed "
                         f"({corners.shape[0]}), got {len(wall_materials)}")
    c, area = _ccw(corners)
    wa, ws, fa, fsc, ca, csc, air = _resolve_materials(wall_materials, floor_material,
                                                       ceiling_material, fs, air_absorption)
    nb = wa.shape[1]
    if n_bands is not None and n_bands != nb:
        if nb != 1:
            raise ValueError(f"n_bands: materials need {nb} bands, got {n_bands}")
        wa, ws, fa, fsc, ca, csc, air = (np.repeat(v, n_bands, axis=-1)
                                         for v in (wa, ws, fa, fsc, ca, csc, air))
    walls = jax_ism.wall_segments(c, n_walls)
    k = c.shape[0]
    pad = walls.a.shape[0] - k
    wa = np.concatenate([wa, np.zeros((pad, wa.shape[1]))])
    ws = np.concatenate([ws, np.zeros((pad, ws.shape[1]))])
    perim = float(np.sum(np.linalg.norm(np.roll(c, -1, 0) - c, axis=1)))
    if rooms is not None:
        wr = np.asarray(rooms.wall_room)[:k]
        if len(wr) != k:
            raise ValueError(f"rooms: wall_room has {len(wr)} labels for {k} walls")
        if not np.array_equal(c, corners):  # reversed: edge i is the input's edge k - 2 - i
            wr = wr[(k - 2 - np.arange(k)) % k]
        rooms = rooms._replace(wall_room=np.concatenate([wr, np.full(pad, -1, np.int32)]))
    return Layout(walls, np.float64(height), wa, ws, fa, ca, fsc, csc, air, np.float64(area),
                  np.float64(perim), rooms)


def as_arrays(layout: Layout) -> Layout:
    """A (stacked) :class:`Layout` of NumPy arrays as JAX arrays: floats in the default
    float dtype, integer and boolean fields (masks, room labels) kept."""
    dtype = jnp.zeros(()).dtype

    def conv(x):
        x = np.asarray(x)
        return jnp.asarray(x, dtype) if x.dtype.kind == "f" else jnp.asarray(x)

    return jax.tree_util.tree_map(conv, layout)


def stack_layouts(layouts) -> Layout:
    """Stack layouts (same ``W`` and ``B``) along a new leading axis for ``vmap``.

    Door geometries of coupled rooms (``Rooms.door_seg`` / ``door_rooms``) are padded to the
    largest door count first (padding doors join no room)."""
    layouts = list(layouts)
    segs = [None if lay.rooms is None else lay.rooms.door_seg for lay in layouts]
    if all(x is not None for x in segs) and len({x.shape[0] for x in segs}) > 1:
        n = max(x.shape[0] for x in segs)

        def pad(lay):
            r = lay.rooms
            k = n - r.door_seg.shape[0]
            return lay._replace(rooms=r._replace(
                door_seg=np.concatenate([r.door_seg, np.zeros((k, 2, 2))]),
                door_rooms=np.concatenate([r.door_rooms, np.full((k, 2), -1, np.int32)])))

        layouts = [pad(lay) for lay in layouts]
    return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *layouts)


def check_inside(layout: Layout, pts, name):
    """Raise ValueError (naming ``name[i]``) when a point is outside the polygon or below floor / above ceiling."""
    a = np.asarray(layout.walls.a)[np.asarray(layout.walls.mask)]
    b = np.asarray(layout.walls.b)[np.asarray(layout.walls.mask)]
    for i, p in enumerate(np.asarray(pts, np.float64)):
        x, y = p[0], p[1]
        cond = (a[:, 1] > y) != (b[:, 1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        inside = np.sum(cond & (x < xc)) % 2 == 1
        if not inside or not 0.0 < p[2] < float(layout.height):
            raise ValueError(f"{name}[{i}] = {tuple(np.round(p, 3))} is outside the room")
