"""render_polygon against pyroomacoustics.ShoeBox, and the 0.10.1 visibility-bug guard."""

import numpy as np
import pyroomacoustics as pra
import pytest

from jaxssl.acoustics import RIR_DELAY_SAMPLES, render_polygon, to_pra_material
from jaxssl.acoustics.pyroom import render_shoebox_reference

ISM = {"ism_order": 3, "ray_tracing": False, "air_absorption": True, "rir_max_len_s": 0.5}
FS = 16000
C = pra.constants.get("c")


def _box(lx, ly):
    return np.array([[0, 0], [lx, 0], [lx, ly], [0, ly]], float)


@pytest.mark.parametrize("material", ["brickwork", 0.1])
def test_shoebox_polygon_matches_pyroomacoustics_shoebox(material):
    # Dyadic room sizes and positions make pyroomacoustics' general (float32) image
    # reflection exact, so the only difference left is the summation order: <= 1e-6.
    mic = np.array([[1.0625, 0.9375, 1.1875], [1.1875, 1.0, 1.25]])
    src = np.array([[3.3125, 2.4375, 1.5625], [2.21875, 2.96875, 0.78125]])
    a = render_polygon(_box(4, 4), 2.0, [material] * 4, material, material, mic, src, fs=FS,
                       settings=ISM)
    b = render_shoebox_reference((4, 4, 2.0), material, mic, src, fs=FS, settings=ISM)
    assert a.shape == b.shape == (2, 2, a.shape[-1]) and a.dtype == np.float32
    rel = np.abs(a - b).max(-1) / np.abs(b).max(-1)
    assert rel.max() <= 1e-6


def test_shoebox_generic_size_within_float32_image_geometry():
    # For general sizes pyroomacoustics' polygon engine reflects images in float32
    # (positions off by ~2e-5 m at order 3 vs the shoebox's exact images): the RIRs then
    # agree to ~3e-4 of their peak, and their energies to 1e-4.
    mic = np.array([[1.03, 0.91, 1.2]])
    src = np.array([[3.4, 2.45, 1.6]])
    a = render_polygon(_box(4.5, 3.75), 2.5, ["brickwork"] * 4, "brickwork", "brickwork",
                       mic, src, fs=FS, settings=ISM)
    b = render_shoebox_reference((4.5, 3.75, 2.5), "brickwork", mic, src, fs=FS, settings=ISM)
    assert np.abs(a - b).max() / np.abs(b).max() < 1e-3
    assert abs((a**2).sum() / (b**2).sum() - 1) < 1e-4


def test_direct_path_delay_and_amplitude_free_field_order0():
    mic = np.array([[1.0, 1.0, 1.2]])
    src = np.array([[3.0, 2.5, 1.6]])
    h = render_polygon(_box(5, 4), 3.0, [0.2] * 4, 0.2, 0.2, mic, src, fs=FS,
                       settings={**ISM, "ism_order": 0, "air_absorption": False})[0, 0]
    d = np.linalg.norm(src[0] - mic[0])
    assert np.argmax(np.abs(h)) == round(d / C * FS) + RIR_DELAY_SAMPLES
    assert np.abs(h).max() == pytest.approx(1 / d, rel=0.1)  # fractional delay spreads it


# Two rooms joined by a door: A = [0, 4] x [0, 4], B = [4.2, 8.2] x [0, 4], a 0.2 m wall at
# x in [4, 4.2] with a door opening at y in [3, 4].
TWO_ROOMS = np.array([[0, 0], [4, 0], [4, 3], [4.2, 3], [4.2, 0], [8.2, 0], [8.2, 4], [0, 4]],
                     float)
MIC = np.array([[1.0, 1.0, 1.2], [1.09, 1.0, 1.2]])
FAR = np.array([[7.0, 1.0, 1.6]])  # behind the wall: the straight line crosses x = 4 at y = 1
NEAR = np.array([[2.5, 2.0, 1.6]])


def _two_rooms(src, *, guard, order=0, rt=True, seed=0):
    s = {"ism_order": order, "ray_tracing": rt, "n_rays": 500, "air_absorption": True,
         "rir_max_len_s": 0.2}
    return render_polygon(TWO_ROOMS, 2.5, ["plasterboard"] * 8, "carpet_cotton",
                          "plasterboard", MIC, src, fs=FS, settings=s, guard=guard, seed=seed)


def _direct_index(src, mic):
    return np.linalg.norm(src - mic, axis=-1) / C * FS + RIR_DELAY_SAMPLES


def test_visibility_bug_reproduces_without_guard_and_is_fixed_with_it():
    # pyroomacoustics itself: no image visible, visibility stored as int zeros
    room = pra.Room.from_corners(TWO_ROOMS.T, fs=FS, max_order=0)
    room.extrude(2.5)
    room.add_microphone_array(MIC.T)
    room.add_source(FAR[0])
    room.image_source_model()
    assert room.visibility[0].dtype.kind == "i" and not room.visibility[0].any()

    d_idx = _direct_index(FAR[0], MIC)  # [M]
    bad = _two_rooms(FAR, guard=False, rt=False)[0]
    good = _two_rooms(FAR, guard=True, rt=False)[0]
    for m in range(len(MIC)):
        # bug: a through-wall direct path of amplitude ~1/d at the geometric delay
        assert np.argmax(np.abs(bad[m])) == round(d_idx[m])
        assert np.abs(bad[m]).max() > 0.5 / np.linalg.norm(FAR[0] - MIC[m])
    assert np.all(good == 0)  # image sources only: an occluded source is silent


def test_guard_with_ray_tracing_first_arrival_after_direct_delay():
    bad = _two_rooms(FAR, guard=False)[0]
    good = _two_rooms(FAR, guard=True)[0]
    for m in range(len(MIC)):
        n_direct = int(np.floor(_direct_index(FAR[0], MIC[m])))
        e = good[m] ** 2
        assert e.sum() > 0  # late (scattered) energy still arrives
        # the 40-sample filter centre and the zero-phase high-pass smear a little energy
        # before the geometric delay; the guarded RIR has essentially none there
        assert e[: n_direct - 2].sum() < 1e-3 * e.sum()
        first = np.flatnonzero(np.abs(good[m]) > 0.05 * np.abs(good[m]).max())[0]
        assert first >= n_direct - 2
        # the unguarded RIR has the through-wall direct path (~1/d) at the geometric delay
        i = round(_direct_index(FAR[0], MIC[m]))
        assert np.abs(bad[m, i - 1 : i + 2]).max() > 0.5 / np.linalg.norm(FAR[0] - MIC[m])
        assert np.abs(bad[m, i - 1 : i + 2]).max() > 20 * np.abs(good[m, i - 1 : i + 2]).max()


def test_far_room_energy_lower_than_near_room():
    near = _two_rooms(NEAR, guard=True, order=2)[0]
    far = _two_rooms(FAR, guard=True, order=2)[0]
    assert (far**2).sum() < 0.5 * (near**2).sum()


def test_seeded_ray_tracing_is_reproducible_and_seed_dependent():
    a = _two_rooms(FAR, guard=True, order=1, seed=3)
    b = _two_rooms(FAR, guard=True, order=1, seed=3)
    c = _two_rooms(FAR, guard=True, order=1, seed=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_all_sources_in_one_room_equals_one_room_per_source():
    src = np.vstack([NEAR, [[3.0, 3.2, 1.5]]])
    a = _two_rooms(src, guard=True, order=2, rt=False)
    s = {"ism_order": 2, "ray_tracing": False, "air_absorption": True, "rir_max_len_s": 0.2}
    b = render_polygon(TWO_ROOMS, 2.5, ["plasterboard"] * 8, "carpet_cotton", "plasterboard",
                       MIC, src, fs=FS, settings=s, all_at_once=True)
    np.testing.assert_array_equal(a, b)


def test_length_policy_caps_at_rir_max_len():
    h = _two_rooms(NEAR, guard=True, order=1)
    assert h.shape == (1, 2, round(0.2 * FS))
    short = render_polygon(_box(5, 4), 3.0, [0.5] * 4, 0.5, 0.5, MIC, NEAR, fs=FS,
                           settings={**ISM, "ism_order": 1})
    assert short.shape[-1] < 0.5 * FS  # shorter than the cap: the longest response's length


def test_materials_forms():
    m = to_pra_material({"absorption": [0.1, 0.2, 0.3], "scattering": 0.1})
    assert np.allclose(m.energy_absorption["coeffs"], [0.1, 0.2, 0.3])
    assert to_pra_material("brickwork").energy_absorption["coeffs"] == \
        pra.Material("brickwork").energy_absorption["coeffs"]
    from jaxssl.scene import Material

    sm = Material(name=None, absorption=(0.2, 0.3), center_freqs=(500.0, 1000.0))
    assert to_pra_material(sm).energy_absorption["coeffs"] == [0.2, 0.3]
    with pytest.raises(ValueError, match="unknown pyroomacoustics material"):
        to_pra_material("no_such_material")


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="wall_materials"):
        render_polygon(_box(4, 4), 2.0, [0.1] * 3, 0.1, 0.1, MIC, NEAR, fs=FS, settings=ISM)
    with pytest.raises(ValueError, match=r"src_xyz.*outside"):
        render_polygon(_box(4, 4), 2.0, [0.1] * 4, 0.1, 0.1, MIC, [[5.0, 1, 1]], fs=FS,
                       settings=ISM)
    with pytest.raises(ValueError, match="mic_xyz"):
        render_polygon(_box(4, 4), 2.0, [0.1] * 4, 0.1, 0.1, [[1.0, 1.0]], NEAR, fs=FS,
                       settings=ISM)
    with pytest.raises(ValueError, match="backend"):
        render_polygon(_box(4, 4), 2.0, [0.1] * 4, 0.1, 0.1, MIC, NEAR, fs=FS, settings=ISM,
                       backend="gpuRIR")


def test_jax_backend_missing_gives_clear_error(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "jaxssl.acoustics.jax_backend", None)
    import jaxssl.acoustics as ac

    monkeypatch.delattr(ac, "jax_backend", raising=False)
    with pytest.raises(ValueError, match="jax_backend"):
        render_polygon(_box(4, 4), 2.0, [0.1] * 4, 0.1, 0.1, MIC, NEAR, fs=FS, settings=ISM,
                       backend="jax")
