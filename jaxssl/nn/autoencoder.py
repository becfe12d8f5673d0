"""The spectrum auto-encoder: one channel's 255 x 255 log spectrum -> a 256-d embedding in [0, 1].

One namespace over the stage's modules, for ``from jaxssl.nn import autoencoder as ae``:

- :mod:`jaxssl.nn.config` - architectures (``'thesis'``, ``'compact'``, ``'compact-std'``) and
  their multiply-accumulate counts;
- :mod:`jaxssl.nn.model` - the flax model, :class:`AEParams`, ``init``, ``encode``, ``decode``;
- :mod:`jaxssl.nn.loss` - the frequency-weighted reconstruction loss;
- :mod:`jaxssl.nn.training` - ``train`` (Adam, early stopping, the checkpoint cache);
- :mod:`jaxssl.nn.checkpoint` - msgpack checkpoints;
- :mod:`jaxssl.nn.splits` - which samples train the auto-encoder;
- :mod:`jaxssl.nn.environment` - the software and CPU a training ran on.

References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019
(Fig. 2.2, Sec. 2.1).
"""

from jaxssl.nn.checkpoint import from_bytes, load, save, to_bytes
from jaxssl.nn.config import (
    CONFIGS,
    EMBED_DIM,
    GEOMETRY,
    INPUT_NORMS,
    SPECTRUM_SHAPE,
    STANDARD_STD,
    AEConfig,
    config_key,
    macs,
    resolve_config,
)
from jaxssl.nn.environment import training_environment
from jaxssl.nn.loss import freq_weights, weighted_loss
from jaxssl.nn.model import (
    AEParams,
    AutoEncoder,
    decode,
    decode_batch,
    encode,
    encode_batch,
    init,
    normalize_input,
    param_count,
    reconstruct,
)
from jaxssl.nn.splits import select_training, spectra_of, validation_split
from jaxssl.nn.training import DEFAULT_STEPS, make_step, mean_spectrum_loss, train

__all__ = ["AEConfig", "AEParams", "AutoEncoder", "CONFIGS", "GEOMETRY", "init", "train",
           "encode", "decode", "reconstruct", "encode_batch", "decode_batch", "freq_weights",
           "weighted_loss", "macs", "param_count", "save", "load", "to_bytes", "from_bytes",
           "select_training", "spectra_of", "validation_split", "normalize_input",
           "SPECTRUM_SHAPE", "EMBED_DIM", "INPUT_NORMS", "STANDARD_STD", "DEFAULT_STEPS",
           "training_environment", "config_key", "resolve_config", "make_step",
           "mean_spectrum_loss"]
