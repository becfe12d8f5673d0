"""Speaker models scored on every split at once: per-speaker GMMs, a linear SVM, DNN, TDNN.

Every scorer takes the frame features of a task (``feats [U, T, D]``,
``masks [U, T]``, ``labels [U]``), the training utterances of each split
(``train [n_splits, U]`` bool) and returns utterance scores
``[n_splits, U, n_speakers]`` (higher = more likely that speaker) from the
model trained on that split. Accuracy is read off the test utterances.

References: Reynolds & Rose, IEEE TSAP 1995 (GMM); Cortes & Vapnik 1995 and
Campbell, ICASSP 2002 (GLDS kernel) with scikit-learn ``LinearSVC`` for the SVM; :mod:`.nets`.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.experiments.speaker_id.gmm import gmm_fit, gmm_log_prob
from jaxssl.experiments.speaker_id.nets import NetConfig, predict_net, train_net

__all__ = ["ModelConfig", "MODELS", "glds_expansion", "score_model"]

MODELS = ("gmm_full", "gmm_diag", "gmm_tied", "gmm_spherical", "svm", "dnn", "tdnn")


class ModelConfig(NamedTuple):
    """Hyper-parameters of every model (the spec's [gmm], [svm], [dnn], [tdnn] tables)."""

    gmm_components: int = 8
    gmm_iters: int = 30
    gmm_kmeans: int = 5
    gmm_reg_covar: float = 1e-3
    gmm_frame_step: int = 2
    svm_c: float = 1.0
    dnn: NetConfig = NetConfig(kind="dnn", width=128, steps=600, batch=128)
    tdnn: NetConfig = NetConfig(kind="tdnn", width=64, steps=400, batch=32)


def _standardize(feats, masks, train_row):
    fw = masks & train_row[:, None]
    x = feats[fw]
    mu, sd = x.mean(0), x.std(0) + 1e-6
    return mu, sd


def _gmm_scores(key, feats, masks, labels, train, n_spk, cov, cfg: ModelConfig):
    u, t, d = feats.shape
    step = cfg.gmm_frame_step
    keep = masks & (np.arange(t) % step == 0)[None, :]
    out = np.zeros((train.shape[0], u, n_spk), np.float32)
    keys = jax.random.split(key, train.shape[0] * n_spk).reshape(train.shape[0], n_spk, -1)
    x_all = jnp.asarray(feats.reshape(u * t, d))
    m_all = jnp.asarray(masks.reshape(u * t).astype(np.float32))
    for i, row in enumerate(train):
        mu, sd = _standardize(feats, masks, row)
        xs, _ws = [], []
        for s in range(n_spk):
            sel = keep & (row & (labels == s))[:, None]
            xs.append((feats[sel] - mu) / sd)
        n_max = -(-max(len(a) for a in xs) // 1024) * 1024  # few distinct shapes to compile
        xb = np.zeros((n_spk, n_max, d), np.float32)
        wb = np.zeros((n_spk, n_max), np.float32)
        for s, a in enumerate(xs):
            xb[s, : len(a)] = a
            wb[s, : len(a)] = 1.0
        params = _fit_speakers(keys[i], jnp.asarray(xb), jnp.asarray(wb),
                               n_components=cfg.gmm_components, n_iter=cfg.gmm_iters,
                               n_kmeans=cfg.gmm_kmeans, cov=cov, reg=cfg.gmm_reg_covar)
        out[i] = np.asarray(_utterance_loglik(params, (x_all - mu) / sd, m_all, u, t)).T
    return out


@partial(jax.jit, static_argnames=("n_components", "n_iter", "n_kmeans", "cov", "reg"))
def _fit_speakers(keys, xb, wb, *, n_components, n_iter, n_kmeans, cov, reg):
    """One GMM per speaker: ``xb [S, N, D]``, ``wb [S, N]`` -> stacked :class:`GmmParams`."""
    def one(k, x, w):
        return gmm_fit(k, x, w, n_components=n_components, n_iter=n_iter, n_kmeans=n_kmeans,
                       covariance_type=cov, reg_covar=reg)[0]
    return jax.vmap(one)(keys, xb, wb)


def _utterance_loglik_impl(params, x, m, u, t):
    """Mean frame log-likelihood ``[n_spk, U]`` of each speaker's GMM."""
    def one(p):
        ll = jax.scipy.special.logsumexp(gmm_log_prob(p, x), axis=1) * m
        return jnp.sum(ll.reshape(u, t), 1) / jnp.maximum(jnp.sum(m.reshape(u, t), 1), 1.0)
    return jax.lax.map(one, params)


_utterance_loglik = jax.jit(_utterance_loglik_impl, static_argnums=(3, 4))


def glds_expansion(feats, masks):
    """Generalized linear discriminant sequence vectors: the frame mean of ``[x, x_i x_j (i <= j)]``.

    Args:
      feats: ``[U, T, D]``; masks: bool ``[U, T]``.

    Returns:
      ``[U, D + D (D + 1) / 2]`` (degree-2 monomials averaged over the valid frames).

    References: Campbell, "Generalized linear discriminant sequence kernels for
    speaker recognition", ICASSP 2002 (the paper's eqs. 25-30).
    """
    w = masks.astype(np.float64)
    n = np.maximum(w.sum(1), 1.0)[:, None]
    first = np.einsum("ut,utd->ud", w, feats) / n
    second = np.einsum("ut,utd,ute->ude", w, feats, feats) / n[:, :, None]
    iu = np.triu_indices(feats.shape[-1])
    return np.concatenate([first, second[:, iu[0], iu[1]]], axis=1)


def _svm_scores(key, feats, masks, labels, train, n_spk, cfg: ModelConfig):
    from sklearn.svm import LinearSVC

    del key  # liblinear's dual coordinate descent is seeded below, deterministically
    out = np.zeros((train.shape[0], feats.shape[0], n_spk), np.float32)
    for i, row in enumerate(train):
        mu, sd = _standardize(feats, masks, row)
        b = glds_expansion((feats - mu) / sd, masks)
        bm, bs = b[row].mean(0), b[row].std(0) + 1e-9
        z = (b - bm) / bs
        svm = LinearSVC(C=cfg.svm_c, max_iter=20000, random_state=0).fit(z[row], labels[row])
        dec = svm.decision_function(z)
        out[i] = np.stack([-dec / 2, dec / 2], -1) if dec.ndim == 1 else dec
    return out


def _net_scores(key, feats, masks, labels, train, n_spk, net: NetConfig):
    net = net._replace(n_classes=n_spk)
    f, m, y = jnp.asarray(feats), jnp.asarray(masks), jnp.asarray(labels)
    keys = jax.random.split(key, train.shape[0])
    w = jnp.asarray(train, f.dtype)
    params, norm, _ = jax.vmap(train_net, in_axes=(0, 0, None, None, None, None))(
        keys, w, f, m, y, net)
    scores = jax.vmap(predict_net, in_axes=(0, 0, None, None, None))(params, norm, f, m, net)
    return np.asarray(scores, np.float32)


def score_model(key, name: str, feats, masks, labels, train, n_spk: int, cfg: ModelConfig):
    """Scores ``[n_splits, U, n_spk]`` of model ``name`` (one of :data:`MODELS`).

    Args:
      key: PRNG key (initialisations, minibatches, the SVM's frame draws).
      name: model name.
      feats: float ``[U, T, D]``; masks: bool ``[U, T]``; labels: int ``[U]``.
      train: bool ``[n_splits, U]``, the training utterances of each split.
      n_spk: number of speakers (labels in ``[0, n_spk)``).
      cfg: :class:`ModelConfig`.
    """
    feats = np.asarray(feats, np.float32)
    masks = np.asarray(masks, bool)
    labels = np.asarray(labels)
    train = np.asarray(train, bool)
    if name.startswith("gmm_"):
        return _gmm_scores(key, feats, masks, labels, train, n_spk, name[4:], cfg)
    if name == "svm":
        return _svm_scores(key, feats, masks, labels, train, n_spk, cfg)
    if name == "dnn":
        return _net_scores(key, feats, masks, labels, train, n_spk, cfg.dnn)
    if name == "tdnn":
        return _net_scores(key, feats, masks, labels, train, n_spk, cfg.tdnn)
    raise ValueError(f"models: expected names from {MODELS}, got {name!r}")
