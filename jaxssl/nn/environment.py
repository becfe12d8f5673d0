"""What besides its inputs decides a training's floating-point result: the software and the CPU.

XLA:CPU compiles for the host's instruction set, so the same seed and data give different
auto-encoder weights under ``--xla_cpu_max_isa=AVX`` than under the host's AVX2/AVX-512
(``evals/diag_ae_repro.py``); a run records this next to its results.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata

import jax
import numpy as np

__all__ = ["training_environment", "cpu_model", "cpu_simd"]


def cpu_model() -> str:
    """The CPU's model name (Linux ``/proc/cpuinfo``; else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cpu_simd() -> list[str]:
    """The host's x86 SIMD flags that change XLA:CPU's generated code (Linux /proc/cpuinfo)."""
    want = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512_bf16", "amx_tile")
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    have = set(line.split(":", 1)[1].split())
                    return [w for w in want if w in have]
    except OSError:
        pass
    return []


def _version(dist):
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def training_environment() -> dict:
    """Library versions, the CPU model and SIMD flags, ``XLA_FLAGS``, the JAX backend.

    Returns:
      dict of strings / lists (JSON-serialisable).
    """
    return {"jax": jax.__version__, "jaxlib": _version("jaxlib"), "flax": _version("flax"),
            "optax": _version("optax"), "numpy": np.__version__,
            "python": platform.python_version(), "backend": jax.default_backend(),
            "cpu": cpu_model(), "cpu_simd": cpu_simd(), "nproc": os.cpu_count(),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}
