"""Shared test fixtures."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# The suite is dominated by XLA compile time (small inputs, many programs): LLVM at -O0
# compiles the same programs about twice as fast on CPU and every test checks results, not
# speed (evals/bench_*.py measure speed at the default level). JAXSSL_TEST_XLA_OPT=1 keeps
# XLA's default optimisation, e.g. to check that both levels pass.
if os.environ.get("JAXSSL_TEST_XLA_OPT", "") in ("", "0"):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_backend_optimization_level=0").strip()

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
