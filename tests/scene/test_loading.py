"""Scene loading: validation messages (file, key, reason) and the spec round trip."""

import copy

import numpy as np
import pytest

from jaxssl.cache import hash_key
from jaxssl.scene import (
    Material,
    SceneError,
    dumps_toml,
    load_scene,
    scene_from_spec,
    scene_to_spec,
)


def _load(tmp_path, spec, name="bad.toml"):
    p = tmp_path / name
    p.write_text(dumps_toml(spec))
    return load_scene(p)


def _expect(tmp_path, spec, key, reason):
    with pytest.raises(SceneError) as e:
        _load(tmp_path, spec)
    msg = str(e.value)
    assert "bad.toml" in msg, msg
    assert f"key '{key}'" in msg, msg
    assert reason in msg, msg


def test_test_home_contents(test_home):
    s = test_home
    assert s.plan.room_names == ("hallway", "living", "kitchen", "bedroom")
    assert s.room_names == ("living", "kitchen", "bedroom")
    assert s.station_room == 0 and s.candidate_rooms == (1, 2, 3)
    assert s.spots.shape == (6, 2) and s.spots.dtype == np.float64
    np.testing.assert_array_equal(s.spot_room, [0, 0, 1, 1, 2, 2])
    # explicit spots kept exactly, random spots inside their rooms with clearance
    np.testing.assert_array_equal(s.spots[:2], [[1.5, 1.5], [4.5, 2.5]])
    rooms_of_spots = s.plan.room_at(s.spots)
    np.testing.assert_array_equal(rooms_of_spots, np.asarray(s.candidate_rooms)[s.spot_room])
    assert s.viewpoints.shape == (3, 3)
    # materials: plan defaults, per-room overrides, numbers
    living = s.plan.rooms[1].materials
    assert living.wall == Material(name="brickwork", scattering=0.1)
    assert living.floor == Material(name="carpet_cotton")
    assert living.ceiling == Material(name="ceiling_plasterboard")
    assert s.plan.rooms[2].materials.wall == Material(absorption=(0.05,), scattering=0.05)
    assert s.plan.rooms[3].materials.ceiling.center_freqs == (125, 250, 500, 1000, 2000, 4000)
    # doors: jambs on the shared wall, width kept
    d = s.plan.doors[0]
    assert d.rooms == (0, 1)
    np.testing.assert_allclose([d.p0, d.p1], [[2.05, 3.5], [2.95, 3.5]], atol=1e-12)
    assert d.width == pytest.approx(0.9)
    assert s.n_samples == 12 and s.samples_per_spot == 2
    assert s.jitter == (0.1, (1.5, 1.75)) and s.head_height == 1.6


def test_mic_xyz(test_home):
    from jaxssl.arrays import uca

    m = test_home.mic_xyz()
    np.testing.assert_allclose(m, uca(4, 0.09, (1.0, 4.25, 0.5)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(m[:, :2] - [1.0, 4.25], axis=1), 0.09)


def test_specs_hash_stably(test_home):
    again = load_scene(test_home.path)
    for a, b in [(test_home.array, again.array), (test_home.speech, again.speech),
                 (test_home.noise, again.noise), (test_home.acoustics, again.acoustics),
                 (test_home.plan, again.plan), (test_home.spec, again.spec)]:
        assert hash_key(a) == hash_key(b)
    assert hash_key(test_home.acoustics) != hash_key(
        scene_from_spec({**again.spec, "acoustics": {"ism_order": 4}},
                        path=test_home.path).acoustics)


def test_unknown_key(tmp_path, home_spec):
    home_spec["plan"]["rooms"][1]["colour"] = "red"
    _expect(tmp_path, home_spec, "plan.rooms[1].colour", "unknown key")
    del home_spec["plan"]["rooms"][1]["colour"]
    home_spec["acoustic"] = {}
    _expect(tmp_path, home_spec, "acoustic", "unknown key")


def test_overlapping_rooms(tmp_path, home_spec):
    home_spec["plan"]["rooms"][2]["polygon"] = [[5.5, 0.0], [10.0, 0.0], [10.0, 3.5], [5.5, 3.5]]
    _expect(tmp_path, home_spec, "plan.rooms[2].polygon", "overlap")


def test_door_not_on_shared_wall(tmp_path, home_spec):
    spec = copy.deepcopy(home_spec)
    spec["plan"]["doors"][0]["center"] = [2.5, 3.0]
    _expect(tmp_path, spec, "plan.doors[0].center", "door not on a shared wall")
    spec = copy.deepcopy(home_spec)
    spec["plan"]["doors"][0]["rooms"] = ["living", "bedroom"]
    _expect(tmp_path, spec, "plan.doors[0]", "door not on a shared wall")
    spec = copy.deepcopy(home_spec)  # runs past the end of the shared wall
    spec["plan"]["doors"][0]["center"] = [0.2, 3.5]
    _expect(tmp_path, spec, "plan.doors[0]", "extends beyond the wall")


def test_rooms_must_connect(tmp_path, home_spec):
    del home_spec["plan"]["doors"][2]
    _expect(tmp_path, home_spec, "plan.doors", "not connected")


def test_spot_outside_room_or_in_furniture(tmp_path, home_spec):
    spec = copy.deepcopy(home_spec)
    spec["spots"]["rooms"]["living"]["xy"] = [[8.0, 1.0]]
    _expect(tmp_path, spec, "spots.rooms.living.xy", "outside its room")
    spec = copy.deepcopy(home_spec)
    spec["spots"]["rooms"]["bedroom"]["xy"] = [[9.0, 7.0]]
    _expect(tmp_path, spec, "spots.rooms.bedroom.xy", "inside furniture")
    spec = copy.deepcopy(home_spec)
    spec["spots"]["rooms"]["living"]["xy"] = [[0.02, 1.0]]
    _expect(tmp_path, spec, "spots.rooms.living.xy", "inside a wall")


def test_station_outside_free_space(tmp_path, home_spec):
    home_spec["station"]["pose"] = [1.0, 3.5, 0.0]  # in the hallway/living wall
    _expect(tmp_path, home_spec, "station.pose", "outside the free space")


def test_missing_map_file(tmp_path, home_spec):
    home_spec["plan"] = {"kind": "map", "map": "maps/nope.yaml"}
    _expect(tmp_path, home_spec, "plan.map", "not found")


def test_bad_values(tmp_path, home_spec):
    spec = copy.deepcopy(home_spec)
    spec["plan"]["materials"]["wall"] = "adamantium"
    _expect(tmp_path, spec, "plan.materials.wall", "unknown pyroomacoustics material")
    spec = copy.deepcopy(home_spec)
    spec["array"]["kind"] = "sphere"
    _expect(tmp_path, spec, "array.kind", "expected one of")
    spec = copy.deepcopy(home_spec)
    spec["speech"]["excerpt"] = "middle"
    _expect(tmp_path, spec, "speech.excerpt", "expected one of")
    spec = copy.deepcopy(home_spec)
    spec["acoustics"]["max_walls"] = 10
    _expect(tmp_path, spec, "acoustics.max_walls", "28 walls")
    spec = copy.deepcopy(home_spec)
    spec["speech"]["source"] = "no/such/dir"
    _expect(tmp_path, spec, "speech.source", "not a directory")
    spec = copy.deepcopy(home_spec)
    spec["spots"]["rooms"]["living"]["n_random"] = 40
    _expect(tmp_path, spec, "spots.rooms.living.n_random", "room for only")
    with pytest.raises(FileNotFoundError, match="scene file not found"):
        load_scene(tmp_path / "missing.toml")


def _assert_same_scene(a, b):
    assert a.plan.rooms == b.plan.rooms
    assert a.plan.doors == b.plan.doors
    assert a.plan.furniture == b.plan.furniture
    assert (a.plan.ceiling_height, a.plan.wall_thickness) == (b.plan.ceiling_height,
                                                             b.plan.wall_thickness)
    np.testing.assert_array_equal(a.plan.occupancy.free, b.plan.occupancy.free)
    np.testing.assert_array_equal(a.plan.labels, b.plan.labels)
    np.testing.assert_array_equal(a.spots, b.spots)
    np.testing.assert_array_equal(a.spot_room, b.spot_room)
    np.testing.assert_array_equal(a.viewpoints, b.viewpoints)
    assert a.station == b.station and a.room_names == b.room_names
    for f in ("array", "speech", "noise", "acoustics", "fs", "seed", "samples_per_spot",
              "n_samples", "head_height", "jitter"):
        assert getattr(a, f) == getattr(b, f), f


def test_round_trip_polygon_plan(tmp_path, test_home):
    spec = scene_to_spec(test_home)
    again = _load(tmp_path, spec, "rt.toml")
    _assert_same_scene(test_home, again)
    assert scene_to_spec(again) == spec  # stable: spec -> plan -> spec
    np.testing.assert_array_equal(again.plan.acoustic_polygon(40)[0],
                                  test_home.plan.acoustic_polygon(40)[0])


def test_round_trip_map_plan(tmp_path, thesis_lab):
    spec = scene_to_spec(thesis_lab)
    again = _load(tmp_path, spec, "rt_map.toml")
    _assert_same_scene(thesis_lab, again)
    assert scene_to_spec(again) == spec
