"""WebRTC VAD onset detection and the wake-word cut."""

import numpy as np
import pytest
import scipy.io.wavfile

from jaxssl.scene.sources import SPEECH_DIR, synthetic_wake_word
from jaxssl.signal.vad import NoSpeechError, speech_onset, vad_frames, vad_segment


def _arctic(fs=16000):
    rate, x = scipy.io.wavfile.read(SPEECH_DIR / "cmu_arctic_us_aew_a0001.wav")
    x = x.astype(np.float64) / 32768
    # trim the clip's own leading silence: first 5 ms frame within 30 dB of the peak frame
    fr = x[: len(x) // 80 * 80].reshape(-1, 80)
    e = (fr**2).mean(1)
    start = np.flatnonzero(e > 1e-3 * e.max())[0] * 80
    return x[start:] * (0.3 / np.abs(x).max())


@pytest.mark.parametrize("source", ["arctic", "synthetic"])
@pytest.mark.parametrize("aggressiveness", [2, 3])
def test_onset_after_300ms_silence_within_40ms(source, aggressiveness):
    fs = 16000
    speech = _arctic() if source == "arctic" else 0.3 * synthetic_wake_word(
        np.random.default_rng(2), fs)
    x = np.concatenate([np.zeros(int(0.3 * fs)), speech])
    x += 1e-4 * np.random.default_rng(0).standard_normal(len(x))  # a quiet room
    t = speech_onset(x, fs, aggressiveness=aggressiveness)
    assert t is not None and abs(t - 0.3) <= 0.04
    cut, start = vad_segment(x, fs, 0.5, aggressiveness=aggressiveness)
    assert cut.shape == (8000,) and start == round(t * fs)
    assert np.array_equal(cut, x[start : start + 8000])


@pytest.mark.parametrize("fs", [8000, 32000, 48000, 22050])
def test_other_rates(fs):
    w = 0.3 * synthetic_wake_word(np.random.default_rng(1), fs)
    x = np.concatenate([np.zeros(int(0.3 * fs)), w])
    assert abs(speech_onset(x, fs, aggressiveness=3) - 0.3) <= 0.04


def test_all_silence_rejected_with_clear_message():
    with pytest.raises(NoSpeechError, match=r"no speech in 1\.000 s"):
        vad_segment(np.zeros(16000), 16000, name="sample 7")
    with pytest.raises(ValueError, match="sample 7"):  # NoSpeechError is a ValueError
        vad_segment(1e-3 * np.random.default_rng(0).standard_normal((2, 16000)), 16000,
                    name="sample 7")
    assert not vad_frames(np.zeros(4800), 48000).any()


def test_multichannel_cut_and_padding():
    fs = 16000
    w = 0.3 * synthetic_wake_word(np.random.default_rng(3), fs)[: int(0.3 * fs)]
    x = np.stack([np.concatenate([np.zeros(4800), w]), np.concatenate([np.zeros(4800), -w])])
    cut, start = vad_segment(x, fs, 0.5)
    assert cut.shape == (2, 8000) and np.array_equal(cut[0], -cut[1])
    assert np.all(cut[:, x.shape[1] - start :] == 0)  # zero-padded past the end


def test_bad_arguments():
    with pytest.raises(ValueError, match="aggressiveness"):
        vad_frames(np.zeros(1600), 16000, aggressiveness=4)
    with pytest.raises(ValueError, match="frame_ms"):
        vad_frames(np.zeros(1600), 16000, frame_ms=25)
    with pytest.raises(ValueError, match="x"):
        vad_frames(np.full(1600, np.nan), 16000)
