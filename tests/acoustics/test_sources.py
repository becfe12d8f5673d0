"""Speech sources: clips, resampling, per-sample draws, the synthetic wake word."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.io.wavfile
from scipy.signal import resample_poly

from jaxssl.scene.sources import (
    LEAD_S,
    NOMINAL_RMS,
    SPEECH_DIR,
    TAIL_S,
    draw_speech,
    load_clips,
    synthetic_wake_word,
)


def _spec(source="arctic", level=(-6.0, 0.0)):
    return SimpleNamespace(source=source, segment_s=0.5, level_db=level, vad_aggressiveness=3)


def test_bundled_clips_load_and_resample_like_scipy():
    files, clips = load_clips(SPEECH_DIR, 48000)
    assert len(files) >= 2 and (SPEECH_DIR / "ATTRIBUTION.md").is_file()
    rate, raw = scipy.io.wavfile.read(files[0])
    assert rate == 16000
    ref = resample_poly(raw.astype(np.float64) / 32767, 3, 1)
    assert np.allclose(clips[0], ref, atol=1e-12)


def test_draw_speech_deterministic_level_and_layout():
    fs = 16000
    a, ia = draw_speech(np.random.default_rng(7), _spec(), fs)
    b, ib = draw_speech(np.random.default_rng(7), _spec(), fs)
    assert np.array_equal(a, b) and ia == ib
    lead = round(LEAD_S * fs)
    assert ia["onset"] == lead and np.all(a[:lead] == 0)
    assert len(a) == lead + round((0.5 + TAIL_S) * fs)
    rms = np.sqrt(np.mean(a[lead:] ** 2))
    assert rms == pytest.approx(NOMINAL_RMS * 10 ** (ia["level_db"] / 20), rel=1e-9)
    assert -6.0 <= ia["level_db"] <= 0.0 and ia["clip"].endswith(".wav")
    draws = {draw_speech(np.random.default_rng(k), _spec(), fs)[1]["clip"] for k in range(12)}
    assert len(draws) > 1  # clips vary with the key


def test_user_directory_of_wavs(tmp_path):
    fs = 22050
    w = synthetic_wake_word(np.random.default_rng(0), fs)
    x = np.concatenate([np.zeros(2205), w, w])
    scipy.io.wavfile.write(tmp_path / "mine.wav", fs, (0.5 * x * 32767).astype(np.int16))
    scene_file = tmp_path / "scene.toml"
    sig, info = draw_speech(np.random.default_rng(0), _spec("."), 16000, scene_path=scene_file)
    assert info["clip"] == "mine.wav" and len(sig) > 0
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError, match="no \\*.wav"):
        draw_speech(np.random.default_rng(0), _spec(str(empty)), 16000)


def test_synthetic_wake_word_speaker_dependent_formants():
    fs = 16000
    lo = synthetic_wake_word(np.random.default_rng(1), fs,
                             speaker={"f0": 110.0, "formant_scale": 0.85})
    hi = synthetic_wake_word(np.random.default_rng(1), fs,
                             speaker={"f0": 110.0, "formant_scale": 1.25})
    assert np.max(np.abs(lo)) == pytest.approx(1.0)

    def centroid(x):
        s = np.abs(np.fft.rfft(x)) ** 2
        f = np.fft.rfftfreq(len(x), 1 / fs)
        return (f * s).sum() / s.sum()

    assert centroid(hi) > 1.2 * centroid(lo)
    # f0: the autocorrelation peak of a voiced stretch sits at the pitch period
    seg = lo[800:2400]
    r = np.correlate(seg, seg, "full")[len(seg) - 1 :]
    period = np.argmax(r[60:300]) + 60
    assert abs(fs / period - 110) < 15
    a = synthetic_wake_word(np.random.default_rng(4), fs)
    b = synthetic_wake_word(np.random.default_rng(4), fs)
    assert np.array_equal(a, b) and 0.4 < len(a) / fs < 1.0


def test_synthetic_source_is_the_fallback():
    sig, info = draw_speech(np.random.default_rng(0), _spec("synthetic"), 16000)
    assert info["clip"] == "synthetic" and np.abs(sig).max() > 0


def test_pinned_clip_first_onset_is_the_same_wake_word_every_sample():
    fs = 16000
    spec = SimpleNamespace(**vars(_spec()), clip="cmu_arctic_us_aew_a0001.wav", excerpt="first")
    draws = [draw_speech(np.random.default_rng(k), spec, fs) for k in range(6)]
    lead = round(LEAD_S * fs)
    assert {d[1]["clip"] for d in draws} == {"cmu_arctic_us_aew_a0001.wav"}
    assert len({d[1]["start"] for d in draws}) == 1
    # same word, only the level differs: unit-RMS excerpts are identical
    unit = [d[0][lead:] / np.sqrt(np.mean(d[0][lead:] ** 2)) for d in draws]
    for u in unit[1:]:
        np.testing.assert_allclose(u, unit[0], atol=1e-12)
    assert len({round(d[1]["level_db"], 9) for d in draws}) == 6
    bad = SimpleNamespace(**vars(_spec()), clip="nope.wav", excerpt="first")
    with pytest.raises(FileNotFoundError, match="speech.clip: 'nope.wav'"):
        draw_speech(np.random.default_rng(0), bad, fs)
