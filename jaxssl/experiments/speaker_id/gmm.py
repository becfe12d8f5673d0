"""Gaussian mixture models fitted by EM, in JAX: full, diag, tied and spherical covariances.

One kernel fits one weighted data set ``X [N, D]`` (weights 0 mark padding);
``jax.vmap`` fits one GMM per speaker and fold at once. Covariances are kept
as ``[K, D, D]`` matrices for every type (a diagonal, tied or spherical
matrix is stored in full), so one state type serves all four. The M-step
follows scikit-learn's ``GaussianMixture`` (``reg_covar`` added to the
diagonal, ``10 eps`` added to the component masses), so from the same
initial parameters the two give the same fit.

References: Dempster, Laird & Rubin, "Maximum likelihood from incomplete data
via the EM algorithm", JRSS-B 1977; Reynolds & Rose, IEEE TSAP 1995 (GMM
speaker identification); scikit-learn ``sklearn.mixture.GaussianMixture``.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

__all__ = ["COVARIANCE_TYPES", "GmmParams", "gmm_log_prob", "gmm_m_step", "gmm_em",
           "gmm_init", "gmm_fit"]

COVARIANCE_TYPES = ("full", "diag", "tied", "spherical")


class GmmParams(NamedTuple):
    """A Gaussian mixture.

    Attributes:
      weights: ``[K]`` mixing weights (sum 1).
      means: ``[K, D]``.
      covariances: ``[K, D, D]`` (constrained to the model's covariance type).
    """

    weights: jax.Array
    means: jax.Array
    covariances: jax.Array


def _component_log_prob(x, mean, cov):
    """``log N(x | mean, cov)`` for ``x [N, D]`` -> ``[N]`` (a matmul with the precision's factor)."""
    d = x.shape[-1]
    chol = jnp.linalg.cholesky(cov)
    eye = jnp.eye(d, dtype=x.dtype)
    prec_chol = jax.scipy.linalg.solve_triangular(chol, eye, lower=True).T  # L^-T
    z = (x - mean) @ prec_chol
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    return -0.5 * (d * jnp.log(2.0 * jnp.pi) + logdet + jnp.sum(z * z, axis=1))


def gmm_log_prob(params: GmmParams, x):
    """Per-component weighted log densities ``log w_k + log N(x_n | mu_k, S_k)``.

    Args:
      params: :class:`GmmParams` with ``K`` components of dimension ``D``.
      x: ``[N, D]``.

    Returns:
      ``[N, K]``; ``logsumexp`` over the last axis is ``log p(x_n)``.
    """
    lp = jax.lax.map(lambda mc: _component_log_prob(x, mc[0], mc[1]),
                     (params.means, params.covariances))  # [K, N]
    return lp.T + jnp.log(params.weights)


def gmm_m_step(x, w, resp, *, covariance_type: str, reg_covar: float):
    """Maximum-likelihood parameters from responsibilities (scikit-learn's M-step).

    Args:
      x: ``[N, D]``; w: ``[N]`` sample weights (0 for padding).
      resp: ``[N, K]`` responsibilities (rows sum to 1).
      covariance_type: one of :data:`COVARIANCE_TYPES`.
      reg_covar: added to every variance (>= 0).

    Returns:
      :class:`GmmParams`.
    """
    r = resp * w[:, None]
    eps = 10.0 * jnp.finfo(x.dtype).eps
    nk = jnp.sum(r, axis=0) + eps
    means = (r.T @ x) / nk[:, None]
    d = x.shape[-1]
    eye = jnp.eye(d, dtype=x.dtype)
    if covariance_type == "full":
        def one(args):
            rk, mk, n = args
            diff = x - mk
            return (rk[:, None] * diff).T @ diff / n + reg_covar * eye
        cov = jax.lax.map(one, (r.T, means, nk))
    elif covariance_type == "tied":
        x2 = (w[:, None] * x).T @ x
        m2 = (nk[:, None] * means).T @ means
        tied = (x2 - m2) / jnp.sum(nk) + reg_covar * eye
        cov = jnp.broadcast_to(tied, (means.shape[0], d, d))
    elif covariance_type in ("diag", "spherical"):
        var = (r.T @ (x * x)) / nk[:, None] - 2.0 * means * (r.T @ x) / nk[:, None] + means**2
        var = var + reg_covar
        if covariance_type == "spherical":
            var = jnp.broadcast_to(jnp.mean(var, axis=1, keepdims=True), var.shape)
        cov = var[:, :, None] * eye
    else:
        raise ValueError(f"covariance_type: expected one of {COVARIANCE_TYPES}, "
                         f"got {covariance_type!r}")
    return GmmParams(nk / jnp.sum(nk), means, cov)


@partial(jax.jit, static_argnames=("n_iter", "covariance_type", "reg_covar"))
def gmm_em(params: GmmParams, x, w, *, n_iter: int, covariance_type: str, reg_covar: float):
    """``n_iter`` EM steps from ``params`` on weighted data.

    Args:
      params: initial :class:`GmmParams`.
      x: ``[N, D]``; w: ``[N]`` sample weights (0 marks padding).
      n_iter: EM iterations (static).
      covariance_type, reg_covar: as :func:`gmm_m_step`.

    Returns:
      ``(params, mean_log_lik)``: the fitted mixture and the weighted mean
      log-likelihood per sample before each step, ``[n_iter]``.
    """

    def step(p, _):
        lp = gmm_log_prob(p, x)
        norm = jax.scipy.special.logsumexp(lp, axis=1)
        resp = jnp.exp(lp - norm[:, None])
        ll = jnp.sum(w * norm) / jnp.maximum(jnp.sum(w), 1.0)
        return gmm_m_step(x, w, resp, covariance_type=covariance_type, reg_covar=reg_covar), ll

    return jax.lax.scan(step, params, None, length=n_iter)


@partial(jax.jit, static_argnames=("n_components", "n_kmeans", "covariance_type", "reg_covar"))
def gmm_init(key, x, w, *, n_components: int, n_kmeans: int, covariance_type: str,
             reg_covar: float) -> GmmParams:
    """Initial mixture: ``n_kmeans`` Lloyd iterations from random weighted samples, then an M-step.

    Args:
      key: PRNG key (which samples seed the centres).
      x: ``[N, D]``; w: ``[N]`` weights (samples with w = 0 are never drawn).
      n_components: K.
      n_kmeans: k-means iterations (0: centres are the drawn samples).

    Returns:
      :class:`GmmParams` from the hard k-means assignment (scikit-learn's
      ``init_params='kmeans'`` idea, with Lloyd's algorithm seeded at random).
    """
    p = w / jnp.sum(w)
    idx = jax.random.choice(key, x.shape[0], (n_components,), replace=False, p=p)
    centres = x[idx]

    def assign(c):
        d2 = jnp.sum(x * x, 1)[:, None] - 2.0 * x @ c.T + jnp.sum(c * c, 1)[None, :]
        return jax.nn.one_hot(jnp.argmin(d2, axis=1), n_components, dtype=x.dtype)

    def lloyd(c, _):
        r = assign(c) * w[:, None]
        n = jnp.sum(r, axis=0)
        new = (r.T @ x) / jnp.maximum(n, 1e-12)[:, None]
        return jnp.where(n[:, None] > 0, new, c), None

    centres, _ = jax.lax.scan(lloyd, centres, None, length=n_kmeans)
    return gmm_m_step(x, w, assign(centres), covariance_type=covariance_type,
                      reg_covar=reg_covar)


def gmm_fit(key, x, w, *, n_components: int = 8, n_iter: int = 30, n_kmeans: int = 5,
            covariance_type: str = "diag", reg_covar: float = 1e-3):
    """Fit a GMM to one weighted data set (:func:`gmm_init` then :func:`gmm_em`).

    Args:
      key: PRNG key of the initialisation.
      x: ``[N, D]``; w: ``[N]`` sample weights (0 = padding).
      n_components, n_iter, n_kmeans, covariance_type, reg_covar: see above.

    Returns:
      ``(params, mean_log_lik [n_iter])``.
    """
    if covariance_type not in COVARIANCE_TYPES:
        raise ValueError(f"covariance_type: expected one of {COVARIANCE_TYPES}, "
                         f"got {covariance_type!r}")
    p0 = gmm_init(key, x, w, n_components=n_components, n_kmeans=n_kmeans,
                  covariance_type=covariance_type, reg_covar=reg_covar)
    return gmm_em(p0, x, w, n_iter=n_iter, covariance_type=covariance_type,
                  reg_covar=reg_covar)
