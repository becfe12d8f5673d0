"""render_rirs: per-position cache entries, hits, misses, crash resume, parallel = serial."""

import dataclasses

import numpy as np
import pytest

import jaxssl.acoustics.rirs as rirs_mod
from jaxssl.acoustics import render_rirs, sample_positions
from jaxssl.acoustics.rirs import rir_plan


@pytest.fixture
def count_renders(monkeypatch):
    calls = []
    real = rirs_mod._render_one

    def counting(args):
        calls.append(args[0])
        return real(args)

    monkeypatch.setattr(rirs_mod, "_render_one", counting)
    return calls


def test_positions_jittered_from_keys(scene):
    pos, spot, room, keys = sample_positions(scene)
    assert pos.shape == (scene.n_samples, 3) and keys.dtype == np.uint32
    np.testing.assert_array_equal(room, scene.spot_room[spot])
    r = np.linalg.norm(pos[:, :2] - scene.spots[spot], axis=1)
    assert np.all(r <= scene.jitter[0] + 1e-12) and np.all(r > 0)
    lo, hi = scene.jitter[1]
    assert np.all((pos[:, 2] >= lo) & (pos[:, 2] <= hi))
    assert len(np.unique(pos[:, 2])) == len(pos)  # every sample its own position
    pos2 = sample_positions(scene)[0]
    np.testing.assert_array_equal(pos, pos2)
    other = sample_positions(dataclasses.replace(scene, seed=scene.seed + 1))[0]
    assert not np.array_equal(pos, other)


def test_cache_hit_renders_nothing(scene, tmp_path, count_renders):
    a = render_rirs(scene, jobs=1, cache_dir=tmp_path, progress=False)
    assert len(count_renders) == scene.n_samples and a.meta["n_rendered"] == scene.n_samples
    assert a.rirs.shape[:2] == (scene.n_samples, scene.array.n_mics)
    assert a.rirs.dtype == np.float32 and a.rirs.shape[2] <= round(0.15 * scene.fs)
    count_renders.clear()
    b = render_rirs(scene, jobs=1, cache_dir=tmp_path, progress=False)
    assert count_renders == [] and b.meta["n_rendered"] == 0
    np.testing.assert_array_equal(a.rirs, b.rirs)


@pytest.mark.parametrize("change", ["ism_order", "n_rays", "air_absorption", "fs", "heading",
                                    "material", "seed", "rir_max_len_s"])
def test_any_parameter_change_is_a_miss(scene, change):
    s = scene
    if change in ("ism_order", "n_rays", "air_absorption", "rir_max_len_s"):
        v = {"ism_order": 2, "n_rays": 301, "air_absorption": False, "rir_max_len_s": 0.2}
        s = dataclasses.replace(s, acoustics=dataclasses.replace(s.acoustics,
                                                                 **{change: v[change]}))
    elif change == "fs":
        s = dataclasses.replace(s, fs=8000)
    elif change == "heading":
        s = dataclasses.replace(s, array=dataclasses.replace(s.array, heading=0.3))
    elif change == "seed":
        s = dataclasses.replace(s, seed=5)
    elif change == "material":
        from jaxssl.scene import Material

        rooms = list(s.plan.rooms)
        m = dataclasses.replace(rooms[1].materials, wall=Material(absorption=(0.3,)))
        rooms[1] = dataclasses.replace(rooms[1], materials=m)
        s = dataclasses.replace(s, plan=dataclasses.replace(s.plan, rooms=tuple(rooms)))
    a, b = rir_plan(scene), rir_plan(s)
    if change == "seed":  # same geometry, new positions: every entry differs
        assert a["key"] == b["key"]
    else:
        assert a["key"] != b["key"]
    assert not set(map(str, a["paths"])) & set(map(str, b["paths"]))


def test_crash_mid_run_resumes_and_crash_mid_write_leaves_no_entry(tmp_path, monkeypatch,
                                                                   count_renders, make_scene):
    scene = make_scene(ism_order=0, ray_tracing=False)
    assert scene.n_samples == 6
    clean = render_rirs(scene, jobs=1, cache_dir=tmp_path / "clean", progress=False)
    count_renders.clear()
    import jaxssl.cache as cache

    real_write = cache.atomic_write_bytes
    n_written = []

    def dying_write(path, data):
        if len(n_written) == 4:  # killed while writing the 5th entry: half a temp file
            import os
            import tempfile

            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            os.write(fd, data[: len(data) // 2])
            os.close(fd)
            os.unlink(tmp)  # what atomic_write_bytes' cleanup does on an exception
            raise KeyboardInterrupt("killed")
        n_written.append(path)
        return real_write(path, data)

    monkeypatch.setattr(cache, "atomic_write_bytes", dying_write)
    with pytest.raises(KeyboardInterrupt):
        render_rirs(scene, jobs=1, cache_dir=tmp_path / "c", progress=False)
    monkeypatch.setattr(cache, "atomic_write_bytes", real_write)
    entries = sorted((tmp_path / "c" / "rirs").iterdir())
    assert len(entries) == 4 and all(p.suffix == ".npz" for p in entries)
    for p in entries:  # every entry that landed is complete and readable
        assert cache.load_npz(p)["rir"].shape[0] == scene.array.n_mics
    count_renders.clear()
    resumed = render_rirs(scene, jobs=1, cache_dir=tmp_path / "c", progress=False)
    assert len(count_renders) == 2 and resumed.meta["n_rendered"] == 2
    assert not list((tmp_path / "c" / "rirs").glob("*.tmp"))
    np.testing.assert_array_equal(resumed.rirs, clean.rirs)


def test_parallel_equals_serial(make_scene, tmp_path):
    scene = make_scene(n_samples=2)  # with ray tracing (seeded per position)
    a = render_rirs(scene, jobs=1, cache_dir=tmp_path / "a", progress=False)
    b = render_rirs(scene, jobs=2, cache_dir=tmp_path / "b", progress=False)
    assert b.meta["jobs"] == 2
    np.testing.assert_array_equal(a.rirs, b.rirs)
    np.testing.assert_array_equal(a.positions, b.positions)


def test_jax_backend_dispatch_same_arguments_own_cache_entries(scene, tmp_path, monkeypatch):
    import sys
    import types

    import jaxssl.acoustics as ac

    seen = []

    rooms_seen = []

    def render(corners, height, wall_materials, floor_material, ceiling_material, mic_xyz,
               src_xyz, *, fs, settings, rooms=None):
        seen.append((np.asarray(corners), height, len(wall_materials), np.asarray(mic_xyz),
                     np.asarray(src_xyz), fs, settings))
        rooms_seen.append(rooms)
        return np.ones((len(src_xyz), len(mic_xyz), 100), np.float64)

    fake = types.ModuleType("jaxssl.acoustics.jax_backend")
    fake.render = render
    fake.VERSION = "fake-1"  # the kernel's output version goes into the cache key
    monkeypatch.setitem(sys.modules, "jaxssl.acoustics.jax_backend", fake)
    monkeypatch.setattr(ac, "jax_backend", fake, raising=False)
    b = render_rirs(scene, jobs=2, cache_dir=tmp_path, backend="jax", progress=False)
    assert len(seen) == 1  # one batched, in-process call for all positions
    corners, height, n_walls, mic, src, fs, settings = seen[0]
    plan = rir_plan(scene)
    np.testing.assert_array_equal(corners, plan["geom"][0])
    np.testing.assert_array_equal(src, plan["positions"])
    np.testing.assert_array_equal(mic, scene.mic_xyz())
    assert (height, n_walls, fs, settings) == (scene.plan.ceiling_height, len(corners),
                                               scene.fs, scene.acoustics)
    assert b.rirs.dtype == np.float32 and np.all(b.rirs == 1) and b.meta["backend"] == "jax"
    assert rooms_seen[0] is not None  # polygon plan: the coupled-room tail gets its rooms
    assert rir_plan(scene, backend="jax")["key"] != plan["key"]
    assert rir_plan(scene, backend="jax")["version"] == "fake-1-coupled"
    again = render_rirs(scene, jobs=1, cache_dir=tmp_path, backend="jax", progress=False)
    assert len(seen) == 1 and again.meta["n_rendered"] == 0
    fake.VERSION = "fake-2"
    assert rir_plan(scene, backend="jax")["key"] != b.meta["key"]  # new kernel: a miss
