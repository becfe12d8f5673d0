"""Coupled-room tail (jax_rooms) vs an independent NumPy/SciPy solution of the same ODE."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from jaxssl.acoustics import jax_backend as jb
from jaxssl.acoustics import jax_rooms
from tests.conftest import TWO_ROOMS

C = 343.0
FS = 8000
# two 4 x 4 m rooms, 0.2 m wall at x = 4..4.2 with a 0.9 m door (y = 1.0 .. 1.9)
# room of each wall: left room 0 for x <= 4, right room 1 for x >= 4.2 (jamb faces: by side)
WALL_ROOM = [0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0]
OUTLINES = [np.array([[0, 0], [4.1, 0], [4.1, 4], [0, 4]], float),
            np.array([[4.1, 0], [8, 0], [8, 4], [4.1, 4]], float)]


def _ode_reference(volume, a_eq, s_open, src, t):
    """Energy density in every room after unit energy in ``src`` (SciPy expm, one band)."""
    v = np.asarray(volume, float)
    k = np.diag(a_eq + s_open.sum(1)) - s_open
    m = -(C / 4.0) * (k / v[:, None])
    e0 = np.zeros(len(v))
    e0[src] = 1.0 / v[src]
    return np.stack([scipy.linalg.expm(m * ti) @ e0 for ti in t])


def test_coupled_response_equals_scipy_expm_and_ode_integration(x64):
    """Three rooms in a row (doors 1.0 m^2 and 2.5 m^2), 4 bands: <= 1e-9 relative."""
    volume = np.array([40.0, 25.0, 60.0])
    rng = np.random.default_rng(0)
    a_eq = rng.uniform(3.0, 15.0, (3, 4))  # [R, B]
    s_open = np.array([[0, 1.0, 0], [1.0, 0, 2.5], [0, 2.5, 0]])
    rates, phi = jax.jit(jax_rooms.coupled_modes, static_argnums=3)(
        jnp.asarray(volume), jnp.asarray(a_eq), jnp.asarray(s_open), C)
    t = np.linspace(0.0, 0.8, 41)
    for src in range(3):
        for rcv in range(3):
            g = np.asarray(jax_rooms.coupled_response(rates, phi, src, rcv, jnp.asarray(t)))
            for b in range(4):
                ref = _ode_reference(volume, a_eq[:, b], s_open, src, t)[:, rcv]
                np.testing.assert_allclose(g[:, b], ref, rtol=1e-9, atol=1e-12 * ref.max())
    # and a plain Runge-Kutta integration of the balance equations (band 0, source in room 0)
    v = volume

    def rhs(_, e):
        out = np.empty(3)
        for i in range(3):
            flux = sum(s_open[i, j] * (e[j] - e[i]) for j in range(3))
            out[i] = (C / 4.0) * (flux - a_eq[i, 0] * e[i]) / v[i]
        return out

    sol = scipy.integrate.solve_ivp(rhs, (0, 0.8), [1.0 / v[0], 0, 0], t_eval=t, rtol=1e-10,
                                    atol=1e-14)
    for rcv in range(3):
        g = np.asarray(jax_rooms.coupled_response(rates, phi, 0, rcv, jnp.asarray(t)))[:, 0]
        np.testing.assert_allclose(g, sol.y[rcv], rtol=1e-6, atol=1e-9 * sol.y[0].max())


def test_room_params_match_eyring_by_hand(x64):
    rooms = jax_rooms.make_rooms(OUTLINES, [16.0, 15.6], WALL_ROOM, [(0, 1, 0.9)])
    lay = jb.prepare_layout(TWO_ROOMS, 2.7, [0.1] * 12, 0.3, 0.2, fs=FS, air_absorption=False,
                            rooms=rooms)
    arr = jb.as_arrays(lay)
    volume, a_eq, s_open = jax_rooms.room_params(arr.rooms, arr.walls, arr.height,
                                                 arr.wall_alpha, arr.floor_alpha,
                                                 arr.ceil_alpha, arr.air, model="eyring")
    seg = np.linalg.norm(np.roll(TWO_ROOMS, -1, 0) - TWO_ROOMS, axis=1)
    for r, area in enumerate((16.0, 15.6)):
        walls = seg[np.asarray(WALL_ROOM) == r].sum() * 2.7
        surf = walls + 2 * area
        alpha = (0.1 * walls + (0.3 + 0.2) * area) / surf
        np.testing.assert_allclose(float(a_eq[r, 0]), -surf * np.log(1 - alpha), rtol=1e-9)
        np.testing.assert_allclose(float(volume[r]), area * 2.7, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(s_open), [[0, 0.9 * 2.7], [0.9 * 2.7, 0]])
    # room lookup
    assert int(jax_rooms.room_of(jnp.asarray([1.0, 1.0]), arr.rooms)) == 0
    assert int(jax_rooms.room_of(jnp.asarray([6.0, 3.0]), arr.rooms)) == 1
    assert int(jax_rooms.room_of(jnp.asarray([9.0, 3.0]), arr.rooms)) == -1


def test_coupled_tail_level_and_double_slope_for_source_behind_door():
    """Array in room 0: the rendered late energy (100-300 ms) of a source in room 1
    (occluded) follows G_01(t), of a source in room 0 G_00(t), within 1.5 dB each."""
    rooms = jax_rooms.make_rooms(OUTLINES, [16.0, 15.6], WALL_ROOM, [(0, 1, 0.9)])
    settings = {"ism_order": 1, "ray_tracing": True, "air_absorption": False,
                "rir_max_len_s": 0.5, "jax_decay": "fitzroy"}
    mic = np.array([[1.0, 3.0, 1.4], [1.05, 3.0, 1.4]])
    srcs = np.array([[6.5, 3.2, 1.5], [2.5, 1.5, 1.5]])
    out = jb.render(TWO_ROOMS, 2.7, [0.1] * 12, 0.3, 0.2, mic, srcs, fs=FS, settings=settings,
                    rooms=rooms, highpass=False)
    lay = jb.as_arrays(jb.prepare_layout(TWO_ROOMS, 2.7, [0.1] * 12, 0.3, 0.2, fs=FS,
                                         air_absorption=False, rooms=rooms))
    rp = jax_rooms.room_params(lay.rooms, lay.walls, lay.height, lay.wall_alpha,
                               lay.floor_alpha, lay.ceil_alpha, lay.air)
    volume, a_eq, s_open = (np.asarray(x) for x in rp)
    a, b = int(0.1 * FS) + 40, int(0.3 * FS) + 40
    t = (np.arange(a, b) - 40) / FS
    g = _ode_reference(volume, a_eq[:, 0], s_open, 1, t)[:, 0]
    expected = 4 * np.pi * C / FS * g.sum()  # the tail's energy per sample (direct = 1/d)
    got = float(np.sum(out[0, :, a:b] ** 2, axis=-1).mean())
    assert abs(10 * np.log10(got / expected)) < 1.5, (got, expected)
    same = float(np.sum(out[1, :, a:b] ** 2, axis=-1).mean())
    g_same = _ode_reference(volume, a_eq[:, 0], s_open, 0, t)[:, 0]
    assert g_same.sum() > 1.5 * g.sum()  # the door attenuates
    assert abs(10 * np.log10(same / (4 * np.pi * C / FS * g_same.sum()))) < 1.5
    # single volume (no rooms): exp(-delta t) / V of the whole plan, above the coupled level
    single = jb.render(TWO_ROOMS, 2.7, [0.1] * 12, 0.3, 0.2, mic, srcs[:1], fs=FS,
                       settings=settings, highpass=False)
    vol, _, delta = jb.room_stats(lay, jb.make_config(fs=FS, order=1, n_walls=12, n_bands=1,
                                                       n_taps=64, tail=True, decay="fitzroy"))
    g_one = np.exp(-float(delta[0]) * t) / float(vol)
    e_single = float(np.sum(single[0, :, a:b] ** 2, axis=-1).mean())
    assert abs(10 * np.log10(e_single / (4 * np.pi * C / FS * g_one.sum()))) < 1.5
    assert g_one.sum() > 1.2 * g.sum()


def test_make_rooms_rejects_bad_input():
    with pytest.raises(ValueError, match="wall_room"):
        jax_rooms.make_rooms(OUTLINES, [16.0, 15.6], [0, 5], [])
    with pytest.raises(ValueError, match="doors"):
        jax_rooms.make_rooms(OUTLINES, [16.0, 15.6], WALL_ROOM, [(0, 0, 1.0)])
    with pytest.raises(ValueError, match="areas"):
        jax_rooms.make_rooms(OUTLINES, [16.0], WALL_ROOM, [])


def test_directional_coupled_one_room_equals_single_volume_directional():
    """A plan of one room: the direction-resolved coupled response is
    ``jax_decay.directional_density`` (same directions) to float32 round-off, below Fitzroy's
    single exponential at 50-150 ms, and the rendered 'directional' tail with rooms carries
    ``4 pi c / fs`` times it per sample (within 1 dB per 50 ms window, flat materials)."""
    from jaxssl.acoustics import jax_decay

    box = np.array([[0, 0], [6, 0], [6, 5], [0, 5]], float)
    rooms = jax_rooms.make_rooms([box], [30.0], [0, 0, 0, 0], [])
    mats = ([0.05] * 4, 0.3, 0.6)  # reflective walls, absorbing ceiling
    lay = jb.as_arrays(jb.prepare_layout(box, 2.7, *mats, fs=FS, air_absorption=False,
                                         rooms=rooms))
    lr = (lay.rooms, lay.walls, lay.height, lay.wall_alpha, lay.floor_alpha, lay.ceil_alpha,
          lay.air)
    n = int(0.3 * FS)
    t = (jnp.arange(n) - 40) / FS
    got = np.asarray(jax_rooms.directional_response(*jax_rooms.directional_modes(*lr), 0, t))
    _, _, areas, alphas = jax_rooms.room_groups(*lr[:-1])
    ref = np.asarray(jax_decay.directional_density(t, 81.0, None, areas[0], alphas[0],
                                                   lay.air, C, n_dir=128))
    np.testing.assert_allclose(got[41:, :, 0], ref[41:], rtol=2e-5)
    fitz = np.asarray(jax_rooms.coupled_response(*jax_rooms.coupled_modes(
        *jax_rooms.room_params(*lr, c=C), C), 0, 0, t))
    mid = (np.asarray(t) > 0.05) & (np.asarray(t) < 0.15)
    assert np.all(fitz[mid, 0] > 1.5 * got[mid, 0, 0])
    settings = {"ism_order": 1, "ray_tracing": True, "air_absorption": False,
                "rir_max_len_s": 0.3, "jax_decay": "directional"}
    mic = np.array([[1.0, 3.0, 1.4], [1.05, 3.0, 1.4], [1.0, 3.05, 1.4]])
    out = jb.render(box, 2.7, *mats, mic, np.array([[4.5, 1.2, 1.5]]), fs=FS,
                    settings=settings, rooms=rooms, highpass=False)[0]
    w = int(0.05 * FS)
    for a in range(int(0.05 * FS) + 40, n - w, w):
        expected = 4 * np.pi * C / FS * got[a : a + w, 0, 0].sum()
        e = float(np.sum(out[:, a : a + w] ** 2, axis=-1).mean())
        assert abs(10 * np.log10(e / expected)) < 1.0, (a, e, expected)


def test_directional_modes_equal_scipy_expm_per_direction(x64):
    """Two rooms through a door, 7 bands, 8 directions: the direction-averaged response
    equals the mean over directions of SciPy ``expm`` of each direction's coupled ODE with
    ``A_i(u) = 4 V_i r_i(u) / c`` (1e-9 relative)."""
    from jaxssl.acoustics import jax_decay

    rooms = jax_rooms.make_rooms(OUTLINES, [16.0, 15.6], WALL_ROOM, [(0, 1, 0.9)])
    lay = jb.as_arrays(jb.prepare_layout(TWO_ROOMS, 2.7, ["plasterboard"] * 12,
                                         "carpet_tufted_9.5mm", "ceiling_fissured_tile",
                                         fs=16000, rooms=rooms))
    lr = (lay.rooms, lay.walls, lay.height, lay.wall_alpha, lay.floor_alpha, lay.ceil_alpha,
          lay.air)
    t = np.array([0.01, 0.05, 0.1, 0.3])
    got = np.asarray(jax_rooms.directional_response(
        *jax_rooms.directional_modes(*lr, c=C, n_dir=8), 0, jnp.asarray(t)))  # [T, B, S]
    vol, _, areas, alphas = (np.asarray(x) for x in jax_rooms.room_groups(*lr[:-1]))
    s_open = np.asarray(rooms.door_width) * 2.7
    for b in (0, 3, 6):
        ref = np.zeros((len(t), 2))
        for d in range(8):
            r = np.array([float(jax_decay.directional_rates(vol[i], areas[i], alphas[i],
                                                             lay.air, C, 8)[d, b])
                          for i in range(2)])
            for src in (0, 1):
                ref[:, src] += _ode_reference(vol, 4 * vol * r / C, s_open, src, t)[:, 0] / 8
        np.testing.assert_allclose(got[:, b, :], ref, rtol=1e-9)
