"""JAX image sources vs pyroomacoustics 0.10.1 (ShoeBox, and from_corners + extrude).

Comparisons are image-source only with pyroomacoustics' RIR high-pass off on
both sides (the high-pass is checked on its own against scipy in
test_synth.py). Energy errors are ``sum (h_jax - h_pra)^2 / sum h_pra^2``.
"""

import numpy as np
import pyroomacoustics as pra
import pytest

from jaxssl.acoustics import jax_backend as jb
from tests.conftest import TWO_ROOMS

FS = 8000

# L-shaped room (CCW), 6 walls.
L_SHAPE = np.array([[0, 0], [6, 0], [6, 3], [3, 3], [3, 6], [0, 6]], float)
# Two 4 m rooms side by side, a 0.2 m thick wall with a 0.9 m door gap, 12 walls.
HEIGHT = 2.7


@pytest.fixture(autouse=True)
def _no_hpf():
    old = pra.constants.get("rir_hpf_enable")
    pra.constants.set("rir_hpf_enable", False)
    yield
    pra.constants.set("rir_hpf_enable", old)


def _settings(order, length_s=0.064, air=False):
    return dict(ism_order=order, ray_tracing=False, air_absorption=air, rir_max_len_s=length_s)


def _pra_polygon(corners, materials, floor, ceiling, mics, srcs, order, air=False):
    room = pra.Room.from_corners(corners.T, fs=FS, max_order=order,
                                 materials=[pra.Material(*m) if isinstance(m, tuple)
                                            else pra.Material(m) for m in materials],
                                 air_absorption=air)
    room.extrude(HEIGHT, materials={"floor": pra.Material(floor), "ceiling": pra.Material(ceiling)})
    room.add_microphone_array(pra.MicrophoneArray(mics.T, FS))
    for s in srcs:
        room.add_source(s)
    room.image_source_model()
    return room


def _pra_visible(room, s):
    """Per mic, the set of visible (rounded position, order); guards the int-zeros bug."""
    src = room.sources[s]
    vis = np.asarray(room.visibility[s])
    if vis.dtype != bool:
        n_img = 0 if src.images is None or np.size(src.images) == 0 else src.images.shape[1]
        if vis.shape[1] != n_img or not vis.any():  # the 0.10.1 bug: int zeros, no image
            return [set() for _ in range(vis.shape[0])]
        vis = vis.astype(bool)
    out = []
    for m in range(vis.shape[0]):
        pos = np.round(src.images[:, vis[m]].T.astype(np.float64), 3)
        out.append({(*p, int(o)) for p, o in zip(pos.tolist(), src.orders[vis[m]], strict=True)})
    return out


def _jax_visible(corners, materials, floor, ceiling, mics, src, order):
    """Per mic, the set of visible (rounded position, order) of the JAX backend."""
    import jax
    import jax.numpy as jnp

    lay = jb.prepare_layout(corners, HEIGHT, materials, floor, ceiling, fs=FS,
                            air_absorption=False)
    arr = jax.tree_util.tree_map(jnp.asarray, lay)
    # with the per-source beam test (render's default path)
    src_caps = jb.suggest_src_caps(arr, jnp.asarray(src)[None], n_walls=lay.walls.a.shape[0],
                                   order=order)
    cfg = jb.make_config(fs=FS, order=order, n_walls=lay.walls.a.shape[0], n_bands=1,
                         n_taps=64, caps=256, tail=False, highpass=False, src_caps=src_caps)
    fn = jax.jit(jax.vmap(lambda m: jb.visible_images(arr, m, jnp.asarray(src), cfg)))
    pos, od, _, ok, overflow = fn(jnp.asarray(np.atleast_2d(mics)))
    assert not bool(np.any(overflow))
    out = []
    for m in range(ok.shape[0]):
        okm = np.asarray(ok[m])
        p = np.round(np.asarray(pos[m], np.float64)[okm], 3)
        out.append({(*q, int(o)) for q, o in zip(p.tolist(), np.asarray(od[m])[okm],
                                                 strict=True)})
    return out


def _energy_err(ref, est):
    n = max(ref.shape[-1], est.shape[-1])
    a = np.zeros(n)
    b = np.zeros(n)
    a[: ref.shape[-1]] = ref
    b[: est.shape[-1]] = est
    return float(np.sum((a - b) ** 2) / np.sum(a**2))


def _pra_rirs(room, n_src, n_mic):
    room.compute_rir()
    return [[np.asarray(room.rir[m][s]) for m in range(n_mic)] for s in range(n_src)]


def test_shoebox_equals_pyroomacoustics_shoebox_1e5():
    """Box room, order 3, flat materials: relative energy error <= 1e-5 (measured ~3e-10)."""
    size = [5.0, 4.0, 3.0]
    mics = np.array([[1.5, 1.2, 1.4], [1.63, 1.31, 1.4], [2.2, 3.1, 0.9]])
    srcs = np.array([[3.7, 2.9, 1.7], [0.8, 3.3, 2.1]])
    room = pra.ShoeBox(size, fs=FS, max_order=3, materials=pra.Material(0.2))
    room.add_microphone_array(pra.MicrophoneArray(mics.T, FS))
    for s in srcs:
        room.add_source(s)
    ref = _pra_rirs(room, 2, 3)
    corners = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], float)
    out = jb.render(corners, 3.0, [0.2] * 4, 0.2, 0.2, mics, srcs, fs=FS,
                    settings=_settings(3, length_s=0.5))
    errs = [_energy_err(ref[s][m], out[s, m]) for s in range(2) for m in range(3)]
    assert max(errs) <= 1e-5, f"shoebox energy errors {errs}"
    # pyroomacoustics' length policy: longest early response
    assert out.shape[-1] == max(len(r) for row in ref for r in row)


@pytest.mark.parametrize("plan", ["L", "two_rooms"])
def test_nonconvex_visible_image_sets_equal_pyroomacoustics(plan):
    """Order 1-3: per mic, the visible images (position, order) equal from_corners+extrude's."""
    if plan == "L":
        corners = L_SHAPE
        mics = np.array([[1.1, 4.7, 1.2], [1.2, 1.4, 1.5]])
        srcs = np.array([[5.1, 1.7, 1.6]])
    else:
        corners = TWO_ROOMS
        mics = np.array([[1.3, 2.1, 1.2], [3.1, 3.3, 1.5]])
        srcs = np.array([[6.1, 2.9, 1.6]])
    mats = [0.1 + 0.05 * (i % 4) for i in range(len(corners))]
    n_imgs = []
    for order in (1, 2, 3):
        room = _pra_polygon(corners, mats, 0.3, 0.2, mics, srcs, order)
        for s in range(len(srcs)):
            ref = _pra_visible(room, s)
            mine = _jax_visible(corners, mats, 0.3, 0.2, mics, srcs[s], order)
            for m in range(len(mics)):
                assert mine[m] == ref[m], (f"{plan} order {order} src {s} mic {m}: "
                                           f"{len(mine[m])} vs {len(ref[m])} images")
                n_imgs.append(len(mine[m]))
    assert max(n_imgs) > 10  # non-trivial sets


def test_occluded_source_has_no_image_and_silent_rir():
    """Order 0 behind the wall: no visible image (pyroomacoustics' int-zeros bug guarded)."""
    mics = np.array([[1.3, 3.5, 1.2]])
    srcs = np.array([[6.5, 3.5, 1.6]])
    room = _pra_polygon(TWO_ROOMS, [0.2] * 12, 0.2, 0.2, mics, srcs, 0)
    assert _pra_visible(room, 0) == [set()]
    assert _jax_visible(TWO_ROOMS, [0.2] * 12, 0.2, 0.2, mics, srcs[0], 0) == [set()]
    out = jb.render(TWO_ROOMS, HEIGHT, [0.2] * 12, 0.2, 0.2, mics, srcs, fs=FS,
                    settings=_settings(0))
    assert np.all(out == 0.0)


@pytest.mark.parametrize("plan", ["L", "two_rooms"])
def test_nonconvex_rirs_match_pyroomacoustics_1e4(plan):
    """Order 3, per-band materials + air absorption (7 octave bands -> 6 at 8 kHz): <= 1e-4."""
    corners = L_SHAPE if plan == "L" else TWO_ROOMS
    mics = np.array([[1.1, 2.7, 1.2], [1.17, 2.74, 1.2]])
    srcs = np.array([[2.1, 1.3, 1.6]]) if plan == "L" else np.array([[6.1, 2.9, 1.6]])
    band = {"coeffs": [0.05, 0.1, 0.2, 0.3, 0.4, 0.5], "center_freqs": [125, 250, 500, 1000,
                                                                          2000, 4000]}
    mats = [band if i % 2 else 0.15 for i in range(len(corners))]
    room = pra.Room.from_corners(corners.T, fs=FS, max_order=3,
                                 materials=[pra.Material(m) for m in mats], air_absorption=True)
    room.extrude(HEIGHT, materials={"floor": pra.Material("carpet_cotton"),
                                    "ceiling": pra.Material(0.3)})
    room.add_microphone_array(pra.MicrophoneArray(mics.T, FS))
    room.add_source(srcs[0])
    ref = _pra_rirs(room, 1, 2)
    lens = [len(r) for r in ref[0]]
    # same octave-band FFT grid as pyroomacoustics: 2^ceil(log2(2 N)) equal for all N
    n_taps = 2 ** int(np.ceil(np.log2(max(lens))))
    assert all(n_taps // 2 < n <= n_taps for n in lens), lens
    wall_mats = [dict(absorption=m["coeffs"]) if isinstance(m, dict) else m for m in mats]
    out = jb.render(corners, HEIGHT, wall_mats, "carpet_cotton", 0.3, mics, srcs, fs=FS,
                    settings=_settings(3, length_s=n_taps / FS, air=True))
    errs = [_energy_err(ref[0][m], out[0, m]) for m in range(2)]
    assert max(errs) <= 1e-4, f"{plan} energy errors {errs}"
