"""Fixtures shared by the scene tests."""

import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"


@pytest.fixture(scope="session")
def test_home():
    from jaxssl.scene import load_scene

    return load_scene(SCENES / "test_home.toml")


@pytest.fixture(scope="session")
def thesis_lab():
    from jaxssl.scene import load_scene

    return load_scene(SCENES / "thesis_lab.toml")


@pytest.fixture
def home_spec():
    """A fresh, mutable parsed copy of scenes/test_home.toml."""
    return tomllib.loads((SCENES / "test_home.toml").read_text())
