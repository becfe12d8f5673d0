"""Two writers on one cache: the per-entry lock (``cache.entry_lock``) across real
processes, and bank builders that wait for another builder and read its entry."""

import dataclasses
import errno
import multiprocessing
import os
import signal
import threading
import time

import numpy as np
import pytest

from jaxssl import cache

SPAWN = multiprocessing.get_context("spawn")


def _hold(path, ready, release):
    with cache.entry_lock(path):
        ready.set()
        release.wait(30)


def _count(path, counter, n):
    """``n`` read-sleep-write increments of ``counter`` under the lock of ``path``."""
    for _ in range(n):
        with cache.entry_lock(path, timeout_s=60, poll_s=0.001):
            v = int(open(counter).read())
            time.sleep(0.002)
            with open(counter, "w") as f:
                f.write(str(v + 1))


def _holder(path):
    ready, release = SPAWN.Event(), SPAWN.Event()
    p = SPAWN.Process(target=_hold, args=(str(path), ready, release), daemon=True)
    p.start()
    assert ready.wait(60), "the holder process did not take the lock"
    return p, release


def test_second_process_waits_then_times_out_naming_the_lock(tmp_path):
    entry = tmp_path / "banks" / "abc.npz"
    p, release = _holder(entry)
    try:
        t0 = time.monotonic()
        with pytest.raises(cache.LockTimeout, match=r"abc\.npz\.lock: still locked") as e:
            with cache.entry_lock(entry, timeout_s=0.3):
                pass
        assert 0.3 <= time.monotonic() - t0 < 5
        assert isinstance(e.value, TimeoutError) and str(entry) + ".lock" in str(e.value)
        with pytest.raises(cache.LockTimeout):  # timeout_s = 0: one try
            with cache.entry_lock(entry, timeout_s=0):
                pass
        threading.Timer(0.5, release.set).start()
        t0 = time.monotonic()
        with cache.entry_lock(entry, timeout_s=30) as lock:  # waits for the release
            assert time.monotonic() - t0 >= 0.4
            assert lock == tmp_path / "banks" / "abc.npz.lock" and lock.exists()
        assert not lock.exists()  # removed on release
    finally:
        release.set()
        p.join(30)


def test_a_killed_holder_releases_the_lock(tmp_path):
    entry = tmp_path / "e.npz"
    p, release = _holder(entry)
    os.kill(p.pid, signal.SIGKILL)
    p.join(30)
    assert p.exitcode == -signal.SIGKILL
    assert (tmp_path / "e.npz.lock").exists()  # left by the killed holder ...
    with cache.entry_lock(entry, timeout_s=5):  # ... but not locked
        pass


def test_never_two_holders_across_processes(tmp_path):
    """Three processes increment one counter under the lock; lock files are removed on
    release and recreated, so a lost update would show a holder on a stale lock file."""
    counter = tmp_path / "counter"
    counter.write_text("0")
    entry = tmp_path / "x.npz"
    procs = [SPAWN.Process(target=_count, args=(str(entry), str(counter), 25))
             for _ in range(3)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(120)
        assert p.exitcode == 0
    assert counter.read_text() == "75"
    assert not (tmp_path / "x.npz.lock").exists()


def test_read_only_cache_names_the_lock_file(tmp_path, monkeypatch):
    real_open = os.open

    def refuse(path, *a, **k):  # what a read-only cache gives (root ignores chmod)
        if str(path).endswith(".lock"):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), str(path))
        return real_open(path, *a, **k)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(cache.DiskError, match=r"e\.npz\.lock: cannot create the lock file: "
                                               r"the file system is read-only"):
        with cache.entry_lock(tmp_path / "e.npz"):
            pass


# ----------------------------------------------------------------------------- banks

def _scene(backend="pyroomacoustics"):
    from tests.data_bank.conftest import small_scene

    s = small_scene(ray_tracing=False)
    return dataclasses.replace(s, acoustics=dataclasses.replace(s.acoustics, backend=backend))


def _first_writers_bank(scene):
    """A bank as another process would have written it (distinct values, to recognise)."""
    from jaxssl.data import SampleBank

    n, rng = 6, np.random.default_rng(7)
    return SampleBank(
        features={"gcc": rng.random((n, 6, 11), dtype=np.float32)},
        room=(np.arange(n) % 3).astype(np.int32), spot=np.arange(n, dtype=np.int32),
        keys=rng.integers(0, 2**31, (n, 2)).astype(np.uint32),
        positions=rng.random((n, 3), dtype=np.float32),
        travel=np.asarray(scene.travel, np.float32), room_names=tuple(scene.room_names),
        mic_xyz=scene.mic_xyz(), fs=int(scene.fs), meta={"scene": "first writer"})


def _second_builder(build, path, scene):
    """While this test holds ``path``'s lock (the first writer building), ``build()`` runs in
    a thread; the first writer then writes its entry and releases. Returns what ``build``
    returned and the first writer's bank."""
    from jaxssl.data.bank import save_bank

    first = _first_writers_bank(scene)
    out = {}

    def second():
        try:
            out["bank"] = build()
        except BaseException as e:  # noqa: BLE001 - reported below
            out["error"] = e

    with cache.entry_lock(path, timeout_s=0):
        t = threading.Thread(target=second, daemon=True)
        t.start()
        t.join(3.0)
        assert t.is_alive(), f"the second builder did not wait: {out}"
        save_bank(path, first)
    t.join(60)
    assert not t.is_alive() and "error" not in out, out
    return out["bank"], first


def _build_after(barrier, root, queue):
    """A builder process: import, meet the other one, build the tiny bank into ``root``."""
    import warnings

    from jaxssl.data import build_bank

    scene = _scene()
    barrier.wait(120)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the tiny scene drops samples; not the point here
        b = build_bank(scene, ("gcc",), cache_dir=root, progress=False, jobs=1)
    queue.put((b.meta["cache_hit"], b.meta["bank_key"], b.features["gcc"]))


def test_two_processes_building_one_bank_build_it_once(tmp_path):
    barrier, queue = SPAWN.Barrier(2), SPAWN.Queue()
    procs = [SPAWN.Process(target=_build_after, args=(barrier, str(tmp_path), queue))
             for _ in range(2)]
    for p in procs:
        p.start()
    got = [queue.get(timeout=240) for _ in procs]
    for p in procs:
        p.join(60)
        assert p.exitcode == 0
    assert sorted(g[0] for g in got) == [False, True]  # one built it, the other read it
    assert got[0][1] == got[1][1]
    np.testing.assert_array_equal(got[0][2], got[1][2])
    assert sorted(p.name for p in (tmp_path / "banks").iterdir()) == [f"{got[0][1]}.npz"]


def _no_build(*a, **k):
    raise AssertionError("the second builder built the bank itself")


def test_build_bank_waits_for_the_first_writer_and_reads_its_entry(tmp_path, monkeypatch):
    from jaxssl.data import bank_path, build_bank

    monkeypatch.setattr("jaxssl.acoustics.rirs.render_rirs", _no_build)
    scene = _scene()
    path = bank_path(scene, ("gcc",), cache_dir=tmp_path)
    bank, first = _second_builder(
        lambda: build_bank(scene, ("gcc",), cache_dir=tmp_path, progress=False), path, scene)
    assert bank.meta["cache_hit"] and bank.meta["scene"] == "first writer"
    np.testing.assert_array_equal(bank.features["gcc"], first.features["gcc"])
    np.testing.assert_array_equal(bank.keys, first.keys)


def test_build_banks_batched_waits_for_the_first_writer_and_reads_its_entry(tmp_path,
                                                                            monkeypatch):
    import jaxssl.data.many as many
    from jaxssl.data import bank_path, build_banks

    monkeypatch.setattr(many, "build_batched", _no_build)
    scene = _scene("jax")
    path = bank_path(scene, ("gcc",), cache_dir=tmp_path)
    banks, first = _second_builder(
        lambda: build_banks([scene], ("gcc",), cache_dir=tmp_path, progress=False), path,
        scene)
    assert banks[0].meta["cache_hit"] and banks[0].meta["scene"] == "first writer"
    np.testing.assert_array_equal(banks[0].features["gcc"], first.features["gcc"])
    paths = build_banks([scene], ("gcc",), cache_dir=tmp_path, progress=False, keep=False)
    assert paths == [str(path)]


def test_build_banks_builds_a_layout_whose_first_writer_failed(tmp_path, monkeypatch):
    """The other process released the lock without writing the entry (it failed or was
    stopped): the waiting builder builds the layout itself, under the lock."""
    import jaxssl.data.many as many
    from jaxssl.data import bank_path, build_banks
    from jaxssl.data.bank import save_bank

    scene = _scene("jax")
    path = bank_path(scene, ("gcc",), cache_dir=tmp_path)
    mine = _first_writers_bank(scene)._replace(meta={"scene": "built here"})
    calls = []

    def build_batched(todo, features, layout_batch, encoder=None, save=True):
        calls.append([it[0] for it in todo])
        with pytest.raises(cache.LockTimeout):  # it builds under the entry's lock
            with cache.entry_lock(path, timeout_s=0):
                pass
        for i, _, plan in todo:
            save_bank(plan[3], mine)
            yield i, mine

    monkeypatch.setattr(many, "build_batched", build_batched)
    out = {}
    with cache.entry_lock(path, timeout_s=0):  # a first writer that never writes
        t = threading.Thread(target=lambda: out.update(b=build_banks(
            [scene], ("gcc",), cache_dir=tmp_path, progress=False)), daemon=True)
        t.start()
        t.join(2.0)
        assert t.is_alive() and calls == []  # waiting, not building
    t.join(60)
    assert calls == [[0]] and out["b"][0].meta["scene"] == "built here" and path.exists()
