import dataclasses
import os

import numpy as np
import pytest

from jaxssl import cache


@dataclasses.dataclass(frozen=True)
class _Cfg:
    a: float
    b: tuple


def test_hash_key_stable_and_sensitive():
    k1 = cache.hash_key(_Cfg(0.1, (1, 2)), np.arange(5))
    assert k1 == cache.hash_key(_Cfg(0.1, (1, 2)), np.arange(5))
    assert k1 != cache.hash_key(_Cfg(0.1 + 1e-12, (1, 2)), np.arange(5))
    assert k1 != cache.hash_key(_Cfg(0.1, (1, 2)), np.arange(5).astype(np.int32))
    assert k1 != cache.hash_key(_Cfg(0.1, (1, 3)), np.arange(5))
    assert len(k1) == 20


def test_cache_root_precedence(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXSSL_CACHE", str(tmp_path / "env"))
    assert cache.cache_root() == tmp_path / "env"
    assert cache.cache_root(tmp_path / "arg") == tmp_path / "arg"
    monkeypatch.delenv("JAXSSL_CACHE")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.cache_root() == tmp_path / "home" / ".cache" / "jaxssl"


def test_atomic_write_leaves_no_partial_file(tmp_path, monkeypatch):
    target = tmp_path / "x.npz"
    cache.save_npz(target, a=np.arange(3))

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        cache.save_npz(target, a=np.arange(10))
    monkeypatch.undo()
    np.testing.assert_array_equal(cache.load_npz(target)["a"], np.arange(3))
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]
