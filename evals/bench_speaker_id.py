"""Speed of the speaker-ID GMMs: jaxssl's JAX EM (one vmap over speakers) vs scikit-learn.

Same frames, same initial parameters, same number of EM iterations (tol = 0):
scikit-learn ``GaussianMixture`` fits one speaker after another, jaxssl fits all
speakers in one jitted ``vmap``. The fitted means must agree. Prints both
times and the ratio. Run: ``python evals/bench_speaker_id.py [--cov diag] [--reps 3]``.
"""

from __future__ import annotations

import argparse
import os
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np


def _normalized(w):
    w = np.asarray(w, np.float64)
    return w / w.sum()


def _precisions(c, cov):
    """scikit-learn's ``precisions_init`` from our ``[K, D, D]`` covariances."""
    if cov == "full":
        return np.linalg.inv(c)
    if cov == "tied":
        return np.linalg.inv(c[0])
    if cov == "diag":
        return 1 / np.diagonal(c, axis1=1, axis2=2)
    return 1 / c[:, 0, 0]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cov", default="diag", choices=["full", "diag", "tied", "spherical"])
    p.add_argument("--speakers", type=int, default=6)
    p.add_argument("--frames", type=int, default=4000, help="training frames per speaker")
    p.add_argument("--dim", type=int, default=39)
    p.add_argument("--components", type=int, default=8)
    p.add_argument("--iters", type=int, default=20)
    p.add_argument("--reps", type=int, default=3)
    args = p.parse_args(argv)
    from sklearn.mixture import GaussianMixture

    from jaxssl.experiments.speaker_id import gmm_em, gmm_init

    rng = np.random.default_rng(0)
    x = rng.normal(size=(args.speakers, args.frames, args.dim)).astype(np.float32)
    x += rng.normal(size=(args.speakers, 1, args.dim)).astype(np.float32)
    w = np.ones(x.shape[:2], np.float32)
    kw = dict(covariance_type=args.cov, reg_covar=1e-3)
    keys = jax.random.split(jax.random.PRNGKey(0), args.speakers)
    p0 = jax.vmap(lambda k, a, b: gmm_init(k, a, b, n_components=args.components, n_kmeans=3,
                                           **kw))(keys, jnp.asarray(x), jnp.asarray(w))
    fit = jax.jit(jax.vmap(lambda q, a, b: gmm_em(q, a, b, n_iter=args.iters, **kw)[0]))
    jax.block_until_ready(fit(p0, x, w))  # compile
    t = []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        ours = jax.block_until_ready(fit(p0, x, w))
        t.append(time.perf_counter() - t0)
    t_jax = min(t)
    cov0 = np.asarray(p0.covariances, np.float64)
    t = []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        ref_means = []
        for s in range(args.speakers):
            c = cov0[s]
            prec = _precisions(c, args.cov)
            g = GaussianMixture(args.components, covariance_type=args.cov, reg_covar=1e-3,
                                max_iter=args.iters, tol=0,
                                weights_init=_normalized(p0.weights[s]),
                                means_init=np.asarray(p0.means[s], np.float64),
                                precisions_init=prec)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                g.fit(x[s])
            ref_means.append(g.means_)
        t.append(time.perf_counter() - t0)
    t_skl = min(t)
    err = float(np.max(np.abs(np.asarray(ours.means) - np.stack(ref_means))))
    assert err < 1e-2, f"fitted means disagree by {err}"
    print(f"GMM EM, {args.speakers} speakers x {args.frames} frames x {args.dim} dims, "
          f"K={args.components}, {args.iters} iterations, cov={args.cov}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(f"  jaxssl (jit + vmap, float32) {1e3 * t_jax:9.1f} ms")
    print(f"  scikit-learn GaussianMixture {1e3 * t_skl:9.1f} ms   (max |mean diff| {err:.1e})")
    print(f"  ratio sklearn / jaxssl       {t_skl / t_jax:9.2f} x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
