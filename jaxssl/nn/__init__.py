"""The spectrum auto-encoder (flax + optax): 255 x 255 log spectra -> 256-d embeddings in [0, 1],
and its linear reference (PCA)."""

from jaxssl.nn import autoencoder, pca
from jaxssl.nn.autoencoder import (
    CONFIGS,
    AEConfig,
    AEParams,
    decode,
    encode,
    freq_weights,
    init,
    load,
    macs,
    normalize_input,
    param_count,
    reconstruct,
    save,
    select_training,
    spectra_of,
    train,
    weighted_loss,
)

__all__ = ["autoencoder", "pca", "AEConfig", "AEParams", "CONFIGS", "init", "train", "encode", "decode",
           "reconstruct", "freq_weights", "weighted_loss", "macs", "param_count", "save", "load",
           "select_training", "spectra_of", "normalize_input"]
