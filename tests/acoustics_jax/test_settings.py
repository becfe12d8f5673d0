"""AcousticsSpec.jax_decay: parsing, validation, and its place in the RIR cache keys."""

import dataclasses

import pytest

from jaxssl.scene import AcousticsSpec
from jaxssl.scene.acoustics import jax_backend as jb
from jaxssl.scene.acoustics.rirs import rir_plan
from jaxssl.scene.scene import load_scene


def _write(tmp_path, decay_line):
    src = open("scenes/test_home.toml").read()
    assert "[acoustics]" in src
    text = src.replace("[acoustics]", "[acoustics]\n" + decay_line, 1)
    p = tmp_path / "home.toml"
    p.write_text(text)
    return p


def test_jax_decay_default_parsed_and_validated(tmp_path):
    assert AcousticsSpec().jax_decay == jb.DEFAULT_DECAY == "directional"
    sc = load_scene(_write(tmp_path, 'jax_decay = "fitzroy"'))
    assert sc.acoustics.jax_decay == "fitzroy"
    with pytest.raises(ValueError, match="acoustics.jax_decay"):
        load_scene(_write(tmp_path, 'jax_decay = "sabine"'))
    with pytest.raises(ValueError, match="jax_decay"):
        AcousticsSpec(jax_decay="exp")
    with pytest.raises(ValueError, match="settings.jax_decay"):
        jb.tail_decay({"jax_decay": "exp"})
    assert jb.tail_decay(None) == jb.tail_decay({}) == "directional"


def test_cache_key_follows_jax_decay_not_pyroomacoustics():
    sc = load_scene("scenes/test_home.toml")
    other = dataclasses.replace(sc, acoustics=dataclasses.replace(sc.acoustics,
                                                                  jax_decay="fitzroy"))
    kj, kj2 = (rir_plan(s, backend="jax") for s in (sc, other))
    assert kj["key"] != kj2["key"]
    assert kj["version"].startswith(jb.VERSION)
    kp, kp2 = (rir_plan(s, backend="pyroomacoustics")["key"] for s in (sc, other))
    assert kp == kp2  # pyroomacoustics' RIRs do not depend on it: cache entries stay valid
