"""Room impulse responses of a multi-room plan with pyroomacoustics.

A plan is one non-convex polygon (its free space, see
``FloorPlan.acoustic_polygon``) extruded to the ceiling height, with one
material per wall edge and one each for floor and ceiling. The simulator is
pyroomacoustics' hybrid model: image sources up to ``ism_order`` plus ray
tracing for the late tail, with air absorption.

RIR conventions (both backends follow them):

* ``h[s, m, n]`` is the response at mic ``m`` to a unit impulse emitted by
  source ``s`` at time 0, sampled at ``fs``. As in pyroomacoustics, every
  arrival is delayed by :data:`RIR_DELAY_SAMPLES` (= 40, half the 81-tap
  fractional-delay filter), so a path of length ``d`` peaks at sample
  ``d / c * fs + 40``.
* Length policy: the output is ``min(longest response, round(rir_max_len_s
  * fs))`` taps, shorter responses zero-padded, longer ones truncated. Ray
  tracing is also stopped at ``rir_max_len_s`` (``time_thres``) so no work is
  spent on a tail that would be cut.

The 0.10.1 visibility bug: when no image source (not even the direct path)
is visible from any microphone, pyroomacoustics stores the visibility as
``int32`` zeros of shape ``[M, 1]``; ``images[:, visibility[m]]`` then
*indexes* image 0 — the source itself — and the RIR gets a direct path
straight through the wall. :func:`render_pyroomacoustics` (``guard=True``) replaces
such visibility with boolean ``False`` so the source contributes only its
ray-traced (diffracted-free, scattered) energy.

References: Scheibler, Bezzam, Dokmanić, "Pyroomacoustics", ICASSP 2018;
Allen & Berkley, JASA 1979 (image sources); Vorländer, "Auralization", 2008
(ray tracing).
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np
import pyroomacoustics as pra

from jaxssl._checks import check_array, check_finite, check_positive
from jaxssl.acoustics.settings import get_setting

__all__ = [
    "RIR_DELAY_SAMPLES",
    "to_pra_material",
    "render_pyroomacoustics",
    "render_shoebox_reference",
]

#: Samples by which every arrival is delayed (fractional-delay filter centre).
RIR_DELAY_SAMPLES = pra.constants.get("frac_delay_length") // 2

def to_pra_material(m, *, name: str = "material") -> pra.Material:
    """A ``pyroomacoustics.Material`` from the forms a scene may hold.

    Accepted: a ``pra.Material``; a string (pyroomacoustics database name,
    e.g. ``"brickwork"``); a float (flat energy absorption); a tuple
    ``(absorption, scattering)``; a dict with ``absorption``/``scattering``
    (or ``name``); or an object with those attributes (``jaxssl.scene``'s
    ``Material``). Absorption may be a name, a float or a sequence of
    per-octave-band coefficients (centres 125 Hz … 4 kHz, doubling).
    """
    if isinstance(m, pra.Material):
        return m
    if hasattr(m, "to_pyroomacoustics"):
        return m.to_pyroomacoustics()
    if isinstance(m, str):
        return _material(m, None, name)
    if isinstance(m, numbers.Real):
        return _material(float(m), None, name)
    if isinstance(m, (tuple, list)) and len(m) == 2:
        return _material(m[0], m[1], name)
    if isinstance(m, dict):
        d = m
    elif dataclasses.is_dataclass(m) or hasattr(m, "absorption") or hasattr(m, "name"):
        d = {k: getattr(m, k) for k in ("name", "absorption", "scattering") if hasattr(m, k)}
    else:
        raise ValueError(f"{name}: cannot make a material from {type(m).__name__}")
    absorption = d.get("absorption", None)
    if absorption is None:
        absorption = d.get("name", None)
    if absorption is None:
        raise ValueError(f"{name}: material needs a name or absorption coefficients")
    return _material(absorption, d.get("scattering", None), name)


_BANDS = (125.0, 250.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0)


def _material(absorption, scattering, name):
    if isinstance(absorption, str):
        if absorption not in pra.materials_absorption_table:
            raise ValueError(
                f"{name}: unknown pyroomacoustics material {absorption!r} "
                "(see pyroomacoustics.materials_absorption_table)"
            )
        ab = absorption
    elif isinstance(absorption, numbers.Real):
        ab = float(absorption)
        if not 0.0 <= ab <= 1.0:
            raise ValueError(f"{name}: absorption {ab} not in [0, 1]")
    else:
        coeffs = [float(a) for a in absorption]
        if not coeffs or len(coeffs) > len(_BANDS) or not all(0 <= a <= 1 for a in coeffs):
            raise ValueError(f"{name}: absorption bands must be 1..7 values in [0, 1]")
        ab = {"coeffs": coeffs, "center_freqs": list(_BANDS[: len(coeffs)])}
        if len(coeffs) == 1:
            ab = coeffs[0]
    if scattering is None:
        sc = None
    elif isinstance(scattering, str):
        sc = scattering
    elif isinstance(scattering, numbers.Real):
        sc = float(scattering)
    else:
        coeffs = [float(a) for a in scattering]
        sc = {"coeffs": coeffs, "center_freqs": list(_BANDS[: len(coeffs)])}
    if isinstance(ab, dict) and isinstance(sc, float):
        sc = {"coeffs": [sc] * len(ab["coeffs"]), "center_freqs": ab["center_freqs"]}
    if isinstance(ab, float) and isinstance(sc, dict):
        ab = {"coeffs": [ab] * len(sc["coeffs"]), "center_freqs": sc["center_freqs"]}
    return pra.Material(ab, sc)


def _build_room(corners, height, wall_materials, floor_material, ceiling_material, *, fs,
                settings, order):
    mats = [to_pra_material(m, name=f"wall_materials[{i}]") for i, m in enumerate(wall_materials)]
    floor = to_pra_material(floor_material, name="floor_material")
    ceiling = to_pra_material(ceiling_material, name="ceiling_material")
    room = pra.Room.from_corners(
        np.asarray(corners, dtype=np.float64).T,
        fs=int(fs),
        max_order=int(order),
        materials=mats,
        air_absorption=bool(get_setting(settings, "air_absorption")),
        ray_tracing=False,
    )
    room.extrude(float(height), materials={"floor": floor, "ceiling": ceiling})
    return room


def _enable_rt(room, settings):
    room.set_ray_tracing(
        n_rays=int(get_setting(settings, "n_rays")),
        receiver_radius=float(get_setting(settings, "receiver_radius")),
        energy_thres=float(get_setting(settings, "energy_thres")),
        time_thres=float(get_setting(settings, "rir_max_len_s")),
        hist_bin_size=float(get_setting(settings, "hist_bin_size")),
    )


def _apply_guard(room, guard: bool) -> list[bool]:
    """Fix the int-zeros visibility of sources with no visible image; returns which had any."""
    any_visible = []
    for s, src in enumerate(room.sources):
        vis = np.asarray(room.visibility[s]).astype(bool)
        any_visible.append(bool(vis.any()))
        empty = ~vis.any(axis=1)  # mics that see no image at all
        if not guard or not empty.any():
            continue
        # Boolean visibility (not int indices) and, for mics that see nothing, one extra
        # zero-amplitude image at the source so pyroomacoustics' RIR builder (which cannot
        # take an empty image set) gets a silent ISM part instead of the through-wall path.
        src.images = np.asfortranarray(np.concatenate(
            [src.images, np.asarray(src.position, src.images.dtype).reshape(-1, 1)], axis=1))
        src.damping = np.concatenate(
            [src.damping, np.zeros((src.damping.shape[0], 1), src.damping.dtype)], axis=1)
        src.directions = np.concatenate(
            [src.directions, np.zeros(src.directions.shape[:2] + (1,), src.directions.dtype)],
            axis=2)
        room.visibility[s] = np.concatenate([vis, empty[:, None]], axis=1)
    return any_visible


def _check_inputs(corners, height, wall_materials, mic_xyz, src_xyz, fs):
    corners = check_array("corners", corners, ndim=2, shape=(None, 2), dtype_kind="fiu")
    check_finite("corners", corners)
    if corners.shape[0] < 3:
        raise ValueError(f"corners: need at least 3 corners, got {corners.shape[0]}")
    check_positive("height", height)
    if len(wall_materials) != corners.shape[0]:
        raise ValueError(
            f"wall_materials: one material per wall edge needed ({corners.shape[0]}), "
            f"got {len(wall_materials)}"
        )
    mic_xyz = check_array("mic_xyz", mic_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    src_xyz = check_array("src_xyz", src_xyz, ndim=2, shape=(None, 3), dtype_kind="fiu")
    check_finite("mic_xyz", mic_xyz)
    check_finite("src_xyz", src_xyz)
    check_positive("fs", fs)
    return (np.asarray(corners, np.float64), np.asarray(mic_xyz, np.float64),
            np.asarray(src_xyz, np.float64))


def _inside_check(room, pts, name):
    for i, p in enumerate(pts):
        if not room.is_inside(p, include_borders=False):
            raise ValueError(f"{name}[{i}] = {tuple(np.round(p, 3))} is outside the room polygon")


def _fit_length(rirs, n_taps):
    out = np.zeros((len(rirs), len(rirs[0]), n_taps), dtype=np.float32)
    for s, row in enumerate(rirs):
        for m, h in enumerate(row):
            n = min(len(h), n_taps)
            out[s, m, :n] = h[:n]
    return out


def render_pyroomacoustics(corners, height, wall_materials, floor_material, ceiling_material,
                           mic_xyz, src_xyz, *, fs, settings=None, seed=0, guard=True,
                           all_at_once=False):
    """RIRs from each source to each mic in an extruded polygon room, by pyroomacoustics.

    Args:
      corners: ``[k, 2]`` metres, the floor polygon (either orientation; a
        simple polygon, possibly non-convex). Edge ``i`` joins corner ``i``
        and ``i + 1``.
      height: ceiling height in metres.
      wall_materials: ``k`` materials, one per edge (see :func:`to_pra_material`).
      floor_material, ceiling_material: materials of floor and ceiling.
      mic_xyz: ``[M, 3]`` metres, microphone positions.
      src_xyz: ``[S, 3]`` metres, source positions.
      fs: sample rate in Hz.
      settings: an ``AcousticsSpec`` (or dict) with ``ism_order``,
        ``ray_tracing``, ``n_rays``, ``air_absorption``, ``rir_max_len_s``,
        optional ``receiver_radius``; missing fields take
        :data:`jaxssl.acoustics.settings.DEFAULTS`.
      seed: seeds pyroomacoustics' random generators (ray tracing, tail
        noise) before each source, so results are reproducible bit for bit.
      guard: apply the visibility-bug guard (turn off only to demonstrate it).
      all_at_once: simulate all sources in one room object (pyroomacoustics
        loops over sources anyway; the default, one room per source, keeps
        per-source seeding simple and is as fast, see evals/bench_bank.py).

    Returns:
      ``[S, M, taps]`` float32, ``taps = min(longest RIR, round(rir_max_len_s * fs))``.

    References: pyroomacoustics 0.10.1 ``Room.from_corners``/``extrude``/``compute_rir``.
    """
    corners, mic_xyz, src_xyz = _check_inputs(corners, height, wall_materials, mic_xyz,
                                              src_xyz, fs)
    order = int(get_setting(settings, "ism_order"))
    if order < 0:
        raise ValueError(f"settings.ism_order: must be >= 0, got {order}")
    use_rt = bool(get_setting(settings, "ray_tracing"))
    max_taps = int(round(float(get_setting(settings, "rir_max_len_s")) * fs))
    if max_taps <= RIR_DELAY_SAMPLES:
        raise ValueError(f"settings.rir_max_len_s: too short for fs={fs}")
    pra.constants.set("num_threads", 1)  # deterministic summation order, 1 thread per process

    groups = [src_xyz] if all_at_once else [src_xyz[i : i + 1] for i in range(len(src_xyz))]
    rirs = []
    for gi, group in enumerate(groups):
        room = _build_room(corners, height, wall_materials, floor_material, ceiling_material,
                           fs=fs, settings=settings, order=order)
        if use_rt:
            _enable_rt(room, settings)
        room.add_microphone_array(pra.MicrophoneArray(mic_xyz.T, fs))
        if gi == 0:
            _inside_check(room, mic_xyz, "mic_xyz")
        _inside_check(room, group, "src_xyz" if all_at_once else f"src_xyz[{gi}:]")
        for p in group:
            room.add_source(p)
        pra.random.seed(int(seed) + gi)
        room.image_source_model()
        _apply_guard(room, guard)
        room.compute_rir()
        # room.rir is [mic][source]
        rirs.extend([[room.rir[m][s] for m in range(len(mic_xyz))] for s in range(len(group))])
    n_taps = min(max(len(h) for row in rirs for h in row), max_taps)
    return _fit_length(rirs, n_taps)


def render_shoebox_reference(size, material, mic_xyz, src_xyz, *, fs, settings=None):
    """The same simulation with ``pyroomacoustics.ShoeBox`` (its fast path), ``[S, M, taps]``.

    Used by the tests to check :func:`render_pyroomacoustics` on a box-shaped polygon.
    """
    mat = to_pra_material(material)
    room = pra.ShoeBox(
        np.asarray(size, float), fs=int(fs), max_order=int(get_setting(settings, "ism_order")),
        materials=mat, air_absorption=bool(get_setting(settings, "air_absorption")),
        ray_tracing=False,
    )
    if get_setting(settings, "ray_tracing"):
        _enable_rt(room, settings)
    room.add_microphone_array(pra.MicrophoneArray(np.asarray(mic_xyz, float).T, fs))
    for p in np.asarray(src_xyz, float):
        room.add_source(p)
    pra.constants.set("num_threads", 1)
    room.compute_rir()
    rirs = [[room.rir[m][s] for m in range(len(mic_xyz))] for s in range(len(src_xyz))]
    max_taps = int(round(float(get_setting(settings, "rir_max_len_s")) * fs))
    return _fit_length(rirs, min(max(len(h) for row in rirs for h in row), max_taps))
