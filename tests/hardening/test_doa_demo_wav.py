"""``jaxssl doa-demo --wav FILE``: a bad file is one line naming it and what was expected
(exit 2, no traceback); a good one is read as scipy reads it."""

import numpy as np
import pytest
import scipy.io.wavfile
import scipy.signal

from jaxssl.cli import main
from jaxssl.doa.demo import MIN_CLIP_S, read_clip

FS = 16000


def _speechlike(n, fs=FS, seed=0):
    t = np.arange(n) / fs
    noise = np.random.default_rng(seed).standard_normal(n)
    return 0.3 * np.sin(2 * np.pi * 440 * t) * (1 + 0.1 * noise)


def _wav(path, x, fs=FS):
    scipy.io.wavfile.write(path, fs, x)
    return path


def _bad_files(d):
    good = _wav(d / "good.wav", (_speechlike(FS // 2) * 32767).astype(np.int16))
    (d / "folder.wav").mkdir()
    (d / "notes.wav").write_text("this is not audio\n" * 20)
    (d / "cut.wav").write_bytes(good.read_bytes()[:30])  # a header cut short
    stereo = np.stack([_speechlike(FS // 2), _speechlike(FS // 2, seed=1)], 1)
    return {
        "missing.wav": ("no such file; expected a mono (1-channel) PCM or float WAV", None),
        "folder.wav": ("not a file; expected a mono", None),
        "notes.wav": ("not a readable WAV file", None),
        "cut.wav": ("not a readable WAV file", None),
        "stereo.wav": ("has 2 channels; expected a mono (1-channel)",
                       (stereo * 32767).astype(np.int16)),
        "short.wav": ("is 0.050 s long; expected at least 0.1 s",
                      (_speechlike(FS // 20) * 32767).astype(np.int16)),
        "empty.wav": ("has no audio frames", np.zeros(0, np.int16)),
        "nan.wav": ("4 non-finite sample(s) (NaN or inf); expected finite audio",
                    np.where(np.arange(FS) % 5000 == 7, np.nan, _speechlike(FS))
                    .astype(np.float32)),
        "inf.wav": ("1 non-finite sample(s)",
                    np.where(np.arange(FS) == 9, np.inf, _speechlike(FS)).astype(np.float32)),
        "silent.wav": ("is silent (every sample is zero)", np.zeros(FS, np.int16)),
    }


def test_every_bad_wav_is_one_line_naming_the_file(tmp_path, capsys):
    for name, (msg, data) in _bad_files(tmp_path).items():
        f = tmp_path / name
        if data is not None:
            _wav(f, data)
        rc = main(["doa-demo", "--wav", str(f)])
        err = capsys.readouterr().err
        assert rc == 2, (name, err)
        assert err.startswith(f"jaxssl doa-demo: error: {f}: "), (name, err)
        assert msg in err, (name, err)
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (name, err)


def test_read_clip_raises_the_same_errors_for_the_library(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.wav: no such file"):
        read_clip(tmp_path / "missing.wav")
    f = _wav(tmp_path / "s.wav", np.zeros((FS, 3), np.int16) + 5)
    with pytest.raises(ValueError, match=r"s\.wav: has 3 channels"):
        read_clip(f)


def test_duration_below_the_shortest_clip_is_refused(capsys):
    assert main(["doa-demo", "--duration", "0.01"]) == 2
    assert f"--duration: expected at least {MIN_CLIP_S} s, got 0.01" in capsys.readouterr().err


def test_good_clips_match_scipy(tmp_path):
    x = _speechlike(FS // 2)
    i16 = (x * 32767).astype(np.int16)
    np.testing.assert_array_equal(read_clip(_wav(tmp_path / "a.wav", i16)), i16 / 32767.0)
    col = _wav(tmp_path / "col.wav", i16[:, None])  # one channel stored as [n, 1]
    np.testing.assert_array_equal(read_clip(col), i16 / 32767.0)
    u8 = np.round(x * 127 + 128).astype(np.uint8)  # 8-bit WAV: unsigned around 128
    got = read_clip(_wav(tmp_path / "u8.wav", u8))
    np.testing.assert_allclose(got, (u8.astype(float) - 128) / 128, rtol=0, atol=0)
    assert abs(got.mean()) < 0.01  # centred, not offset by +1
    f32 = x.astype(np.float32)
    got = read_clip(_wav(tmp_path / "f.wav", f32, fs=48000), fs=FS)  # resampled to 16 kHz
    np.testing.assert_allclose(got, scipy.signal.resample_poly(f32.astype(float), 1, 3),
                               rtol=1e-12, atol=1e-12)
    assert len(got) == -(-len(x) // 3)
