"""Shared test fixtures."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import pytest  # noqa: E402


@pytest.fixture
def x64():
    """Run the test body with ``jax_enable_x64`` on (exact agreement with references)."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def tmp_cache(tmp_path, monkeypatch):
    """A private, empty jaxssl cache directory (``$JAXSSL_CACHE``)."""
    d = tmp_path / "cache"
    monkeypatch.setenv("JAXSSL_CACHE", str(d))
    return d
