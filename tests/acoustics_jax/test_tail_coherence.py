"""Tail coherence of the JAX backend: the diffuse-field sinc between mics (default) or
independent noise per mic, as pyroomacoustics draws each (mic, source) tail
(``room.py`` ``compute_rir`` -> ``simulation/rt.py`` per pair)."""

import dataclasses

import numpy as np
import pytest
from scipy import signal

from jaxssl.acoustics import jax_backend as jb
from jaxssl.scene import AcousticsSpec

FS = 8000
BOX = np.array([[0, 0], [5, 0], [5, 4], [0, 4]], float)
D = 0.05  # mic spacing (m)
MIC = np.array([[1.2, 3.0, 1.3], [1.2 + D, 3.0, 1.3]])
SRC = np.array([[3.6, 1.2, 1.5]])
SET = {"ism_order": 1, "ray_tracing": True, "air_absorption": False, "rir_max_len_s": 0.5}


def _render(**kw):
    return np.asarray(jb.render(BOX, 2.7, [0.15] * 4, 0.15, 0.15, MIC, SRC, fs=FS,
                                settings=SET, highpass=False, **kw), np.float64)[0]


def _low_corr(h, f_hi=300.0, t0=0.08):
    """Zero-lag correlation of the two mics' late parts (after t0), low-passed at f_hi."""
    sos = signal.butter(6, f_hi, fs=FS, output="sos")
    x = signal.sosfiltfilt(sos, h[:, int(t0 * FS):], axis=-1)
    return float(np.sum(x[0] * x[1]) / np.sqrt(np.sum(x[0] ** 2) * np.sum(x[1] ** 2)))


@pytest.fixture(scope="module")
def rirs():
    return {c: _render(tail_coherence=c) for c in ("diffuse", "independent")}, _render()


def test_default_is_the_diffuse_sinc(rirs):
    both, default = rirs
    np.testing.assert_array_equal(default, both["diffuse"])
    # below 300 Hz at 5 cm the diffuse-field coherence sinc(2 f d / c) is above 0.98
    assert np.sinc(2 * 300 * D / 343.0) > 0.98
    assert _low_corr(both["diffuse"]) > 0.85


def test_independent_tail_is_uncorrelated_with_the_same_level(rirs):
    both, _ = rirs
    assert abs(_low_corr(both["independent"])) < 0.3
    late = int(0.08 * FS)
    e = {c: np.sum(h[:, late:] ** 2, axis=-1) for c, h in both.items()}
    np.testing.assert_allclose(10 * np.log10(e["independent"] / e["diffuse"]), 0.0, atol=1.5)
    # the early part (direct sound and first reflections) does not change
    onset = int(np.hypot(*(SRC[0, :2] - MIC[0, :2])) / 343.0 * FS)
    np.testing.assert_array_equal(both["independent"][:, :onset], both["diffuse"][:, :onset])


def test_setting_parsed_validated_and_keyed_only_when_independent():
    from jaxssl.acoustics.backends import cache_settings as _settings_canon
    from jaxssl.acoustics.rirs import rir_plan
    from jaxssl.acoustics.settings import tail_coherence
    from jaxssl.scene.scene import load_scene

    assert AcousticsSpec().jax_tail_coherence == "diffuse"
    with pytest.raises(ValueError, match="acoustics.jax_tail_coherence"):
        AcousticsSpec(jax_tail_coherence="pink")
    with pytest.raises(ValueError, match="tail_coherence"):
        jb.make_config(fs=FS, n_walls=4, n_bands=1, n_taps=256, tail_coherence="pink")
    assert tail_coherence(None) == tail_coherence({}) == "diffuse"
    base = load_scene("scenes/test_home.toml")
    assert "jax_tail_coherence" not in _settings_canon(base.acoustics, "jax", base)
    ind = dataclasses.replace(base, acoustics=dataclasses.replace(
        base.acoustics, jax_tail_coherence="independent"))
    assert rir_plan(ind, backend="jax")["key"] != rir_plan(base, backend="jax")["key"]
    assert rir_plan(ind, backend="pyroomacoustics")["key"] == \
        rir_plan(base, backend="pyroomacoustics")["key"]
    settings = dict(SET, jax_tail_coherence="independent")
    h = np.asarray(jb.render(BOX, 2.7, [0.15] * 4, 0.15, 0.15, MIC, SRC, fs=FS,
                             settings=settings, highpass=False), np.float64)[0]
    np.testing.assert_array_equal(h, _render(tail_coherence="independent"))
