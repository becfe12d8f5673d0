"""The bank key follows the clips' content: a wav edited in place is a cache miss."""

import dataclasses
import hashlib
import os
from pathlib import Path

import numpy as np
import scipy.io.wavfile

from jaxssl import cache
from jaxssl.data import bank_path

ROOT = Path(__file__).resolve().parents[2]


def _scene(folder):
    from jaxssl.scene import load_scene

    s = load_scene(ROOT / "scenes" / "test_home.toml")
    return dataclasses.replace(s, speech=dataclasses.replace(s.speech, source=str(folder)))


def test_wav_edited_in_place_same_size_is_a_miss(tmp_path):
    folder = tmp_path / "clips"
    folder.mkdir()
    wav = folder / "a.wav"
    x = np.random.default_rng(0).integers(-3000, 3000, 8000).astype(np.int16)
    scipy.io.wavfile.write(wav, 16000, x)
    scene = _scene(folder)
    before = bank_path(scene, cache_dir=tmp_path / "c")
    assert bank_path(scene, cache_dir=tmp_path / "c") == before  # stable
    size = wav.stat().st_size
    scipy.io.wavfile.write(wav, 16000, x[::-1].copy())  # same name, same size, new content
    assert wav.stat().st_size == size
    assert bank_path(scene, cache_dir=tmp_path / "c") != before
    scipy.io.wavfile.write(wav, 16000, x)  # content restored: the original key again
    assert bank_path(scene, cache_dir=tmp_path / "c") == before


def test_file_digest_is_sha256_of_bytes_and_follows_edits(tmp_path):
    f = tmp_path / "x.bin"
    f.write_bytes(b"abc" * 1000)
    assert cache.file_digest(f) == hashlib.sha256(b"abc" * 1000).hexdigest()
    f.write_bytes(b"abd" * 1000)
    st = f.stat()
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))  # a coarse-mtime disk
    assert cache.file_digest(f) == hashlib.sha256(b"abd" * 1000).hexdigest()
