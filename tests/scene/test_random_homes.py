"""Random homes: valid, reproducible bit for bit, covering 2-6 rooms."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

from jaxssl.cache import hash_key
from jaxssl.scene import load_random_homes, random_home, random_home_spec, scene_from_spec
from jaxssl.scene.random_homes import home_room_count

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
    p.write_text(text.replace('room_counts = "uniform"', 'room_counts = "even"'))
    with pytest.raises(ValueError, match=r"generator.room_counts': expected one of 'uniform', "
                                         r"'balanced', got 'even'"):
        load_random_homes(p)


def test_settings_change_layouts(settings):
    small = dataclasses.replace(settings, generator=dataclasses.replace(
        settings.generator, n_rooms=(2, 2)))
    assert len(random_home(small, 5).plan.rooms) == 3
    with pytest.raises(ValueError, match="seed"):
        random_home(settings, -1)


def test_balanced_room_counts(settings, homes):
    """'balanced': home seed has 2 + seed % 5 rooms, so 50 seeds give exactly 10 per count;
    reproducible; 'uniform' (the file's default) leaves the counts to chance."""
    assert settings.generator.room_counts == "uniform"
    bal = dataclasses.replace(settings, generator=dataclasses.replace(
        settings.generator, room_counts="balanced"))
    counts = [len(random_home(bal, seed).plan.rooms) - 1 for seed in range(50)]
    assert counts == [2 + s % 5 for s in range(50)]
    np.testing.assert_array_equal(np.bincount(counts, minlength=7)[2:], [10] * 5)
    uniform = np.bincount([len(h.plan.rooms) - 1 for h in homes[:50]], minlength=7)[2:]
    assert uniform.tolist() != [10] * 5  # chance: the reason for 'balanced'
    for seed in (0, 7, 13):
        a, b = random_home(bal, seed), random_home(bal, seed)
        assert a.spec == b.spec and hash_key(a.plan) == hash_key(b.plan)
    assert random_home(bal, 3).spec != random_home(bal, 8).spec  # same count, other home
    assert home_room_count(bal.generator, 1_000_001) == 3
    assert home_room_count(settings.generator, 4) is None
    with pytest.raises(ValueError, match=r"n_rooms: expected an int in generator.n_rooms "
                                         r"\[2, 6\], got 7"):
        random_home_spec(settings, np.random.default_rng(0), 7)
