"""Random homes: valid, reproducible bit for bit, covering 2-6 rooms."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from jaxssl.cache import hash_key
from jaxssl.scene import load_random_homes, random_home, scene_from_spec

SCENES = Path(__file__).resolve().parents[2] / "scenes"


@pytest.fixture(scope="module")
def settings():
    return load_random_homes(SCENES / "random_homes.toml")


@pytest.fixture(scope="module")
def homes(settings):
    return [random_home(settings, seed) for seed in range(200)]


def test_200_homes_valid(homes, settings):
    g = settings.generator
    counts = []
    for seed, h in enumerate(homes):
        plan = h.plan
        n = len(plan.rooms) - 1
        counts.append(n)
        assert g.n_rooms[0] <= n <= g.n_rooms[1]
        assert plan.rooms[h.station_room].name == "hallway"
        assert h.name == f"random_homes_{seed}" and h.seed == seed
        # one door per room, into the hallway, width in range
        assert len(plan.doors) == n
        for d in plan.doors:
            assert d.rooms[0] == 0
            assert g.door_width[0] - 1e-9 <= d.width <= g.door_width[1] + 1e-9
        # every spot and viewpoint is reachable from the station, in its own room
        occ = plan.occupancy
        comp, _ = ndimage.label(occ.free, structure=np.ones((3, 3), bool))
        home = comp[tuple(occ.cell_of(h.station[:2]))]
        pts = np.concatenate([h.spots, h.viewpoints[:, :2]])
        c = occ.cell_of(pts)
        assert np.all(comp[c[:, 0], c[:, 1]] == home), seed
        np.testing.assert_array_equal(plan.room_at(h.spots),
                                      np.asarray(h.candidate_rooms)[h.spot_room])
        assert np.bincount(h.spot_room, minlength=n).min() == g.spots_per_room
        # the acoustic polygon exists within the wall budget
        corners, wall_room = plan.acoustic_polygon(h.acoustics.max_walls)
        assert len(corners) == 4 + 8 * n and wall_room.max() == n
    assert set(counts) == set(range(2, 7))
    # furniture appears in some homes, not all
    with_furniture = sum(bool(h.plan.furniture) for h in homes)
    assert 0 < with_furniture < len(homes)


def test_reproducible_bit_for_bit(homes, settings):
    for seed in range(0, 200, 7):
        again = random_home(settings, seed)
        a = homes[seed]
        assert again.spec == a.spec
        assert again.plan.rooms == a.plan.rooms and again.plan.doors == a.plan.doors
        np.testing.assert_array_equal(again.spots, a.spots)
        np.testing.assert_array_equal(again.plan.occupancy.free, a.plan.occupancy.free)
        assert hash_key(again.plan) == hash_key(a.plan)
    assert homes[0].spec != homes[1].spec


def test_spec_reloads(homes):
    h = homes[3]
    again = scene_from_spec(h.spec)
    assert again.plan.rooms == h.plan.rooms
    np.testing.assert_array_equal(again.spots, h.spots)


def test_settings_validation(tmp_path):
    text = (SCENES / "random_homes.toml").read_text()
    p = tmp_path / "r.toml"
    p.write_text(text.replace("n_rooms = [2, 6]", "n_rooms = [2, 6]\nn_floors = 2"))
    with pytest.raises(ValueError, match=r"r.toml: key 'generator.n_floors': unknown key"):
        load_random_homes(p)
    p.write_text(text.replace('"wood_16mm"', '"unobtainium"'))
    with pytest.raises(ValueError, match="unknown pyroomacoustics material"):
        load_random_homes(p)
    p.write_text(text.replace("door_width = [0.8, 1.2]", "door_width = [0.8, 3.0]"))
    with pytest.raises(ValueError, match="generator.door_width"):
        load_random_homes(p)


def test_settings_change_layouts(settings):
    small = dataclasses.replace(settings, generator=dataclasses.replace(
        settings.generator, n_rooms=(2, 2)))
    assert len(random_home(small, 5).plan.rooms) == 3
    with pytest.raises(ValueError, match="seed"):
        random_home(settings, -1)
