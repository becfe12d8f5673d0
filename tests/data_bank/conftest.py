"""A cheap version of scenes/test_home.toml for the bank tests."""

import dataclasses
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def small_scene(n_samples=None, samples_per_spot=1, **acoustics):
    """test_home with one sample per spot (6 samples, 3 rooms) and cheap acoustics: ISM
    order 1 + 300 rays, 0.15 s RIRs (overridable)."""
    from jaxssl.scene import load_scene

    s = load_scene(ROOT / "scenes" / "test_home.toml")
    a = {"ism_order": 1, "ray_tracing": True, "n_rays": 300, "rir_max_len_s": 0.15, **acoustics}
    s = dataclasses.replace(s, acoustics=dataclasses.replace(s.acoustics, **a),
                            samples_per_spot=samples_per_spot,
                            n_samples=samples_per_spot * len(s.spots))
    return s if n_samples is None else dataclasses.replace(s, n_samples=n_samples)


@pytest.fixture(scope="session")
def make_scene():
    """``make_scene(**acoustics_overrides) -> Scene``."""
    return small_scene


@pytest.fixture(scope="session")
def scene():
    """Image sources only (fast): for the RIR-cache tests."""
    return small_scene(ray_tracing=False)
