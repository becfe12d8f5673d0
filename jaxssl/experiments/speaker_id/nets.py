"""Neural speaker classifiers (flax + optax): a frame-level DNN and an x-vector-style TDNN.

Both train on the utterances of one fold (``train_w`` marks them) and are
``jax.vmap``-ed over folds, so all folds of a task train in one program.
Features are standardised with the training frames' mean and deviation.

* DNN: an MLP on a window of ``2 * context + 1`` stacked frames, trained on
  random (utterance, frame) draws; an utterance's log-probabilities are the
  mean of its frames'.
* TDNN: dilated 1-D convolutions over the frame sequence (time-delay layers),
  masked mean + standard-deviation pooling, two dense layers; one prediction
  per utterance.

References: Waibel et al., "Phoneme recognition using time-delay neural
networks", IEEE TASSP 1989; Snyder et al., "X-vectors: robust DNN embeddings
for speaker recognition", ICASSP 2018; Kingma & Ba, "Adam", ICLR 2015.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

__all__ = ["NetConfig", "Dnn", "Tdnn", "standardizer", "train_net", "predict_net"]


class NetConfig(NamedTuple):
    """Static training settings (hashable)."""

    kind: str = "tdnn"  # 'dnn' or 'tdnn'
    n_classes: int = 2
    width: int = 64  # hidden units (DNN) / channels (TDNN)
    context: int = 5  # DNN: frames either side
    steps: int = 300
    batch: int = 64
    lr: float = 1e-3
    weight_decay: float = 1e-4


class Dnn(nn.Module):
    """MLP on stacked frames ``[B, (2c+1) * D]`` -> logits ``[B, n_classes]``."""

    width: int
    n_classes: int

    @nn.compact
    def __call__(self, x):
        for _ in range(2):
            x = nn.relu(nn.Dense(self.width)(x))
        return nn.Dense(self.n_classes)(x)


class Tdnn(nn.Module):
    """Time-delay layers + statistics pooling: ``([B, T, D], [B, T] mask)`` -> ``[B, n_classes]``."""

    width: int
    n_classes: int

    @nn.compact
    def __call__(self, x, mask):
        for k, dil in ((5, 1), (3, 2), (3, 3)):
            x = nn.relu(nn.Conv(self.width, (k,), kernel_dilation=(dil,), padding="SAME")(x))
        x = nn.relu(nn.Dense(2 * self.width)(x))
        m = mask.astype(x.dtype)[..., None]
        n = jnp.maximum(jnp.sum(m, axis=1), 1.0)
        mean = jnp.sum(x * m, axis=1) / n
        var = jnp.sum(((x - mean[:, None]) ** 2) * m, axis=1) / n
        x = jnp.concatenate([mean, jnp.sqrt(var + 1e-5)], axis=-1)
        x = nn.relu(nn.Dense(self.width)(x))
        return nn.Dense(self.n_classes)(x)


def standardizer(feats, masks, w):
    """Mean and deviation ``([D], [D])`` of the masked frames of utterances weighted by ``w [U]``."""
    fw = masks.astype(feats.dtype) * w[:, None]
    n = jnp.maximum(jnp.sum(fw), 1.0)
    mu = jnp.einsum("uf,ufd->d", fw, feats) / n
    var = jnp.einsum("uf,ufd->d", fw, (feats - mu) ** 2) / n
    return mu, jnp.sqrt(var + 1e-6)


def _stack(feats, frame, context):
    """Frames ``frame-c .. frame+c`` (clamped) of ``feats [T, D]``, flattened to ``[(2c+1) D]``."""
    t = feats.shape[0]
    idx = jnp.clip(frame + jnp.arange(-context, context + 1), 0, t - 1)
    return feats[idx].reshape(-1)


def _model(cfg: NetConfig):
    if cfg.kind == "dnn":
        return Dnn(cfg.width, cfg.n_classes)
    if cfg.kind == "tdnn":
        return Tdnn(cfg.width, cfg.n_classes)
    raise ValueError(f"models.kind: expected 'dnn' or 'tdnn', got {cfg.kind!r}")


@partial(jax.jit, static_argnames=("cfg",))
def train_net(key, train_w, feats, masks, labels, cfg: NetConfig):
    """Train one classifier on the utterances with ``train_w > 0``.

    Args:
      key: PRNG key (initialisation and minibatches).
      train_w: ``[U]`` 1 for training utterances, 0 otherwise.
      feats: ``[U, T, D]`` frame features; masks: bool ``[U, T]``.
      labels: int ``[U]`` speaker indices in ``[0, cfg.n_classes)``.
      cfg: :class:`NetConfig` (static).

    Returns:
      ``(params, (mu, sd), losses [steps])``.
    """
    mu, sd = standardizer(feats, masks, train_w)
    x_all = (feats - mu) / sd
    model = _model(cfg)
    k_init, k_steps = jax.random.split(key)
    u, t, d = feats.shape
    if cfg.kind == "dnn":
        params = model.init(k_init, jnp.zeros((1, (2 * cfg.context + 1) * d), feats.dtype))
    else:
        params = model.init(k_init, jnp.zeros((1, t, d), feats.dtype), jnp.ones((1, t), bool))
    opt = optax.adamw(cfg.lr, weight_decay=cfg.weight_decay)
    p_utt = train_w / jnp.sum(train_w)

    def batch_loss(prm, k):
        ku, kf = jax.random.split(k)
        utt = jax.random.choice(ku, u, (cfg.batch,), p=p_utt)
        y = labels[utt]
        if cfg.kind == "dnn":
            logits_f = jnp.where(masks[utt], 0.0, -jnp.inf)
            frame = jax.random.categorical(kf, logits_f, axis=-1)
            xb = jax.vmap(_stack, in_axes=(0, 0, None))(x_all[utt], frame, cfg.context)
            logits = model.apply(prm, xb)
        else:
            logits = model.apply(prm, x_all[utt], masks[utt])
        return jnp.mean(optax.softmax_cross_entropy_with_integer_labels(logits, y))

    def step(carry, k):
        prm, st = carry
        loss, g = jax.value_and_grad(batch_loss)(prm, k)
        upd, st = opt.update(g, st, prm)
        return (optax.apply_updates(prm, upd), st), loss

    (params, _), losses = jax.lax.scan(step, (params, opt.init(params)),
                                       jax.random.split(k_steps, cfg.steps))
    return params, (mu, sd), losses


@partial(jax.jit, static_argnames=("cfg",))
def predict_net(params, norm, feats, masks, cfg: NetConfig):
    """Utterance log-probabilities ``[U, n_classes]`` of a :func:`train_net` model."""
    mu, sd = norm
    x = (feats - mu) / sd
    model = _model(cfg)
    if cfg.kind == "tdnn":
        return jax.nn.log_softmax(model.apply(params, x, masks), axis=-1)
    t = x.shape[1]

    def one(xu, mu_mask):
        xs = jax.vmap(_stack, in_axes=(None, 0, None))(xu, jnp.arange(t), cfg.context)
        lp = jax.nn.log_softmax(model.apply(params, xs), axis=-1)  # [T, C]
        w = mu_mask.astype(lp.dtype)[:, None]
        return jnp.sum(lp * w, axis=0) / jnp.maximum(jnp.sum(w), 1.0)

    return jax.lax.map(lambda a: one(*a), (x, masks))
