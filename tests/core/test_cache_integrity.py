"""Cache entries check themselves: corrupt, altered or misplaced files are warned about,
removed and rebuilt, never returned; stale temporaries are swept."""

import os
import shutil
import time

import numpy as np
import pytest

from jaxssl import cache


def _entry(tmp_path, key="k1", seed=0):
    p = tmp_path / f"{key}.npz"
    a = np.random.default_rng(seed).standard_normal((4, 300)).astype(np.float32)
    cache.save_npz(p, rir=a)
    return p, a


def _truncate(p):
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])


def _zero(p):
    p.write_bytes(bytes(p.stat().st_size))


def _garbage(p):
    p.write_bytes(np.random.default_rng(1).bytes(p.stat().st_size))


def _flip(p):
    b = bytearray(p.read_bytes())
    b[len(b) // 3] ^= 0x40  # inside the deflated array data
    p.write_bytes(bytes(b))


@pytest.mark.parametrize("damage", [_truncate, _zero, _garbage, _flip])
def test_damaged_entry_is_reported_removed_and_never_returned(tmp_path, damage):
    p, a = _entry(tmp_path)
    np.testing.assert_array_equal(cache.load_npz(p)["rir"], a)  # round trip, record hidden
    assert set(cache.load_npz(p)) == {"rir"}
    damage(p)
    with pytest.raises(cache.CacheEntryError, match=str(p)):
        cache.load_npz(p)
    with pytest.warns(UserWarning, match=f"{p}.*rebuilding"):
        assert cache.cached_npz(p) is None
    assert not p.exists()  # the caller writes it anew
    assert cache.cached_npz(p) is None and not cache.entry_ok(p)


def test_valid_entry_copied_over_another_is_detected(tmp_path):
    p1, _ = _entry(tmp_path, "aaa", 0)
    p2, a2 = _entry(tmp_path, "bbb", 1)
    assert cache.entry_ok(p2)
    shutil.copyfile(p1, p2)
    with pytest.raises(cache.CacheEntryError, match="holds the entry 'aaa', not 'bbb'"):
        cache.load_npz(p2)
    with pytest.warns(UserWarning, match="bbb.npz"):
        assert not cache.entry_ok(p2)


def test_altered_arrays_fail_the_checksum(tmp_path):
    p, a = _entry(tmp_path)
    z = dict(np.load(p))
    z["rir"] = z["rir"] + 1  # rewritten with a valid zip, the old record kept
    np.savez_compressed(p, **z)
    with pytest.raises(cache.CacheEntryError, match="checksum mismatch"):
        cache.load_npz(p)


def test_checksum_matches_an_independent_hash():
    import hashlib
    import json

    x = np.arange(6, dtype=np.int16).reshape(2, 3)
    h = hashlib.sha256(json.dumps(["x", "<i2", [2, 3]]).encode() + x.tobytes()).hexdigest()
    assert cache.arrays_checksum({"x": x}) == h
    assert cache.arrays_checksum({"x": x}) != cache.arrays_checksum({"x": x.T.copy()})


def test_npz_from_another_writer_still_loads(tmp_path):
    p = tmp_path / "plain.npz"
    np.savez(p, a=np.arange(3))
    np.testing.assert_array_equal(cache.load_npz(p)["a"], np.arange(3))


def test_stale_tmp_files_are_swept_when_the_directory_is_opened(tmp_path):
    d = tmp_path / "rirs"
    d.mkdir()
    old, new = d / ".x.npz.abc.tmp", d / ".y.npz.def.tmp"
    old.write_bytes(b"partial")
    new.write_bytes(b"in flight")
    t = time.time() - 2 * cache.STALE_TMP_S
    os.utime(old, (t, t))
    cache.entry_path("rirs", "k", ".npz", tmp_path)
    assert not old.exists() and new.exists()  # a fresh one may belong to a live writer
