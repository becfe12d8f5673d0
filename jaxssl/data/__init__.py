"""Sample banks: a scene's recordings turned into labelled features, cached on disk.

``build_bank(scene, features, *, jobs, cache_dir) -> SampleBank`` (shapes, dtypes and the
quantisation in :mod:`jaxssl.data.bank`); ``stack_banks`` stacks layouts for vmapped
experiments. The ``jaxssl build-bank`` command is in :mod:`jaxssl.data.cli`.
"""

from jaxssl.data.bank import (
    DEFAULT_FEATURES,
    FEATURES,
    SampleBank,
    StackedBank,
    bank_path,
    build_bank,
    feature_params,
    load_bank,
    mix_sample,
    stack_banks,
)
from jaxssl.data.many import build_banks

__all__ = [
    "DEFAULT_FEATURES",
    "FEATURES",
    "SampleBank",
    "StackedBank",
    "bank_path",
    "build_bank",
    "build_banks",
    "feature_params",
    "load_bank",
    "mix_sample",
    "stack_banks",
]
