"""The spectrum auto-encoder: one channel's 255 x 255 log spectrum -> a 256-d embedding in [0, 1].

Two configurations share the input/output size and the 256-d code:

- ``'thesis'``: the thesis encoder, eight VALID convolutions (kernel/stride/channels)
  5x5/2/128, 4x4/2/128, 4x4/2/256, 4x4/2/256, 4x4/2/512, 4x4/2/512, 2x2/2/1024, 1x1/1/256
  (spatial 255->126->62->30->14->6->2->1->1), each followed by BatchNorm and a Leaky-ReLU, and
  a mirrored transposed-convolution decoder ending in a sigmoid. About 1.83 GMAC for the
  encoder and 3.66 GMAC for the whole auto-encoder per spectrum.
- ``'compact'`` (default): the same eight-layer geometry (so the same spatial sizes and
  receptive fields) with 8-16x fewer channels, 8/16/32/32/64/64/128/256: 23.1 MMAC encoder,
  46.3 MMAC auto-encoder, 79x fewer multiply-accumulates than ``'thesis'``. Chosen by measured
  CPU training-step time (16 first-layer channels tripled it) and the held-out comparison against
  ``'thesis'`` recorded in ``evals/BENCHMARKS.md`` (``evals/bench_autoencoder.py --compare``).

- ``'compact-std'``: ``'compact'`` on per-spectrum standardised input (``input_norm``, see
  :func:`normalize_input`). The thesis's min-max scaling takes each spectrum's offset and scale
  from its two most extreme pixels; on the thesis lab that offset varies more between the 16
  channels of one recording than between recordings and dominates per-channel codes
  (``evals/diag_ae_arm.py``).

The last encoder layer is followed by BatchNorm and a sigmoid instead of a Leaky-ReLU, so the
embedding is in [0, 1] by a fixed function of the trained model (the running BatchNorm
statistics and a sigmoid), never by statistics of the batch being encoded.

Spectra are ``[..., 255, 255]`` arrays, rows = frequency bins 0..254 of the 1024-point FFT,
columns = frames (the layout of ``jaxssl.signal.log_spectrum``), float in [0, 1] or uint8
(value / 255).

References: the thesis (seeds/000, Fig. 2.2, Sec. 2.1); Engel et al., "Neural Audio Synthesis of
Musical Notes with WaveNet Autoencoders", ICML 2017 (the frequency-weighted loss); Ioffe &
Szegedy, ICML 2015 (BatchNorm); Radford et al. 2016 (Leaky-ReLU slope 0.2).
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import os
import platform
import time
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import serialization, struct

from jaxssl import cache
from jaxssl._checks import check_choice, check_int, check_positive, is_traced

__all__ = ["AEConfig", "AEParams", "CONFIGS", "init", "train", "encode", "decode", "reconstruct",
           "freq_weights", "weighted_loss", "macs", "param_count", "save", "load",
           "select_training", "spectra_of", "normalize_input", "SPECTRUM_SHAPE", "EMBED_DIM",
           "INPUT_NORMS", "STANDARD_STD", "training_environment"]

SPECTRUM_SHAPE = (255, 255)
EMBED_DIM = 256
INPUT_NORMS = ("minmax", "standardize")
#: Standard deviation of a spectrum after ``input_norm='standardize'`` (about the mean per-channel
#: standard deviation of min-max scaled thesis-lab spectra, 0.16, so that clipping to [0, 1] at
#: 0.5 +- 3.1 sd touches few pixels).
STANDARD_STD = 0.16


@dataclasses.dataclass(frozen=True)
class AEConfig:
    """An auto-encoder architecture.

    Attributes:
      name: label stored with the parameters.
      layers: encoder layers ``(kernel, stride, channels)``, VALID padding; the decoder mirrors
        them with transposed convolutions. The last layer's channels are the code size.
      slope: Leaky-ReLU negative slope (0.2; the original code's ``LeakyReLU(True)`` was 1.0).
      bn_momentum: BatchNorm running-average momentum (flax convention; 0.9 = PyTorch 0.1).
      input_norm: ``'minmax'`` (spectra used as given: the thesis's per-spectrogram min-max) or
        ``'standardize'`` (each spectrum re-scaled to mean 0.5 and standard deviation
        ``STANDARD_STD`` before the auto-encoder sees it, see :func:`normalize_input`). The model
        encodes and reconstructs the normalised spectrum.
    """

    name: str
    layers: tuple[tuple[int, int, int], ...]
    slope: float = 0.2
    bn_momentum: float = 0.9
    input_norm: str = "minmax"

    def spatial_sizes(self, size: int = SPECTRUM_SHAPE[0]) -> tuple[int, ...]:
        """Encoder feature-map sizes, input first (VALID: ``(n - k) // s + 1``)."""
        out = [size]
        for k, s, _ in self.layers:
            out.append((out[-1] - k) // s + 1)
        return tuple(out)

    def to_dict(self) -> dict:
        d = {"name": self.name, "layers": [list(layer) for layer in self.layers],
             "slope": float(self.slope), "bn_momentum": float(self.bn_momentum)}
        if self.input_norm != "minmax":  # keeps hashes / checkpoints of older configs unchanged
            d["input_norm"] = self.input_norm
        return d

    @classmethod
    def from_dict(cls, d: dict) -> AEConfig:
        return cls(name=str(d["name"]), layers=tuple(tuple(int(v) for v in layer)
                                                     for layer in d["layers"]),
                   slope=float(d["slope"]), bn_momentum=float(d["bn_momentum"]),
                   input_norm=str(d.get("input_norm", "minmax")))


_GEOMETRY = ((5, 2), (4, 2), (4, 2), (4, 2), (4, 2), (4, 2), (2, 2), (1, 1))
_COMPACT = tuple((k, s, c) for (k, s), c in zip(_GEOMETRY, (8, 16, 32, 32, 64, 64, 128, 256),
                                                 strict=True))
CONFIGS: dict[str, AEConfig] = {
    "thesis": AEConfig("thesis", tuple((k, s, c) for (k, s), c in
                                       zip(_GEOMETRY, (128, 128, 256, 256, 512, 512, 1024, 256),
                                           strict=True))),
    "compact": AEConfig("compact", _COMPACT),
    # 'compact' on per-spectrum standardised input (evals/diag_ae_arm.py: the min-max scaling's
    # per-channel offset/scale, set by single extreme pixels, otherwise dominates the codes)
    "compact-std": AEConfig("compact-std", _COMPACT, input_norm="standardize"),
}


def _hash_part(cfg: AEConfig) -> dict:
    """The config's cache-key form: what ``jaxssl.cache`` made of an :class:`AEConfig` before
    ``input_norm`` existed, plus ``input_norm`` only when it is not ``'minmax'`` (so checkpoints
    trained before the field was added keep their keys)."""
    d = {"__dc__": "AEConfig", "name": cfg.name, "layers": cfg.layers, "slope": cfg.slope,
         "bn_momentum": cfg.bn_momentum}
    if cfg.input_norm != "minmax":
        d["input_norm"] = cfg.input_norm
    return d


def _config(config) -> AEConfig:
    if isinstance(config, AEConfig):
        cfg = config
    else:
        check_choice("config", config, tuple(CONFIGS))
        cfg = CONFIGS[config]
    check_choice("config.input_norm", cfg.input_norm, INPUT_NORMS)
    sizes = cfg.spatial_sizes()
    if sizes[-1] != 1:
        raise ValueError(f"config {cfg.name!r}: encoder must reduce 255 x 255 to 1 x 1, "
                         f"got spatial sizes {sizes}")
    if cfg.layers[-1][2] != EMBED_DIM:
        raise ValueError(f"config {cfg.name!r}: last layer must have {EMBED_DIM} channels")
    # The transposed-conv decoder reproduces the sizes only if no input row was dropped.
    for (k, s, _), n_in, n_out in zip(cfg.layers, sizes[:-1], sizes[1:], strict=True):
        if (n_out - 1) * s + k != n_in or k < s:
            raise ValueError(f"config {cfg.name!r}: layer (k={k}, s={s}) maps {n_in} -> {n_out}, "
                             "which the mirrored decoder cannot invert exactly")
    return cfg


# ----------------------------------------------------------------------------- the flax module

class _Encoder(nn.Module):
    cfg: AEConfig

    @nn.compact
    def __call__(self, x, train: bool):
        n = len(self.cfg.layers)
        for i, (k, s, c) in enumerate(self.cfg.layers):
            # No conv bias: the BatchNorm that follows has its own offset.
            x = nn.Conv(c, (k, k), strides=(s, s), padding="VALID", use_bias=False,
                        name=f"conv{i}")(x)
            x = nn.BatchNorm(use_running_average=not train, momentum=self.cfg.bn_momentum,
                             name=f"bn{i}")(x)
            x = nn.sigmoid(x) if i == n - 1 else nn.leaky_relu(x, self.cfg.slope)
        return x.reshape(x.shape[:-3] + (x.shape[-1],))


class _Decoder(nn.Module):
    cfg: AEConfig

    @nn.compact
    def __call__(self, z, train: bool):
        x = z.reshape(z.shape[:-1] + (1, 1, z.shape[-1]))
        layers = self.cfg.layers
        for j, i in enumerate(reversed(range(len(layers)))):
            k, s, _ = layers[i]
            c_out = layers[i - 1][2] if i > 0 else 1
            last = i == 0
            x = nn.ConvTranspose(c_out, (k, k), strides=(s, s), padding="VALID", use_bias=last,
                                 name=f"deconv{j}")(x)
            if last:
                x = nn.sigmoid(x)
            else:
                x = nn.BatchNorm(use_running_average=not train, momentum=self.cfg.bn_momentum,
                                 name=f"bn{j}")(x)
                x = nn.leaky_relu(x, self.cfg.slope)
        return x[..., 0]


class _AutoEncoder(nn.Module):
    cfg: AEConfig

    def setup(self):
        self.encoder = _Encoder(self.cfg)
        self.decoder = _Decoder(self.cfg)

    def __call__(self, x, train: bool = False):
        return self.decoder(self.encoder(x, train), train)

    def encode(self, x, train: bool = False):
        return self.encoder(x, train)

    def decode(self, z, train: bool = False):
        return self.decoder(z, train)


@struct.dataclass
class AEParams:
    """Trained auto-encoder state: weights, BatchNorm running statistics and the config.

    A pytree (``config`` is static metadata), so it passes through ``jax.jit``/``jax.vmap``.
    """

    params: Any
    batch_stats: Any
    config: AEConfig = struct.field(pytree_node=False)


# ----------------------------------------------------------------------------- counting

def macs(config="compact") -> dict[str, int]:
    """Multiply-accumulates per 255 x 255 spectrum: ``{'encoder', 'decoder', 'total'}``.

    A conv layer costs ``out_h * out_w * k * k * c_in * c_out``; a transposed conv costs
    ``in_h * in_w * k * k * c_in * c_out`` (each input pixel scatters a k x k x c_out patch).
    BatchNorm and activations are not counted.
    """
    cfg = _config(config)
    sizes = cfg.spatial_sizes()
    enc = dec = 0
    c_in = 1
    for (k, _, c), n_out in zip(cfg.layers, sizes[1:], strict=True):
        enc += n_out * n_out * k * k * c_in * c
        dec += n_out * n_out * k * k * c * c_in  # the mirrored transposed conv, from n_out
        c_in = c
    return {"encoder": enc, "decoder": dec, "total": enc + dec}


def param_count(params: AEParams, *, include_batch_stats: bool = False) -> int:
    """Number of scalars in the trainable parameters (optionally + BatchNorm statistics)."""
    trees = [params.params] + ([params.batch_stats] if include_batch_stats else [])
    return int(sum(np.size(leaf) for t in trees for leaf in jax.tree_util.tree_leaves(t)))


# ----------------------------------------------------------------------------- init / apply

def init(key, config="compact") -> AEParams:
    """Fresh auto-encoder parameters (flax default initialisers) and BatchNorm statistics.

    Args:
      key: a ``jax.random`` key.
      config: ``'compact'``, ``'thesis'`` or an :class:`AEConfig`.
    Returns:
      :class:`AEParams` with ``params``, ``batch_stats`` and ``config``.
    """
    cfg = _config(config)
    # jit: eager flax init runs op by op and costs over a minute on 2 cores.
    variables = jax.jit(
        lambda k: _AutoEncoder(cfg).init(k, jnp.zeros((1, *SPECTRUM_SHAPE, 1), jnp.float32))
    )(key)
    return AEParams(params=variables["params"], batch_stats=variables["batch_stats"], config=cfg)


def _as_float(spectra):
    x = jnp.asarray(spectra)
    if x.dtype == jnp.uint8:
        return x.astype(jnp.float32) / 255.0
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.float32)
    return x


def _standardize(x):
    """Per-spectrum ``clip(0.5 + STANDARD_STD * (x - mean) / sd, 0, 1)`` over the last two axes."""
    mean = jnp.mean(x, axis=(-2, -1), keepdims=True)
    sd = jnp.std(x, axis=(-2, -1), keepdims=True)
    z = jnp.where(sd > 0, (x - mean) / jnp.where(sd > 0, sd, 1.0), 0.0)
    return jnp.clip(0.5 + STANDARD_STD * z, 0.0, 1.0)


def _prep(cfg: AEConfig, x):
    """Float spectra -> what the model sees (``cfg.input_norm``)."""
    return _standardize(x) if cfg.input_norm == "standardize" else x


def normalize_input(config, spectra):
    """The spectra as the auto-encoder of ``config`` sees (and reconstructs) them.

    ``'minmax'``: unchanged (float in [0, 1]). ``'standardize'``: each spectrum separately,
    ``clip(0.5 + STANDARD_STD * (x - mean(x)) / std(x), 0, 1)`` (a constant spectrum -> 0.5), a
    fixed function of that spectrum alone, so a sample's code never depends on other samples.
    Removes the per-spectrum offset and scale that min-max scaling takes from the two most
    extreme pixels (on the thesis lab they vary more between the 16 channels of one recording
    than between recordings).

    Args:
      config: a config name, :class:`AEConfig` or :class:`AEParams`.
      spectra: ``[..., 255, 255]`` float in [0, 1] or uint8 (value / 255).
    Returns:
      float ``[..., 255, 255]`` in [0, 1].
    """
    cfg = config.config if isinstance(config, AEParams) else _config(config)
    _check_spectra("spectra", spectra)
    return _prep(cfg, _as_float(spectra))


def _check_spectra(name, spectra):
    shape = tuple(np.shape(spectra))
    if len(shape) < 2 or shape[-2:] != SPECTRUM_SHAPE:
        raise ValueError(f"{name}: expected shape [..., 255, 255], got {list(shape)}")
    dt = np.dtype(spectra.dtype if hasattr(spectra, "dtype") else np.asarray(spectra).dtype)
    if not (dt == np.uint8 or np.issubdtype(dt, np.floating)):
        raise ValueError(f"{name}: expected float in [0, 1] or uint8, got dtype {dt}")


def _variables(p: AEParams):
    return {"params": p.params, "batch_stats": p.batch_stats}


@jax.jit
def _encode_flat(p: AEParams, x):
    x = _prep(p.config, x)
    return _AutoEncoder(p.config).apply(_variables(p), x[..., None], method="encode")


@jax.jit
def _decode_flat(p: AEParams, z):
    return _AutoEncoder(p.config).apply(_variables(p), z, method="decode")


_CHUNK = 64


def _chunked(fn, p, x, lead, out_tail):
    """Apply ``fn`` to ``x [n, ...]`` in fixed-size chunks (bounded memory, one compile)."""
    n = x.shape[0]
    if is_traced(x):
        return fn(p, x).reshape(lead + out_tail)
    if n <= _CHUNK:  # pad to a power of two: few distinct compiled shapes
        m = 1 << max(n - 1, 0).bit_length()
        if m > n:
            x = jnp.concatenate([x, jnp.zeros((m - n,) + x.shape[1:], x.dtype)])
        return fn(p, x)[:n].reshape(lead + out_tail)
    outs = []
    for start in range(0, n, _CHUNK):
        part = x[start:start + _CHUNK]
        m = part.shape[0]
        if m < _CHUNK:  # pad so that every call has the compiled shape
            part = jnp.concatenate([part, jnp.zeros((_CHUNK - m,) + part.shape[1:], part.dtype)])
        outs.append(np.asarray(fn(p, part))[:m])
    return jnp.asarray(np.concatenate(outs)).reshape(lead + out_tail)


def encode(params: AEParams, spectra):
    """Embed spectra: ``[..., 255, 255]`` -> ``[..., 256]`` in [0, 1].

    Deterministic (BatchNorm uses the stored running statistics), so a spectrum's embedding does
    not depend on the other spectra in the call. Any leading batch shape; works under
    ``jax.jit`` and ``jax.vmap``. Concrete inputs are padded to a power of two (at most 64) and
    large ones encoded in chunks of 64 spectra, which bounds memory and the number of compiles.

    Args:
      params: :class:`AEParams` from :func:`init`, :func:`train` or :func:`load`.
      spectra: float in [0, 1] or uint8 (value / 255), ``[..., 255, 255]``.
    Returns:
      ``[..., 256]`` float embeddings in [0, 1].
    """
    _check_spectra("spectra", spectra)
    lead = tuple(np.shape(spectra)[:-2])
    if is_traced(spectra):
        x = _as_float(spectra).reshape((-1,) + SPECTRUM_SHAPE)
        return _encode_flat(params, x).reshape(lead + (EMBED_DIM,))
    flat = np.asarray(spectra).reshape((-1,) + SPECTRUM_SHAPE)
    # uint8 chunks travel as uint8; conversion happens per chunk inside the jitted call.
    return _chunked(lambda p, c: _encode_flat(p, _as_float(c)), params, jnp.asarray(flat), lead,
                    (EMBED_DIM,))


def decode(params: AEParams, codes):
    """Decode embeddings ``[..., 256]`` in [0, 1] into spectra ``[..., 255, 255]`` in [0, 1]."""
    shape = tuple(np.shape(codes))
    if len(shape) < 1 or shape[-1] != EMBED_DIM:
        raise ValueError(f"codes: expected shape [..., {EMBED_DIM}], got {list(shape)}")
    lead = shape[:-1]
    z = jnp.asarray(codes).reshape((-1, EMBED_DIM))
    return _chunked(_decode_flat, params, z, lead, SPECTRUM_SHAPE)


def reconstruct(params: AEParams, spectra):
    """``decode(params, encode(params, spectra))``: ``[..., 255, 255]`` -> ``[..., 255, 255]``.

    The reconstruction is of :func:`normalize_input` ``(params, spectra)`` (= the spectra for
    ``input_norm='minmax'``)."""
    return decode(params, encode(params, spectra))


# ----------------------------------------------------------------------------- the loss

def freq_weights(n_bins: int = SPECTRUM_SHAPE[0], *, fs: float = 48000, nfft: int = 1024,
                 cutoff_hz: float = 6000.0, w0: float = 10.0) -> np.ndarray:
    """Per-row loss weights: ``w0`` at 0 Hz falling linearly to 1 at ``cutoff_hz``, 1 above.

    Bin ``k`` is at ``k * fs / nfft`` Hz.

    Returns:
      ``[n_bins]`` float64.
    References: the thesis, Sec. 2.1 (after Engel et al. 2017).
    """
    check_positive("fs", fs)
    check_positive("cutoff_hz", cutoff_hz)
    check_int("nfft", nfft, min_value=1)
    f = np.arange(n_bins) * (float(fs) / nfft)
    return np.where(f < cutoff_hz, w0 - (w0 - 1.0) * f / cutoff_hz, 1.0)


def weighted_loss(recon, target, weights):
    """Frequency-weighted squared error, averaged over pixels (and the batch).

    Args:
      recon, target: ``[..., n_bins, n_frames]``.
      weights: ``[n_bins]`` from :func:`freq_weights`.
    """
    w = jnp.asarray(weights, recon.dtype)[:, None]
    return jnp.mean(w * (recon - target) ** 2)


# ----------------------------------------------------------------------------- checkpoints

def _state_dict(p: AEParams) -> dict:
    return {"config": p.config.to_dict(),
            "params": serialization.to_state_dict(p.params),
            "batch_stats": serialization.to_state_dict(p.batch_stats)}


def to_bytes(params: AEParams) -> bytes:
    """flax msgpack bytes of the parameters, BatchNorm statistics and the config."""
    return serialization.msgpack_serialize(jax.device_get(_state_dict(params)))


def from_bytes(data: bytes) -> AEParams:
    """Inverse of :func:`to_bytes` (validated against a fresh :func:`init` template)."""
    raw = serialization.msgpack_restore(data)
    cfg = AEConfig.from_dict(raw["config"])
    tmpl = jax.eval_shape(lambda: init(jax.random.key(0), cfg))
    params = serialization.from_state_dict(tmpl.params, raw["params"])
    stats = serialization.from_state_dict(tmpl.batch_stats, raw["batch_stats"])
    conv = lambda t: jax.tree_util.tree_map(jnp.asarray, t)  # noqa: E731
    return AEParams(params=conv(params), batch_stats=conv(stats), config=cfg)


def save(path, params: AEParams):
    """Write a checkpoint atomically (``jaxssl.cache.atomic_write_bytes``)."""
    return cache.atomic_write_bytes(path, to_bytes(params))


def load(path) -> AEParams:
    """Read a checkpoint written by :func:`save` or :func:`train`."""
    with open(path, "rb") as f:
        return from_bytes(f.read())


# ----------------------------------------------------------------------------- training

DEFAULT_STEPS = 600


def _key_data(key) -> np.ndarray:
    k = jnp.asarray(key) if not hasattr(key, "dtype") else key
    if jnp.issubdtype(k.dtype, jax.dtypes.prng_key):
        return np.asarray(jax.random.key_data(k))
    return np.asarray(k)


def _as_key(key):
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key
    return jax.random.wrap_key_data(jnp.asarray(key, jnp.uint32))


@functools.lru_cache(maxsize=16)
def _make_step(cfg: AEConfig, lr: float, weights: tuple):
    """Jitted train step and validation sum, cached so repeated ``train`` calls reuse the compile."""
    model = _AutoEncoder(cfg)
    tx = optax.adam(lr)
    weights = np.asarray(weights, np.float32)

    def loss_fn(params, batch_stats, x):
        x = _prep(cfg, x)
        recon, upd = model.apply({"params": params, "batch_stats": batch_stats}, x[..., None],
                                 train=True, mutable=["batch_stats"])
        return weighted_loss(recon, x, weights), upd["batch_stats"]

    @jax.jit
    def step(params, batch_stats, opt_state, data, idx):
        x = _as_float(data[idx])
        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, batch_stats, x)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), stats, opt_state, loss

    @jax.jit
    def eval_sum(params, batch_stats, data, idx, mask):
        x = _prep(cfg, _as_float(data[idx]))
        recon = model.apply({"params": params, "batch_stats": batch_stats}, x[..., None])
        per = jnp.mean(jnp.asarray(weights, x.dtype)[:, None] * (recon - x) ** 2, axis=(-2, -1))
        return jnp.sum(per * mask)

    return tx, step, eval_sum


def _eval_loss(eval_sum, params, stats, data, idx, chunk):
    total = 0.0
    for s in range(0, len(idx), chunk):
        part = idx[s:s + chunk]
        mask = np.ones(chunk, np.float32)
        if len(part) < chunk:
            mask[len(part):] = 0.0
            part = np.concatenate([part, np.zeros(chunk - len(part), part.dtype)])
        total += float(eval_sum(params, stats, data, jnp.asarray(part), jnp.asarray(mask)))
    return total / len(idx)


def _mean_spectrum_loss(data: np.ndarray, train_idx, val_idx, weights, cfg=None) -> float:
    """Validation loss of predicting the mean training spectrum (the trivial baseline), in the
    space the model reconstructs (``cfg.input_norm``)."""
    def f(i):
        x = data[i]
        x = x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else x.astype(np.float64)
        if cfg is not None and cfg.input_norm != "minmax":
            x = np.asarray(_prep(cfg, jnp.asarray(x, jnp.float32)), np.float64)
        return x
    mean = sum(f(i) for i in train_idx) / len(train_idx)
    w = np.asarray(weights)[:, None]
    return float(np.mean([np.mean(w * (f(i) - mean) ** 2) for i in val_idx]))


def _split(key, n, val_fraction, groups):
    if groups is None:
        perm = np.asarray(jax.random.permutation(key, n))
        n_val = int(round(val_fraction * n))
        if val_fraction > 0:
            n_val = min(max(n_val, 1), n - 1)
        return np.sort(perm[n_val:]), np.sort(perm[:n_val])
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise ValueError(f"groups: expected shape [{n}], got {list(groups.shape)}")
    uniq = np.unique(groups)
    perm = uniq[np.asarray(jax.random.permutation(key, len(uniq)))]
    n_val = int(round(val_fraction * len(uniq)))
    if val_fraction > 0:
        n_val = min(max(n_val, 1), len(uniq) - 1)
    val_g = perm[:n_val]
    is_val = np.isin(groups, val_g)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def train(key, spectra, *, config="compact", lr: float = 1e-4, batch_size: int = 4,
          steps: int = DEFAULT_STEPS, val_fraction: float = 0.1, patience: int = 5,
          eval_every: int = 50, freq_cutoff_hz: float = 6000.0, fs: float = 48000,
          nfft: int = 1024, groups=None, cache_dir=None, use_cache: bool = True,
          progress: bool = True, max_time_s: float | None = None) -> AEParams:
    """Train the auto-encoder with Adam on the frequency-weighted squared error.

    Deterministic under ``key`` (init, validation split, batch order). Validation loss (BatchNorm
    in inference mode) is computed every ``eval_every`` steps; training stops after ``patience``
    evaluations without improvement and returns the best parameters. The checkpoint (flax msgpack)
    is written under ``cache.entry_path('autoencoder', hash_key(config, spectra, key, hyper-
    parameters), '.msgpack')`` with ``<hash>.log.csv`` (step, train loss, validation loss, time)
    and ``<hash>.json`` (summary, including the mean-spectrum baseline) beside it; a later call
    with the same inputs loads it instead of training.

    Args:
      key: ``jax.random`` key.
      spectra: ``[N, 255, 255]`` float in [0, 1] or uint8 (value / 255).
      config: ``'compact'``, ``'thesis'`` or an :class:`AEConfig`.
      lr, batch_size, steps: Adam learning rate, batch size and maximum number of steps.
      val_fraction: fraction of spectra (or of ``groups``) held out for validation/early stopping.
      patience: evaluations without improvement before stopping (0 disables early stopping).
      eval_every: steps between validation evaluations.
      freq_cutoff_hz, fs, nfft: define the loss weights (:func:`freq_weights`).
      groups: optional ``[N]`` ids (e.g. sample index); validation holds out whole groups, so
        channels of one recording are not split between training and validation.
      cache_dir: cache root override (default ``$JAXSSL_CACHE`` or ``~/.cache/jaxssl``).
      use_cache: read/write the checkpoint cache.
      progress: show a tqdm progress bar.
      max_time_s: optional wall-clock budget (for comparisons); a run with a budget is not cached.
    Returns:
      :class:`AEParams` (best validation loss; the last step's if ``val_fraction == 0``).
      ``train.last_summary`` then holds the summary dict also written to ``<hash>.json``
      (cache key, best/baseline validation loss, best and stop steps, times and
      :func:`training_environment`) plus ``cache_hit`` and ``checkpoint``; on a cache hit it is
      the stored summary of the run that trained the checkpoint.
    """
    cfg = _config(config)
    _check_spectra("spectra", spectra)
    data = np.asarray(spectra)
    if data.ndim != 3:
        raise ValueError(f"spectra: expected [N, 255, 255], got {list(data.shape)}")
    if data.dtype != np.uint8:
        data = data.astype(np.float32)
        if not np.all(np.isfinite(data)):
            raise ValueError("spectra: contains non-finite values")
    n = data.shape[0]
    check_positive("lr", lr)
    for name, v in (("batch_size", batch_size), ("steps", steps), ("eval_every", eval_every)):
        check_int(name, v, min_value=1)
    check_int("patience", patience, min_value=0)
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction: expected in [0, 1), got {val_fraction!r}")
    if n < 2 and val_fraction > 0:
        raise ValueError("spectra: need at least 2 spectra for a validation split")
    weights = freq_weights(SPECTRUM_SHAPE[0], fs=fs, nfft=nfft, cutoff_hz=freq_cutoff_hz)

    kd = _key_data(key)
    hyper = {"lr": float(lr), "batch_size": int(batch_size), "steps": int(steps),
             "val_fraction": float(val_fraction), "patience": int(patience),
             "eval_every": int(eval_every), "freq_cutoff_hz": float(freq_cutoff_hz),
             "fs": float(fs), "nfft": int(nfft), "optimizer": "adam", "version": 1}
    cacheable = use_cache and max_time_s is None
    ck = cache.hash_key(_hash_part(cfg), data, None if groups is None else np.asarray(groups), kd, hyper)
    path = cache.entry_path("autoencoder", ck, ".msgpack", cache_dir) if cacheable else None
    if path is not None and path.exists():
        meta = path.with_suffix(".json")
        # the stored summary of the run that trained it (never a previous call's)
        train.last_summary = {**(cache.load_json(meta) if meta.exists() else {"cache_key": ck}),
                              "cache_hit": True, "checkpoint": str(path)}
        return load(path)

    key = _as_key(jnp.asarray(kd) if not hasattr(key, "dtype") else key)
    k_init, k_split, k_batch = jax.random.split(key, 3)
    train_idx, val_idx = _split(k_split, n, val_fraction, groups)
    if len(train_idx) < 1:
        raise ValueError("spectra: no training spectra left after the validation split")
    params, best, log, summary = _train_loop(
        cfg, data, train_idx, val_idx, weights, k_init, k_batch, lr=lr, batch_size=batch_size,
        steps=steps, patience=patience, eval_every=eval_every, progress=progress,
        max_time_s=max_time_s)
    summary.update({"config": cfg.to_dict(), "hyper": hyper, "n_spectra": int(n),
                    "n_train": int(len(train_idx)), "n_val": int(len(val_idx)),
                    "cache_key": ck, "environment": training_environment()})
    if len(val_idx):
        base = _mean_spectrum_loss(data, train_idx, val_idx, weights, cfg)
        summary["mean_spectrum_val_loss"] = base
        # skill over the mean spectrum: ~0 means the code carries (almost) nothing of the
        # spectrum (the thesis recipe at lr 1e-4 / 1500 steps on the thesis lab: 0.04)
        summary["skill_vs_mean"] = 1.0 - summary["best_val_loss"] / base if base > 0 else 0.0
    if path is not None:
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(["step", "train_loss", "val_loss", "elapsed_s"])
        w.writerows(log)
        cache.atomic_write_bytes(path.with_suffix(".log.csv"), buf.getvalue().encode())
        cache.save_json(path.with_suffix(".json"), summary)
        save(path, best)  # last, so that an existing checkpoint implies a complete log
    train.last_summary = {**summary, "cache_hit": False,
                          "checkpoint": None if path is None else str(path)}
    return best


train.last_summary = None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_simd() -> list[str]:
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


def training_environment() -> dict:
    """What besides the cache key decides a training's floating-point result: library versions,
    the CPU (XLA:CPU compiles for the host's instruction set; on the thesis lab the parameters
    after 200 steps differ with ``--xla_cpu_max_isa=AVX`` vs the host's AVX2, evals/
    diag_ae_repro.py), ``XLA_FLAGS`` and the JAX backend.

    Returns:
      dict of strings / lists (JSON-serialisable).
    """
    from importlib import metadata

    def version(dist):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    return {"jax": jax.__version__, "jaxlib": version("jaxlib"), "flax": version("flax"),
            "optax": version("optax"), "numpy": np.__version__,
            "python": platform.python_version(), "backend": jax.default_backend(),
            "cpu": _cpu_model(), "cpu_simd": _cpu_simd(), "nproc": os.cpu_count(),
            "xla_flags": os.environ.get("XLA_FLAGS", "")}


def _train_loop(cfg, data, train_idx, val_idx, weights, k_init, k_batch, *, lr, batch_size,
                steps, patience, eval_every, progress, max_time_s):
    from tqdm.auto import tqdm

    p0 = init(k_init, cfg)
    tx, step_fn, eval_sum = _make_step(cfg, float(lr), tuple(float(w) for w in weights))
    params, stats = p0.params, p0.batch_stats
    opt_state = tx.init(params)
    dev_data = jnp.asarray(data)
    bs = min(batch_size, len(train_idx))
    per_epoch = max(len(train_idx) // bs, 1)
    chunk = 8
    log, best, best_val, bad = [], None, np.inf, 0
    run_loss, run_n, t0 = 0.0, 0, time.perf_counter()
    stopped_at, compile_s = steps, 0.0
    bar = tqdm(total=steps, desc=f"autoencoder[{cfg.name}]", disable=not progress, leave=False)
    perm = None
    for i in range(steps):
        e, j = divmod(i, per_epoch)
        if j == 0:
            perm = np.asarray(train_idx)[np.asarray(
                jax.random.permutation(jax.random.fold_in(k_batch, e), len(train_idx)))]
        idx = jnp.asarray(perm[j * bs:(j + 1) * bs])
        params, stats, opt_state, loss = step_fn(params, stats, opt_state, dev_data, idx)
        run_loss += float(loss)
        run_n += 1
        if i == 0:  # the clock (and the time budget) starts after the first step's compile
            compile_s, t0 = time.perf_counter() - t0, time.perf_counter()
        bar.update(1)
        timed_out = max_time_s is not None and time.perf_counter() - t0 > max_time_s
        if (i + 1) % eval_every == 0 or i + 1 == steps or timed_out:
            val = (_eval_loss(eval_sum, params, stats, dev_data, val_idx, chunk)
                   if len(val_idx) else float("nan"))
            log.append([i + 1, run_loss / run_n, val, round(time.perf_counter() - t0, 3)])
            bar.set_postfix(train=f"{run_loss / run_n:.4g}", val=f"{val:.4g}")
            run_loss, run_n = 0.0, 0
            if not len(val_idx) or val < best_val:
                best_val, bad = val, 0
                best = AEParams(params=params, batch_stats=stats, config=cfg)
            else:
                bad += 1
                if patience and bad >= patience:
                    stopped_at = i + 1
                    break
            if timed_out:
                stopped_at = i + 1
                break
    bar.close()
    summary = {"best_val_loss": float(best_val), "stopped_at_step": int(stopped_at),
               "train_time_s": time.perf_counter() - t0, "compile_s": compile_s,
               "best_step": int(next((r[0] for r in log if r[2] == best_val), stopped_at))}
    return params, best, log, summary


# ----------------------------------------------------------------------------- data policies

def select_training(policy: str, n_samples: int, *, key, n_held_out: int = 35):
    """Split a scene's samples into auto-encoder training samples and the stream.

    Args:
      policy: ``'held_out'`` (the thesis: ``n_held_out`` random samples of the scene train the
        auto-encoder and are excluded from the stream) or ``'pretrained'`` (the auto-encoder is
        trained on a pool of other layouts, e.g. ``spectra_of(pool_bank.features['spectrum'])``,
        then frozen: no sample of this scene is used for training, all of them stream).
      n_samples: samples in the scene's bank.
      key: ``jax.random`` key (the held-out draw).
      n_held_out: training samples for ``'held_out'``.
    Returns:
      ``(train_idx, stream_idx)`` int arrays, sorted, disjoint, together ``0..n_samples-1``.
    """
    check_choice("policy", policy, ("held_out", "pretrained"))
    if not isinstance(n_samples, (int, np.integer)) or n_samples < 1:
        raise ValueError(f"n_samples: expected a positive int, got {n_samples!r}")
    if policy == "pretrained":
        return np.zeros(0, np.int64), np.arange(n_samples)
    if not isinstance(n_held_out, (int, np.integer)) or not 0 < n_held_out < n_samples:
        raise ValueError(f"n_held_out: expected an int in [1, {n_samples - 1}], got {n_held_out!r}")
    perm = np.asarray(jax.random.permutation(key, n_samples))
    return np.sort(perm[:n_held_out]), np.sort(perm[n_held_out:])


def spectra_of(bank_spectra, idx=None):
    """Flatten a bank's ``[n, n_mics, 255, 255]`` spectra (rows ``idx``) to ``[k*n_mics, 255, 255]``.

    Also returns the per-spectrum sample index (the ``groups`` argument of :func:`train`).
    """
    a = np.asarray(bank_spectra)
    if a.ndim != 4 or a.shape[-2:] != SPECTRUM_SHAPE:
        raise ValueError(f"bank_spectra: expected [n, n_mics, 255, 255], got {list(a.shape)}")
    idx = np.arange(a.shape[0]) if idx is None else np.asarray(idx)
    sub = a[idx]
    groups = np.repeat(idx, a.shape[1])
    return sub.reshape((-1,) + SPECTRUM_SHAPE), groups
