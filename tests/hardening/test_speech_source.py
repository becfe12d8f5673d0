"""A clip folder that gives no usable clip is an error (or an explicit, warned fallback)."""

from types import SimpleNamespace

import numpy as np
import pytest
import scipy.io.wavfile

from jaxssl.scene.sources import clip_problem, draw_speech, synthetic_wake_word

FS = 16000


def _spec(source, **kw):
    return SimpleNamespace(source=str(source), segment_s=0.5, level_db=(-6.0, 0.0),
                           vad_aggressiveness=3, **kw)


def _speech(n_pad=1600):
    w = synthetic_wake_word(np.random.default_rng(0), FS)
    return np.concatenate([np.zeros(n_pad), w, w])


def _write(path, x):
    scipy.io.wavfile.write(path, FS, (0.5 * np.asarray(x) * 32767).astype(np.int16))


BAD = {
    "silent.wav": (np.zeros(FS), "silent"),
    "empty.wav": (np.zeros(0), "0 frames"),
    "short.wav": (_speech(0)[: FS // 4], "shorter than the excerpt"),
    "stereo.wav": (np.stack([np.zeros(2 * FS), np.resize(_speech(), 2 * FS)], 1), "silent"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_pinned_unusable_clip_is_an_error_naming_file_and_reason(tmp_path, name):
    x, why = BAD[name]
    _write(tmp_path / name, x)
    _write(tmp_path / "good.wav", _speech())
    spec = _spec(tmp_path, clip=name, excerpt="first", fallback="synthetic")
    with pytest.raises(ValueError, match=f"speech.clip: .*{name} cannot be used: .*{why}"):
        draw_speech(np.random.default_rng(0), spec, FS)
    # the good clip in the same folder works when pinned
    _, info = draw_speech(np.random.default_rng(0), _spec(tmp_path, clip="good.wav"), FS)
    assert info["clip"] == "good.wav"


def test_folder_without_usable_clip_is_an_error_unless_fallback(tmp_path):
    for name, (x, _) in BAD.items():
        _write(tmp_path / name, x)
    with pytest.raises(ValueError, match="no usable clip in .*silent.wav: it is silent.*"
                                         "speech.fallback"):
        draw_speech(np.random.default_rng(0), _spec(tmp_path), FS)
    with pytest.warns(UserWarning, match="no usable clip .*synthetic"):
        sig, info = draw_speech(np.random.default_rng(0), _spec(tmp_path, fallback="synthetic"),
                                FS)
    assert info["clip"] == "synthetic" and np.abs(sig).max() > 0


def test_unusable_clips_are_skipped_when_a_usable_one_exists(tmp_path):
    _write(tmp_path / "silent.wav", np.zeros(FS))
    _write(tmp_path / "good.wav", _speech())
    clips = {draw_speech(np.random.default_rng(k), _spec(tmp_path), FS)[1]["clip"]
             for k in range(6)}
    assert clips == {"good.wav"}
    assert clip_problem(tmp_path, FS, 0, int(0.6 * FS)) == ""  # good.wav sorts first


def test_truncated_wav_header_names_the_file(tmp_path):
    _write(tmp_path / "cut.wav", _speech())
    data = (tmp_path / "cut.wav").read_bytes()
    (tmp_path / "cut.wav").write_bytes(data[:30])
    with pytest.raises(ValueError, match="cannot read .*cut.wav"):
        draw_speech(np.random.default_rng(0), _spec(tmp_path), FS)


def test_fallback_is_a_checked_scene_key():
    from jaxssl.scene.checks import SpecContext, spec_from_table
    from jaxssl.scene.spec import SceneError, SpeechSpec

    ctx = SpecContext("s.toml")
    assert spec_from_table(ctx, SpeechSpec, {"fallback": "synthetic"}, "speech").fallback \
        == "synthetic"
    assert SpeechSpec().fallback == "error"
    with pytest.raises(SceneError, match="s.toml: key 'speech.fallback'"):
        spec_from_table(ctx, SpeechSpec, {"fallback": "maybe"}, "speech")
