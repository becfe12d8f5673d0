"""Huge counts and impossible cross-key combinations are refused when the spec loads."""

from pathlib import Path

import pytest

from jaxssl import limits
from jaxssl.eval import SpecError, spec_from_dict

ROOT = Path(__file__).resolve().parents[2]


def _spec(**top):
    return {"scene": str(ROOT / "scenes" / "test_home.toml"),
            "arms": [{"name": "a", "features": ["gcc"], "learner": "haram"}], **top}


@pytest.mark.parametrize("d, key", [
    (_spec(orderings=10**9), "orderings"),
    (_spec(orderings=10**6, n_stream=10**4), "orderings"),
    (_spec(stats={"n_boot": 10**9}), "stats.n_boot"),
])
def test_huge_counts_are_refused_at_load_with_key_and_estimate(d, key):
    with pytest.raises(SpecError, match=f"{key}: .*needs about [0-9.e+]+ GiB, over the limit"):
        spec_from_dict(d, path="big.toml")


def test_estimate_follows_the_limit(monkeypatch):
    # 1000 orderings x 100 steps x 1 home x (4 + 32 x 1 arm) bytes = 3.6e6 bytes
    monkeypatch.setenv("JAXSSL_MAX_BYTES", str(3_600_000))
    assert spec_from_dict(_spec(orderings=1000, stats={"n_boot": 10}), path="s.toml").orderings \
        == 1000
    monkeypatch.setenv("JAXSSL_MAX_BYTES", str(3_599_999))
    with pytest.raises(SpecError, match="orderings: .*n_stream unset: 100 assumed"):
        spec_from_dict(_spec(orderings=1000, stats={"n_boot": 10}), path="s.toml")
    assert limits.memory_limit() == 3_599_999
    monkeypatch.setenv("JAXSSL_MAX_BYTES", "lots")
    with pytest.raises(ValueError, match="JAXSSL_MAX_BYTES"):
        limits.memory_limit()


def test_defaults_pass():
    s = spec_from_dict(_spec(), path="s.toml")
    assert s.orderings == 100 and s.stats.n_boot == 2000


def test_n_stream_below_block_is_refused_at_load():
    with pytest.raises(SpecError, match="s.toml: n_stream: expected >= stats.block \\(10\\)"):
        spec_from_dict(_spec(n_stream=5), path="s.toml")
    assert spec_from_dict(_spec(n_stream=5, stats={"block": 5}), path="s.toml").n_stream == 5


def test_huge_samples_per_spot_is_refused_at_scene_load():
    import tomllib

    from jaxssl.scene import SceneError
    from jaxssl.scene.scene import scene_from_spec

    d = tomllib.loads((ROOT / "scenes" / "test_home.toml").read_text())
    with pytest.raises(SceneError, match="key 'samples_per_spot': .*needs about .* GiB"):
        scene_from_spec({**d, "samples_per_spot": 10**9}, path=ROOT / "scenes" / "x.toml")
    assert scene_from_spec({**d, "samples_per_spot": 2},
                           path=ROOT / "scenes" / "x.toml").samples_per_spot == 2
