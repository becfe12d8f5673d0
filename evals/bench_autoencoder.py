"""Benchmark and configuration comparison of the spectrum auto-encoder (jaxssl.nn.autoencoder).

Modes (run one at a time; the machine is small and shared):

  --compare SECONDS   train 'thesis' and 'compact' for the same wall-clock budget (compile
                      excluded) on synthetic spectra (jaxssl.nn.synthetic) and report held-out
                      reconstruction: weighted loss, plain MSE, fraction of pixels with relative
                      error > 5 %, next to the mean-training-spectrum baseline.
  --main-job          the replicate job's auto-encoder cost: train 'compact' with default steps on
                      35 samples x 16 channels = 560 spectra, then encode 155 x 16 spectra.
  --encode            encode ms per sample (16 spectra) at batch sizes 16/64/256, the encoder
                      against the same network built from flax.linen.Conv (the stock layer;
                      outputs checked to agree), with GFLOP/s next to the dense matmul rate.
  --bench             encode throughput and training-step time for both configs, GFLOP/s
                      achieved (2 flops per MAC, training = 3 x forward) next to the measured
                      dense float32 matmul GFLOP/s in JAX, and the time to encode 155 x 16 spectra.

Usage: JAX_PLATFORMS=cpu .venv/bin/python evals/bench_autoencoder.py --bench
"""

from __future__ import annotations

import argparse
import json
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import flax.linen as nn  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxssl.nn import autoencoder as ae  # noqa: E402
from jaxssl.nn.synthetic import synthetic_spectra  # noqa: E402


def _sync(x):
    jax.block_until_ready(x)
    return x


def matmul_gflops(n=1024, reps=10) -> float:
    a = jnp.asarray(np.random.default_rng(0).standard_normal((n, n)), jnp.float32)
    f = jax.jit(lambda a: a @ a)
    _sync(f(a))
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        _sync(f(a))
        best = min(best, time.perf_counter() - t)
    return 2 * n**3 / best / 1e9


def recon_metrics(params, x_u8) -> dict:
    x = x_u8.astype(np.float64) / 255
    r = np.asarray(ae.reconstruct(params, x_u8), np.float64)
    w = ae.freq_weights()[:, None]
    rel = np.abs(r - x) / np.maximum(x, 1e-3)
    return {"weighted_loss": float(np.mean(w * (r - x) ** 2)), "mse": float(np.mean((r - x) ** 2)),
            "frac_rel_err_gt_5pct": float(np.mean(rel > 0.05))}


def mean_baseline(train_u8, test_u8) -> dict:
    m = train_u8.astype(np.float64).mean(0) / 255
    x = test_u8.astype(np.float64) / 255
    w = ae.freq_weights()[:, None]
    rel = np.abs(m - x) / np.maximum(x, 1e-3)
    return {"weighted_loss": float(np.mean(w * (m - x) ** 2)), "mse": float(np.mean((m - x) ** 2)),
            "frac_rel_err_gt_5pct": float(np.mean(rel > 0.05))}


def compare(budget_s: float, lr: float):
    train_bank = synthetic_spectra(1, 40, n_mics=4)  # 40 utterances x 4 channels
    test_bank = synthetic_spectra(2, 8, n_mics=4)  # unseen utterances
    x, groups = ae.spectra_of(train_bank)
    xt, _ = ae.spectra_of(test_bank)
    rows = {"mean_training_spectrum": mean_baseline(x, xt)}
    for name in ("compact", "thesis"):
        t = time.perf_counter()
        p = ae.train(jax.random.key(0), x, config=name, lr=lr, batch_size=4, steps=10**6,
                     val_fraction=0.1, groups=groups, patience=0, eval_every=10**6,
                     use_cache=False, progress=False, max_time_s=budget_s)
        s = ae.train.last_summary
        rows[name] = {**recon_metrics(p, xt), "steps": s["stopped_at_step"],
                      "train_s": round(s["train_time_s"], 1), "compile_s": round(s["compile_s"], 1),
                      "wall_s": round(time.perf_counter() - t, 1)}
        print(name, rows[name], flush=True)
    print(json.dumps({"budget_s": budget_s, "lr": lr, "n_train": len(x), "n_test": len(xt),
                      "results": rows}, indent=1))


def main_job():
    bank = synthetic_spectra(3, 35, n_mics=16)
    x, groups = ae.spectra_of(bank)
    t = time.perf_counter()
    p = ae.train(jax.random.key(0), x, groups=groups, use_cache=False, progress=False)
    t_train = time.perf_counter() - t
    s = ae.train.last_summary
    stream = np.concatenate([bank] * 5)[:155]  # a thesis_lab-sized bank, 155 x 16
    _sync(ae.encode(p, stream[:4]))  # compile
    t = time.perf_counter()
    z = np.asarray(ae.encode(p, stream))
    t_enc = time.perf_counter() - t
    print(json.dumps({"train_wall_s": round(t_train, 1), "train_s_excl_compile":
                      round(s["train_time_s"], 1), "compile_s": round(s["compile_s"], 1),
                      "steps": s["stopped_at_step"], "best_step": s["best_step"],
                      "best_val_loss": s["best_val_loss"],
                      "mean_spectrum_val_loss": s["mean_spectrum_val_loss"],
                      "encode_155x16_s": round(t_enc, 2), "embeddings": list(z.shape)}, indent=1))


class _FlaxConvEncoder(nn.Module):
    """The encoder with ``flax.linen.Conv`` in every layer (the peer of ``--encode``)."""

    cfg: ae.AEConfig

    @nn.compact
    def __call__(self, x):
        n = len(self.cfg.layers)
        for i, (k, s, c) in enumerate(self.cfg.layers):
            x = nn.Conv(c, (k, k), strides=(s, s), padding="VALID", use_bias=False,
                        name=f"conv{i}")(x)
            x = nn.BatchNorm(use_running_average=True, momentum=self.cfg.bn_momentum,
                             name=f"bn{i}")(x)
            x = nn.sigmoid(x) if i == n - 1 else nn.leaky_relu(x, self.cfg.slope)
        return x.reshape(x.shape[:-3] + (x.shape[-1],))


def _best(f, *a, reps=5):
    _sync(f(*a))
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        _sync(f(*a))
        best = min(best, time.perf_counter() - t)
    return best


def encode_bench(config="compact-std", mics=16):
    peak = matmul_gflops()
    p = ae.init(jax.random.key(0), config)
    ref_model = _FlaxConvEncoder(p.config)
    v = {"params": p.params["encoder"], "batch_stats": p.batch_stats["encoder"]}

    @jax.jit
    def peer(x):
        return ref_model.apply(v, x[..., None])

    @jax.jit
    def ours(x):
        return ae.encode_batch(p, x)

    mmac = ae.macs(config)["encoder"] / 1e6
    print(f"nproc {os.cpu_count()}  load {os.getloadavg()[0]:.1f}  dense matmul {peak:.1f} GFLOP/s"
          f"  encoder {mmac:.1f} MMAC/spectrum, {mics} spectra per sample", flush=True)
    print("| batch (spectra) | jaxssl ms/sample | flax.linen.Conv ms/sample | ratio | "
          "jaxssl GFLOP/s | max abs diff |")
    print("|---|---|---|---|---|---|")
    base = synthetic_spectra(5, 4, n_mics=16).reshape(-1, 255, 255)  # 64 spectra, uint8
    for b in (16, 64, 256):
        x_u8 = np.concatenate([base] * max(1, b // len(base)))[:b]
        x = jnp.asarray(ae.normalize_input(p, x_u8))  # the peer gets the model's input
        t_ours = _best(ours, jnp.asarray(x_u8))
        t_peer = _best(peer, x)
        diff = float(jnp.max(jnp.abs(ours(jnp.asarray(x_u8)) - peer(x))))
        if diff > 1e-4:
            raise SystemExit(f"outputs disagree: max abs diff {diff}")
        ms = 1000 * mics / b
        print(f"| {b} | {t_ours * ms:.1f} | {t_peer * ms:.1f} | {t_peer / t_ours:.2f} | "
              f"{2 * mmac * 1e6 * b / t_ours / 1e9:.2f} | {diff:.1e} |", flush=True)


def bench(thesis_steps: int = 2):
    peak = matmul_gflops()
    print(f"nproc {os.cpu_count()}  load {os.getloadavg()[0]:.1f}  dense matmul "
          f"(1024^3 float32): {peak:.1f} GFLOP/s", flush=True)
    x = synthetic_spectra(4, 16, n_mics=4).reshape(-1, 255, 255)  # 64 spectra
    w = tuple(float(v) for v in ae.freq_weights())
    print("| config | MMAC enc / AE | encode spectra/s | encode GFLOP/s | train step (batch 4) s |"
          " train GFLOP/s | encode 155x16 s |")
    print("|---|---|---|---|---|---|---|")
    for name in ("compact", "thesis"):
        m = ae.macs(name)
        p = ae.init(jax.random.key(0), name)
        n_enc = 64 if name == "compact" else 16
        _sync(ae.encode(p, x[:n_enc]))
        t = time.perf_counter()
        _sync(ae.encode(p, x[:n_enc]))
        enc_rate = n_enc / (time.perf_counter() - t)
        tx, step, _ = ae.make_step(p.config, 1e-4, w)
        o = tx.init(p.params)
        pp, bs = p.params, p.batch_stats
        data, idx = jnp.asarray(x), jnp.arange(4)
        k = jax.random.key(0)
        pp, bs, o, loss = _sync(step(pp, bs, o, data, idx, k))
        reps = 10 if name == "compact" else thesis_steps
        t = time.perf_counter()
        for _ in range(reps):
            pp, bs, o, loss = step(pp, bs, o, data, idx, k)
        _sync(loss)
        t_step = (time.perf_counter() - t) / reps
        enc_gf = enc_rate * 2 * m["encoder"] / 1e9
        tr_gf = 4 * 3 * 2 * m["total"] / t_step / 1e9
        t_bank = 155 * 16 / enc_rate
        print(f"| {name} | {m['encoder'] / 1e6:.1f} / {m['total'] / 1e6:.1f} | {enc_rate:.1f} | "
              f"{enc_gf:.2f} | {t_step:.3f} | {tr_gf:.2f} | {t_bank:.1f} |", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--compare", type=float, metavar="SECONDS")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--main-job", action="store_true")
    ap.add_argument("--bench", action="store_true")
    ap.add_argument("--encode", action="store_true")
    ap.add_argument("--config", default="compact-std")
    ap.add_argument("--thesis-steps", type=int, default=2)
    a = ap.parse_args()
    if a.compare:
        compare(a.compare, a.lr)
    if a.main_job:
        main_job()
    if a.bench:
        bench(a.thesis_steps)
    if a.encode:
        encode_bench(a.config)
