"""JAX backend: render API, vmap/jit invariance, gradients, T30 fit, diffraction, tail."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pyroomacoustics.experimental import measure_rt60

from jaxssl.acoustics import jax_backend as jb
from jaxssl.acoustics import jax_paths
from tests.conftest import TWO_ROOMS

FS = 8000
BOX = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], float)
MIC = np.array([[1.2, 3.0, 1.3], [1.25, 3.0, 1.3]])


def _layout(corners, alpha=0.2, n_walls=None):
    lay = jb.prepare_layout(corners, 2.7, [alpha] * len(corners), alpha, alpha, fs=FS,
                            air_absorption=False, n_walls=n_walls)
    arr = jax.tree_util.tree_map(jnp.asarray, lay)
    return arr._replace(walls=arr.walls._replace(mask=jnp.asarray(lay.walls.mask)))


def _cfg(n_walls, order=2, tail=False, n_taps=1024, diffraction=False, highpass=False,
         decay="fitzroy"):
    return jb.make_config(fs=FS, order=order, n_walls=n_walls, n_bands=1, n_taps=n_taps,
                          caps=64, tail=tail, highpass=highpass, diffraction=diffraction,
                          decay=decay)


def test_bad_inputs_raise_value_errors():
    mats = [0.2] * 4
    with pytest.raises(ValueError, match="wall_materials"):
        jb.render(BOX, 2.7, mats[:3], 0.2, 0.2, MIC, MIC, fs=FS)
    with pytest.raises(ValueError, match="src_xyz"):
        jb.render(BOX, 2.7, mats, 0.2, 0.2, MIC, [[6.0, 1.0, 1.0]], fs=FS)
    with pytest.raises(ValueError, match="mic_xyz"):
        jb.render(BOX, 2.7, mats, 0.2, 0.2, np.zeros((2, 2)), MIC, fs=FS)
    with pytest.raises(ValueError, match="ism_order"):
        jb.render(BOX, 2.7, mats, 0.2, 0.2, MIC, MIC, fs=FS, settings={"ism_order": -1})


def test_vmap_over_layouts_equals_single_layouts():
    """Box (4 walls, padded to 12) and two rooms (12 walls) stacked: vmap == one by one."""
    box = _layout(BOX, 0.2, n_walls=12)
    two = _layout(TWO_ROOMS, 0.3)
    cfg = _cfg(12, order=1, n_taps=512)
    src = jnp.asarray([[3.1, 1.3, 1.6], [2.2, 2.5, 1.1]])
    key = jax.random.PRNGKey(0)
    one = jax.jit(lambda lay: jb.render_layout(lay, jnp.asarray(MIC), src, key, cfg)[0])
    singles = [one(x) for x in (box, two)]
    stacked = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), box, two)
    batch = jax.jit(jax.vmap(lambda lay: jb.render_layout(lay, jnp.asarray(MIC), src, key,
                                                         cfg)[0]))(stacked)
    for i in range(2):
        peak = float(jnp.abs(singles[i]).max())
        np.testing.assert_allclose(np.asarray(batch[i]), np.asarray(singles[i]),
                                   atol=1e-5 * peak)
    # padding walls change nothing: the box padded to 12 walls equals the plain box
    plain = jax.jit(lambda lay: jb.render_layout(lay, jnp.asarray(MIC), src, key,
                                                 _cfg(4, order=1, n_taps=512))[0])(
        _layout(BOX, 0.2))
    np.testing.assert_allclose(np.asarray(singles[0]), np.asarray(plain),
                               atol=1e-5 * float(jnp.abs(plain).max()))


def test_gradients_finite_wrt_absorption_and_source_position(energy_gradients):
    lay = _layout(TWO_ROOMS, 0.25)
    cfg = _cfg(12, order=1, tail=True, n_taps=512)
    mic = jnp.asarray(MIC)
    key = jax.random.PRNGKey(1)

    g_a, g_s = energy_gradients(lay, mic, [2.0, 1.5, 1.6], key, cfg)
    assert np.isfinite(float(g_a)) and float(g_a) < 0  # more absorption, less energy
    assert np.all(np.isfinite(np.asarray(g_s))) and np.any(np.asarray(g_s) != 0)
    # source-position gradient agrees with a central finite difference (ISM part, exact
    # sinc: the table kernel's piecewise-linear ripple would dominate a finite difference)
    cfg_e = _cfg(12, order=1, tail=False, n_taps=512)._replace(exact_sinc=True)

    @jax.jit
    def e_ism(src):
        return jnp.sum(jb.render_layout(lay, mic, src[None], key, cfg_e)[0] ** 2)

    s0 = jnp.asarray([2.0, 1.5, 1.6])
    g = np.asarray(jax.jit(jax.grad(e_ism))(s0))
    h = 1e-3
    fd = [(float(e_ism(s0.at[i].add(h))) - float(e_ism(s0.at[i].add(-h)))) / (2 * h)
          for i in range(3)]
    np.testing.assert_allclose(g, fd, rtol=0.02, atol=1e-3 * np.abs(fd).max())


@pytest.mark.parametrize("decay", ["fitzroy", "directional", "2.5d"])
def test_gradients_finite_coupled_rooms_default_synthesis(decay):
    """The banks' setting: two coupled rooms (``rooms``), 7 octave bands with air absorption,
    16 kHz, high-pass, the default overlap-add tail synthesis (``tail_frame > 0``). The
    absorption gradient was NaN here before (the band-share quotient's derivative squared a
    ~1e-30 denominator, which underflows in float32); more absorption, less energy, and the
    derivative agrees with a central finite difference."""
    from jaxssl.acoustics import jax_rooms

    outlines = [np.array([[0, 0], [4.1, 0], [4.1, 4], [0, 4]], float),
                np.array([[4.1, 0], [8, 0], [8, 4], [4.1, 4]], float)]
    rooms = jax_rooms.make_rooms(outlines, [16.0, 15.6], [0, 0, 1, 1, 1, 1, 1, 1, 1, 0, 0, 0],
                                 [(0, 1, 0.9)])
    lay = jb.as_arrays(jb.prepare_layout(TWO_ROOMS, 2.7, [0.25] * 12, 0.25, 0.25, fs=16000,
                                         air_absorption=True, rooms=rooms))
    cfg = jb.make_config(fs=16000, order=1, n_walls=12, n_bands=lay.wall_alpha.shape[-1],
                         n_taps=1024, caps=64, decay=decay)
    assert cfg.tail_frame > 0 and cfg.highpass and lay.wall_alpha.shape[-1] == 7
    mic = jnp.asarray(MIC)
    key = jax.random.PRNGKey(1)

    @jax.jit
    def energy(scale, src):
        lay2 = lay._replace(wall_alpha=lay.wall_alpha * scale, floor_alpha=lay.floor_alpha * scale,
                            ceil_alpha=lay.ceil_alpha * scale)
        return jnp.sum(jb.render_layout(lay2, mic, src[None], key, cfg)[0] ** 2)

    src = jnp.asarray([2.0, 1.5, 1.6])
    g_a, g_s = jax.jit(jax.grad(energy, argnums=(0, 1)))(jnp.asarray(1.0), src)
    assert np.isfinite(float(g_a)) and float(g_a) < 0
    assert np.all(np.isfinite(np.asarray(g_s)))
    h = 0.02
    fd = (float(energy(jnp.asarray(1.0 + h), src)) - float(energy(jnp.asarray(1.0 - h), src))) / (2 * h)
    np.testing.assert_allclose(float(g_a), fd, rtol=0.05)


def test_ola_envelope_gradient_is_the_quotient_rule_and_finite_at_zero():
    """``ola_envelope``'s custom band-share derivative equals the plain quotient rule where
    that is well conditioned, and stays finite on an envelope that is 0 before its onset."""
    from jaxssl.acoustics import jax_synth

    rng = np.random.default_rng(0)
    env = jnp.asarray(rng.uniform(0.1, 1.0, (256, 7)), jnp.float32)
    w = jnp.asarray(rng.standard_normal((9, 33)), jnp.float32)

    def loss(e, share):
        gain, spec = jax_synth.ola_envelope(e, 16000.0, 64, 0)
        return jnp.sum(gain) + jnp.sum(spec * w) if share else jnp.sum(spec * w)

    def plain(e):  # the same spectra by the textbook quotient (no 1e-30 guards)
        e2 = e**2
        centres = np.minimum(np.arange(9) * 32, 255)
        ratio = e2[centres] / jnp.mean(e2, axis=-1)[centres, None]
        g2 = jax_synth.antoni_windows(16000.0, 64, 7) ** 2
        spec = jnp.sqrt(ratio @ jnp.asarray(g2, e.dtype))
        return jnp.sum(spec.at[:, 0].set(0.0).at[:, -1].set(0.0) * w)

    np.testing.assert_allclose(np.asarray(jax.grad(lambda e: loss(e, False))(env)),
                               np.asarray(jax.grad(plain)(env)), rtol=1e-4, atol=1e-6)
    late = env.at[:40].set(0.0)  # silent before the onset
    g = np.asarray(jax.grad(lambda e: loss(e, True))(late))
    assert np.all(np.isfinite(g))


def test_tail_noise_independent_of_batch_composition():
    """A source's hybrid RIR is the same alone or rendered with other sources."""
    lay = _layout(BOX, 0.2)
    cfg = _cfg(4, order=1, tail=True, n_taps=512)
    key = jax.random.PRNGKey(5)
    src = jnp.asarray([[3.6, 1.1, 1.7], [2.2, 2.5, 1.1]])
    both = jb.render_layout(lay, jnp.asarray(MIC), src, key, cfg)[0]
    alone = jb.render_layout(lay, jnp.asarray(MIC), src[1:], key, cfg)[0]
    np.testing.assert_allclose(np.asarray(both[1]), np.asarray(alone[0]), atol=1e-6)
    assert not np.allclose(np.asarray(both[0]), np.asarray(both[1]))


def test_t30_matches_pyroomacoustics_measure_rt60():
    rng = np.random.default_rng(0)
    t = np.arange(4000) / FS
    h = rng.standard_normal(4000) * np.exp(-6.9 * t / 0.35)
    ref = measure_rt60(h, fs=FS, decay_db=30)
    np.testing.assert_allclose(float(jb.t30(jnp.asarray(h), FS)), ref, rtol=0.03)


def test_fit_absorption_to_target_t30_by_gradient_descent():
    """Adam on one absorption coefficient (walls, floor, ceiling): T30 0.58 s -> 0.30 s +- 3 %."""
    import optax

    lay = _layout(BOX, 0.1)
    cfg = _cfg(4, order=1, tail=True, n_taps=2400)
    mic, src, key = jnp.asarray(MIC[:1]), jnp.asarray([[3.6, 1.1, 1.7]]), jax.random.PRNGKey(2)
    target = 0.30

    @jax.jit
    def t30_of(raw):
        alpha = jax.nn.sigmoid(raw)
        lay2 = lay._replace(wall_alpha=jnp.broadcast_to(alpha, lay.wall_alpha.shape),
                            floor_alpha=alpha[None], ceil_alpha=alpha[None])
        return jb.t30(jb.render_layout(lay2, mic, src, key, cfg)[0][0, 0], FS)

    def loss(raw):
        return (jnp.log(t30_of(raw)) - np.log(target)) ** 2

    step = jax.jit(jax.value_and_grad(loss))
    opt = optax.adam(optax.exponential_decay(0.1, 80, 0.1))
    raw = jnp.asarray(-2.0)  # alpha = 0.12
    state = opt.init(raw)
    t_start = float(t30_of(raw))
    for _ in range(80):
        _, g = step(raw)
        upd, state = opt.update(g, state)
        raw = optax.apply_updates(raw, upd)
    t_end = float(t30_of(raw))
    assert abs(t_start - target) / target > 0.3  # it had to move
    assert abs(t_end - target) / target < 0.03, (t_start, t_end, float(jax.nn.sigmoid(raw)))


def test_occluded_source_first_arrival_via_door_jamb_with_diffraction():
    """Source behind the wall: first arrival at the around-the-jamb path delay (NumPy reference)."""
    mic = np.array([[2.0, 3.2, 1.4]])
    src = np.array([[6.0, 3.5, 1.4]])
    # the shortest path bends at the jambs (4, 1.9) and (4.2, 1.9)
    j1, j2 = np.array([4.0, 1.9]), np.array([4.2, 1.9])
    length = (np.linalg.norm(mic[0, :2] - j1) + 0.2 + np.linalg.norm(j2 - src[0, :2]))
    lay = _layout(TWO_ROOMS, 0.3)
    d = jax_paths.corner_distances(lay.walls)
    l2, direct, last = jax_paths.geodesic(jnp.asarray(src[0, :2]), jnp.asarray(mic[0, :2]),
                                          lay.walls, d)
    assert not bool(direct)
    np.testing.assert_allclose(float(l2), length, atol=1e-3)
    np.testing.assert_allclose(np.asarray(last), j1, atol=1e-3)  # arrives from the door jamb
    settings = {"ism_order": 1, "ray_tracing": False, "air_absorption": False,
                "rir_max_len_s": 0.1}
    off = jb.render(TWO_ROOMS, 2.7, [0.3] * 12, 0.3, 0.3, mic, src, fs=FS, settings=settings,
                    highpass=False)
    on = jb.render(TWO_ROOMS, 2.7, [0.3] * 12, 0.3, 0.3, mic, src, fs=FS, settings=settings,
                   highpass=False, diffraction=True)
    peak = np.abs(on[0, 0]).max()
    first = int(np.argmax(np.abs(on[0, 0]) > 0.5 * np.abs(on[0, 0, : int(length / 343 * FS)
                                                               + 45]).max()))
    assert abs(first - (length / 343.0 * FS + 40)) <= 1.5
    assert np.abs(off[0, 0, : first + 3]).max() < 1e-6 * peak  # no through-wall sound
    # Maekawa: detour ~ 1 m at 1 kHz -> N ~ 6, attenuation ~ 20 dB below 1 / L
    amp = np.abs(on[0, 0, first - 2 : first + 3]).max() * length
    assert 0.03 < amp < 0.2


def test_tail_decay_follows_fitzroy_and_joins_early_part():
    """Box with tail: T30 of the rendered RIR ~ the model's T60 (10 %); energy in 15-45 ms
    within 1.5 dB of an order-6 image-source response (both high-passed: the all-positive
    image pulses carry a large DC part that the 10 Hz high-pass removes)."""
    lay = _layout(BOX, 0.2)
    mic, src, key = jnp.asarray(MIC[:1]), jnp.asarray([[3.6, 1.1, 1.7]]), jax.random.PRNGKey(4)
    hyb = jb.render_layout(lay, mic, src, key, _cfg(4, order=2, tail=True, n_taps=4000,
                                                    highpass=True))[0][0, 0]
    vol, surf, delta = jb.room_stats(lay, _cfg(4, order=2, tail=True))
    t60 = 6 * np.log(10) / float(delta[0])
    np.testing.assert_allclose(float(jb.t30(hyb, FS)), t60, rtol=0.10)
    deep = jb.render_layout(lay, mic, src, key, _cfg(4, order=6, tail=False, n_taps=800,
                                                     highpass=True))[0]
    a, b = int(0.015 * FS) + 40, int(0.045 * FS) + 40
    e_deep = float(jnp.sum(deep[0, 0, a:b] ** 2))
    e_hyb = float(jnp.sum(hyb[a:b] ** 2))
    assert abs(10 * np.log10(e_hyb / e_deep)) < 1.5, (e_hyb, e_deep)


def test_directional_tail_level_matches_deep_image_sources_absorbing_ceiling():
    """6 x 5 x 2.7 m box, reflective walls / floor, absorbing ceiling tiles, 16 kHz: tail
    energy per 25 ms window (25-200 ms) of ``decay='directional'`` within 2.5 dB of
    pyroomacoustics' order-40 image sources (specular truth of the box); Fitzroy's single
    exponential is 4-8 dB too loud there (measured), so it must be further off."""
    import pyroomacoustics as pra

    from jaxssl.acoustics.pyroom import to_pra_material

    fs = 16000
    box = np.array([[0, 0], [6, 0], [6, 5], [0, 5]], float)
    mic = np.array([[2.0, 2.0, 0.5], [2.09, 2.0, 0.5]])
    src = np.array([[4.5, 3.5, 1.6]])
    names = {"east": "plasterboard", "west": "plasterboard", "north": "plasterboard",
             "south": "plasterboard", "floor": "linoleum_on_concrete",
             "ceiling": "ceiling_fissured_tile"}
    room = pra.ShoeBox([6, 5, 2.7], fs=fs, materials={k: to_pra_material(m) for k, m in
                                                     names.items()},
                       max_order=40, air_absorption=True, ray_tracing=False)
    room.add_source(src[0])
    room.add_microphone_array(mic.T)
    room.compute_rir()
    w = int(0.025 * fs)
    n = 8 * w
    ref = np.stack([np.pad(h[0][:n], (0, max(0, n - len(h[0])))) for h in room.rir])
    st = {"ism_order": 3, "ray_tracing": True, "air_absorption": True, "rir_max_len_s": 0.3}

    def windows(h):
        return 10 * np.log10(np.sum(h[:, :n].reshape(2, 8, w) ** 2, axis=(0, 2))[1:])

    e_ref = windows(ref)
    errs = {}
    for decay in ("directional", "fitzroy"):
        h = jb.render(box, 2.7, ["plasterboard"] * 4, "linoleum_on_concrete",
                      "ceiling_fissured_tile", mic, src, fs=fs, settings=st, decay=decay)[0]
        errs[decay] = windows(h) - e_ref
    assert np.max(np.abs(errs["directional"])) < 2.5, errs  # measured +1.4..+2.1 dB
    assert np.mean(errs["fitzroy"]) > np.mean(np.abs(errs["directional"])) + 2.0, errs
