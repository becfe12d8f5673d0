"""The 2.5-D tail (``decay='2.5d'``): exact floor/ceiling images x in-plane coupled rooms.

References: a plain NumPy image-source sum of a box (Allen & Berkley), SciPy ``expm`` of
the in-plane coupled-room ODE, pyroomacoustics' own tail-sequence functions.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from jaxssl.acoustics import jax_backend as jb
from jaxssl.acoustics import jax_decay, jax_ism, jax_rooms, jax_synth
from tests.conftest import TWO_ROOMS

C = 343.0
FS = 16000
BOX = np.array([[0, 0], [6, 0], [6, 5], [0, 5]], float)
L = (6.0, 5.0, 2.7)
# two 4 x 4 m rooms joined by a 0.9 m door in a 0.2 m wall (as tests/acoustics_jax/test_rooms)
WALL_ROOM = [0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0]
OUTLINES = [np.array([[0, 0], [4.1, 0], [4.1, 4], [0, 4]], float),
            np.array([[4.1, 0], [8, 0], [8, 4], [4.1, 4]], float)]


def _box_image_energy(alpha_w, alpha_f, alpha_c, src, mic, n_taps, fs, min_order=0):
    """Energy per sample ``[n_taps, B]`` of all box image sources (``1 / d^2`` each, order
    ``>= min_order``), binned at ``d / c`` (NumPy; the specular truth of the box)."""
    dmax = n_taps / fs * C

    def axis(length, s, m):
        n = int(dmax / (2 * length)) + 2
        pos, lo, hi = [], [], []
        for i in range(-n, n + 1):
            pos += [2 * i * length + s - m, 2 * i * length - s - m]
            lo += [abs(i), abs(i) + 1 if i <= 0 else i - 1]
            hi += [abs(i), abs(i)]
        return np.array(pos), np.array(lo), np.array(hi)

    (x, xl, xh), (y, yl, yh), (z, zl, zh) = (axis(L[i], src[i], mic[i]) for i in range(3))
    d = np.sqrt(x[:, None, None] ** 2 + y[None, :, None] ** 2 + z[None, None, :] ** 2)
    n_w = (xl + xh)[:, None, None] + (yl + yh)[None, :, None] + 0 * z[None, None, :]
    n_f = zl[None, None, :] + 0 * d
    n_c = zh[None, None, :] + 0 * d
    sel = (d < dmax) & (n_w + n_f + n_c >= min_order)
    d, n_w, n_f, n_c = d[sel], n_w[sel], n_f[sel], n_c[sel]
    e = ((1 - alpha_w)[None] ** n_w[:, None] * (1 - alpha_f)[None] ** n_f[:, None]
         * (1 - alpha_c)[None] ** n_c[:, None] / d[:, None] ** 2)
    out = np.zeros((n_taps, len(alpha_w)))
    np.add.at(out, np.clip((d / C * fs).astype(int), 0, n_taps - 1), e)
    return out


def _box_groups(alpha_w, alpha_f, alpha_c):
    areas = jnp.asarray([2 * L[1] * L[2], 2 * L[0] * L[2], 2 * L[0] * L[1]])
    alphas = jnp.asarray(np.stack([alpha_w, alpha_w, (alpha_f + alpha_c) / 2]))
    return areas, alphas


def _layered_box(alpha_w, alpha_f, alpha_c, src, mic, t, **kw):
    v, a = L[0] * L[1] * L[2], L[0] * L[1]
    areas, alphas = _box_groups(alpha_w, alpha_f, alpha_c)
    rho = jnp.arange(int(t[-1] * 1000) + 3) * (C / 1000)
    g = jax_decay.direction_average(rho, jax_decay.plane_rates(v, areas, alphas)) / a
    return np.asarray(jax_decay.layered_density(
        jnp.asarray(t), src[2], mic[2], L[2], g, C / 1000, jnp.asarray(alpha_f),
        jnp.asarray(alpha_c), jnp.zeros(len(alpha_w)), C, 60, **kw))


def _bands(name):
    from jaxssl.acoustics.pyroom import to_pra_material
    from jaxssl.scene.spec import Material

    pm = to_pra_material(Material(name=name))
    cent = jax_synth.octave_centers(FS)
    ab = pm.energy_absorption
    return jax_synth.band_values(ab["coeffs"], ab.get("center_freqs", cent), cent)


def test_layered_density_equals_box_image_sources_carpet_and_tile(x64):
    """6 x 5 x 2.7 m box, walls alpha 0.05, carpet floor, fissured-tile ceiling, 7 bands:
    ``4 pi c / fs`` x the 2.5-D density is within 0.25 dB of the exact image-source energy
    in every 30-130 ms window from 50 to 390 ms and every band (measured <= 0.15 dB);
    the direction-averaged 'directional' density is 1.5-6 dB low at 4-8 kHz there."""
    n = int(0.4 * FS)
    t = np.arange(n) / FS
    src, mic = (4.1, 3.3, 1.4), (2.0, 2.2, 1.6)
    aw, af, ac = np.full(7, 0.05), _bands("carpet_tufted_9.5mm"), _bands("ceiling_fissured_tile")
    truth = _box_image_energy(aw, af, ac, src, mic, n, FS)
    new = 4 * np.pi * C / FS * _layered_box(aw, af, ac, src, mic, t)
    areas, alphas = _box_groups(aw, af, ac)
    old = 4 * np.pi * C / FS * np.asarray(jax_decay.directional_density(
        jnp.asarray(t), L[0] * L[1] * L[2], None, areas, alphas, jnp.zeros(7), C, 512))
    for a, b in ((0.05, 0.08), (0.08, 0.12), (0.12, 0.25), (0.25, 0.39)):
        sl = slice(int(a * FS), int(b * FS))
        err = 10 * np.log10(new[sl].sum(0) / truth[sl].sum(0))
        assert np.all(np.abs(err) < 0.25), (a, err)
        err_old = 10 * np.log10(old[sl].sum(0) / truth[sl].sum(0))
        assert np.all(err_old[5:] < -1.5), (a, err_old)


def test_layered_density_limits(x64):
    """Nothing absorbs: the image sum is ``1 / V`` (0.5 % at 0.1-0.3 s); ``order`` only
    removes paths with at most ``order`` reflections: the weighted density is below the
    full one, under 1 % of it for paths shorter than 2 m, and equal to it late (0.1 %); every floor/ceiling image of ``jax_ism.vertical_images``
    appears once in :func:`jax_decay.vertical_stack` with the same counts."""
    n = int(0.3 * FS)
    t = np.arange(n) / FS
    src, mic = (4.1, 3.3, 1.4), (2.0, 2.2, 1.6)
    zero = np.zeros(2)
    d = _layered_box(zero, zero, zero, src, mic, t)
    late = t > 0.1
    np.testing.assert_allclose(d[late].mean(0) * L[0] * L[1] * L[2], 1.0, rtol=5e-3)
    aw, af, ac = np.full(2, 0.1), np.array([0.2, 0.5]), np.array([0.3, 0.7])
    full = _layered_box(aw, af, ac, src, mic, t)
    w3 = _layered_box(aw, af, ac, src, mic, t, order=3, nu_plane=2 * 11.0 / (np.pi * 30.0))
    assert np.all(w3 <= full * (1 + 1e-12))
    near = (t * C > 0.3) & (t * C < 2.0)  # two metres: hardly any path has 4 reflections
    assert np.all(w3[near] < 0.01 * full[near])
    np.testing.assert_allclose(w3[t > 0.25], full[t > 0.25], rtol=1e-3)
    k, sign, n_f, n_c = jax_decay.vertical_stack(5)
    z, nf, nc = (np.asarray(x) for x in jax_ism.vertical_images(1.4, 2.7, 5))
    mine = sorted(zip(np.round(2 * 2.7 * k + sign * 1.4, 9), n_f, n_c, strict=True))
    theirs = sorted(zip(np.round(z, 9), nf, nc, strict=True))
    assert mine == [tuple(x) for x in theirs]


def test_plane_modes_one_room_and_scipy_expm(x64):
    """One room: the in-plane coupled response is ``<exp(-rho b(phi))>_phi / A`` (round-off);
    two rooms through a 0.9 m door: the phi-average equals SciPy ``expm`` of
    ``A dE/drho = -(A b(phi) + w / pi) E + (w / pi) E_other`` per direction (1e-9)."""
    rooms1 = jax_rooms.make_rooms([BOX], [30.0], [0, 0, 0, 0], [])
    lay = jb.as_arrays(jb.prepare_layout(BOX, 2.7, ["plasterboard"] * 4, "carpet_tufted_9.5mm",
                                         "ceiling_fissured_tile", fs=FS, rooms=rooms1))
    rho = jnp.linspace(0.0, 120.0, 61)
    got = np.asarray(jax_rooms.directional_response(
        *jax_rooms.plane_modes(lay.rooms, lay.walls, lay.height, lay.wall_alpha), 0, rho))
    vol, _, areas, alphas = jax_rooms.room_groups(lay.rooms, lay.walls, lay.height,
                                                  lay.wall_alpha, lay.floor_alpha,
                                                  lay.ceil_alpha)
    ref = np.asarray(jax_decay.direction_average(
        rho, jax_decay.plane_rates(vol[0], areas[0], alphas[0]))) / 30.0
    np.testing.assert_allclose(got[:, :, 0], ref, rtol=1e-12)

    rooms = jax_rooms.make_rooms(OUTLINES, [16.0, 15.6], WALL_ROOM, [(0, 1, 0.9)])
    lay = jb.as_arrays(jb.prepare_layout(TWO_ROOMS, 2.7, ["plasterboard"] * 12, 0.3, 0.2,
                                         fs=FS, rooms=rooms))
    got = np.asarray(jax_rooms.directional_response(
        *jax_rooms.plane_modes(lay.rooms, lay.walls, lay.height, lay.wall_alpha, n_phi=8),
        1, rho))  # receiver room 1: [T, B, S]
    vol, _, areas, alphas = jax_rooms.room_groups(lay.rooms, lay.walls, lay.height,
                                                  lay.wall_alpha, lay.floor_alpha,
                                                  lay.ceil_alpha)
    b = np.stack([np.asarray(jax_decay.plane_rates(vol[i], areas[i], alphas[i], 8))
                  for i in range(2)])  # [R, P, B]
    area, w = np.array([16.0, 15.6]), 0.9 / np.pi
    for band in (0, 4):
        ref = np.zeros((len(rho), 2))
        for p in range(8):
            k = np.diag(area * b[:, p, band] + w) - w * (1 - np.eye(2))
            m = -k / area[:, None]
            for src in (0, 1):
                e0 = np.eye(2)[src] / area[src]
                ref[:, src] += np.stack([scipy.linalg.expm(m * r) @ e0
                                         for r in np.asarray(rho)])[:, 1] / 8
        np.testing.assert_allclose(got[:, band, :], ref, rtol=1e-9, atol=1e-15)


def test_pra_sequence_gain_matches_pyroomacoustics_tail_sequence():
    """pyroomacoustics' own ``poisson_sequence`` + ``directional_sequence`` with a flat unit
    histogram carry ``pra_sequence_gain`` times the histogram energy once the pulse rate
    saturates (16 and 48 kHz, 0.1-0.4 s, 20 draws: within 0.15 dB; +1.29 / +0.44 dB)."""
    import pyroomacoustics as pra
    from pyroomacoustics.simulation.rt import directional_sequence, poisson_sequence

    pra.random.seed(3)
    for fs, expected_db in ((16000, 1.29), (48000, 0.44)):
        e = []
        for _ in range(20):
            t0, times = poisson_sequence(81.0, 0.4, C, t0=0.005)
            seq = directional_sequence(t0, times, np.ones((1, 1)), np.ones((1, 110)), 0.004,
                                       fs)
            e.append(np.sum(seq[int(0.1 * fs) : int(0.4 * fs)] ** 2) / 75.0)  # per 4 ms bin
        gain = float(jax_decay.pra_sequence_gain(jnp.asarray([0.3]), 81.0, fs, C)[0])
        assert abs(10 * np.log10(gain) - expected_db) < 0.01
        assert abs(10 * np.log10(np.mean(e) / gain)) < 0.15, (fs, np.mean(e), gain)
    assert float(jax_decay.pra_sequence_gain(jnp.asarray([0.0]), 81.0, FS, C)[0]) == \
        pytest.approx(1.0, abs=1e-5)


def test_rendered_layered_tail_level_one_room_coupled_equals_single_volume():
    """'2.5d' through ``render``: a one-room plan gives the same RIRs with and without
    ``rooms`` (float32 round-off), the tail per 50 ms window carries ``4 pi c / fs`` x
    the density x pyroomacoustics' sequence gain (1 dB), ``pra_level=False`` is that gain
    lower, the existing modes ignore ``pra_level`` (bit-identical), and a ceiling below
    ``LAYERED_MIN_HEIGHT`` is refused."""
    rooms = jax_rooms.make_rooms([BOX], [30.0], [0, 0, 0, 0], [])
    mats = ([0.05] * 4, 0.3, 0.6)
    st = {"ism_order": 1, "ray_tracing": True, "air_absorption": False, "rir_max_len_s": 0.3}
    mic = np.array([[1.0, 3.0, 1.4], [1.05, 3.0, 1.4], [1.0, 3.05, 1.4]])
    src = np.array([[4.5, 1.2, 1.5]])
    kw = dict(fs=FS, settings=st, highpass=False, decay="2.5d")
    single = jb.render(BOX, 2.7, *mats, mic, src, **kw)
    coupled = jb.render(BOX, 2.7, *mats, mic, src, rooms=rooms, **kw)
    np.testing.assert_allclose(coupled, single, atol=1e-5 * np.abs(single).max())
    phys = jb.render(BOX, 2.7, *mats, mic, src, pra_level=False, **kw)
    n = int(0.3 * FS)
    t = (np.arange(n) - 40) / FS
    dens = _layered_box(np.full(1, 0.05), np.full(1, 0.3), np.full(1, 0.6), src[0],
                        (1.0, 3.0, 1.4), np.clip(t, 0, None), order=1,
                        nu_plane=22.0 / (np.pi * 30.0))[:, 0] * (t > 0)
    gain = np.asarray(jax_decay.pra_sequence_gain(jnp.asarray(t), 81.0, FS, C))
    w = int(0.05 * FS)
    for a in range(int(0.05 * FS) + 40, n - w, w):
        expected = 4 * np.pi * C / FS * dens[a : a + w].sum()
        e_phys = float(np.sum(phys[0, :, a : a + w] ** 2, axis=-1).mean())
        e_pra = float(np.sum(single[0, :, a : a + w] ** 2, axis=-1).mean())
        assert abs(10 * np.log10(e_phys / expected)) < 1.0, (a, e_phys, expected)
        np.testing.assert_allclose(e_pra / e_phys, gain[a : a + w].mean(), rtol=0.02)
    for decay in ("directional", "fitzroy"):
        a_, b_ = (jb.render(BOX, 2.7, *mats, mic, src, fs=FS, settings=st, decay=decay,
                            pra_level=p) for p in (True, False))
        np.testing.assert_array_equal(a_, b_)
    with pytest.raises(ValueError, match="height"):
        jb.render(BOX, 1.8, *mats, np.array([[1.0, 3.0, 1.0]]), np.array([[4.5, 1.2, 1.0]]),
                  **kw)


def test_layered_decay_in_cache_keys_and_settings():
    """'2.5d' is a decay of its own: accepted by ``tail_decay`` / ``make_config``, a cache
    key of its own (dict settings; ``AcousticsSpec`` accepts it once ``JAX_DECAYS`` lists
    it), and the jax-3 keys of the other modes are unchanged."""
    from jaxssl.acoustics.backends import cache_settings as _settings_canon

    assert jb.LAYERED in jb.DECAYS and jb.DEFAULT_DECAY == "directional"
    assert jb.tail_decay({"jax_decay": "2.5d"}) == "2.5d"
    assert jb.make_config(fs=FS, n_walls=4, n_bands=1, n_taps=100, decay="2.5d").decay == "2.5d"
    base = {"ism_order": 3}
    a = _settings_canon(dict(base, jax_decay="2.5d"), "jax")
    b = _settings_canon(dict(base, jax_decay="directional"), "jax")
    assert a["jax_decay"] == "2.5d" and a != b
    assert b == _settings_canon(base, "jax")  # default key unchanged
    assert jb.VERSION == "jax-3"
    with pytest.raises(ValueError, match="settings.jax_decay"):
        _settings_canon(dict(base, jax_decay="2.5"), "jax")


def test_layered_gradients_finite(energy_gradients):
    """``jax.grad`` of the rendered '2.5d' RIR energy w.r.t. the absorption (walls, floor,
    ceiling) and the source position is finite (the setting of test_render's gradient
    test, with the full-length reference tail synthesis ``tail_frame=0``; the overlap-add
    synthesis is covered by test_render's coupled-rooms gradient test); more absorption,
    less energy."""
    lay = jb.as_arrays(jb.prepare_layout(TWO_ROOMS, 2.7, [0.25] * 12, 0.25, 0.25, fs=8000,
                                         air_absorption=False))
    cfg = jb.make_config(fs=8000, order=1, n_walls=12, n_bands=1, n_taps=512, caps=64,
                         decay="2.5d", highpass=False, tail_frame=0)
    mic = jnp.asarray([[1.2, 3.0, 1.3], [1.25, 3.0, 1.3]])
    key = jax.random.PRNGKey(1)

    g_a, g_s = energy_gradients(lay, mic, [2.0, 1.5, 1.6], key, cfg)
    assert np.isfinite(float(g_a)) and float(g_a) < 0
    assert np.all(np.isfinite(np.asarray(g_s))) and np.any(np.asarray(g_s) != 0)
