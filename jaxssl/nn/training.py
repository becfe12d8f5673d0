"""Training the spectrum auto-encoder: Adam on the frequency-weighted squared error, early
stopping on held-out groups, and a checkpoint cache keyed by everything the result depends on.

References: Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
Incremental Learning Approach", M.S. thesis, UCLA, 2019
(Sec. 2.1: Adam lr 1e-4, batch 4, 35 samples); Kingma & Ba, "Adam", ICLR 2015.
"""

from __future__ import annotations

import csv
import functools
import io
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxssl import cache
from jaxssl._checks import check_int, check_positive
from jaxssl.nn.checkpoint import load, save
from jaxssl.nn.config import SPECTRUM_SHAPE, AEConfig, config_key, resolve_config
from jaxssl.nn.environment import training_environment
from jaxssl.nn.loss import freq_weights, weighted_loss
from jaxssl.nn.model import AEParams, AutoEncoder, as_float, check_spectra, init, model_input
from jaxssl.nn.splits import validation_split

__all__ = ["train", "make_step", "lr_schedule", "augment", "mean_spectrum_loss", "key_data",
           "as_key", "DEFAULT_STEPS", "SCHEDULES"]

DEFAULT_STEPS = 600


def key_data(key) -> np.ndarray:
    """The raw ``uint32`` data of a typed or legacy ``jax.random`` key (its cache-key form)."""
    k = jnp.asarray(key) if not hasattr(key, "dtype") else key
    if jnp.issubdtype(k.dtype, jax.dtypes.prng_key):
        return np.asarray(jax.random.key_data(k))
    return np.asarray(k)


def as_key(key):
    """A typed key from a typed key or raw ``uint32`` key data."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return key
    return jax.random.wrap_key_data(jnp.asarray(key, jnp.uint32))


SCHEDULES = ("constant", "cosine")


def lr_schedule(lr: float, schedule: str = "constant", steps: int = 1, warmup_steps: int = 0):
    """Adam's learning rate per step: ``'constant'`` ``lr``, or ``'cosine'``: a linear warm-up
    from 0 over ``warmup_steps``, then a cosine decay to 0 at ``steps``.

    Returns:
      a float or an ``optax`` schedule (step -> learning rate).
    References: Loshchilov & Hutter, "SGDR: Stochastic Gradient Descent with Warm Restarts",
      ICLR 2017 (cosine decay); Goyal et al., "Accurate, Large Minibatch SGD", 2017 (warm-up).
    """
    if schedule == "constant":
        return float(lr)
    if schedule != "cosine":
        raise ValueError(f"schedule: expected one of {SCHEDULES}, got {schedule!r}")
    if not 0 <= int(warmup_steps) < int(steps):
        raise ValueError(f"warmup_steps: expected in [0, steps = {steps}), got {warmup_steps}")
    return optax.warmup_cosine_decay_schedule(0.0, float(lr), int(warmup_steps), int(steps),
                                              end_value=0.0)


def augment(key, x, *, max_shift: int = 0):
    """Shift each spectrum of ``x [B, 255, 255]`` by a random whole number of frames in
    ``[-max_shift, max_shift]`` (columns; edge frames repeated, no wrap-around): the
    recording's onset relative to the voice-activity window varies by a few frames."""
    if not max_shift:
        return x
    n = x.shape[-1]
    s = jax.random.randint(key, (x.shape[0],), -max_shift, max_shift + 1)
    cols = jnp.clip(jnp.arange(n)[None, :] - s[:, None], 0, n - 1)  # [B, n]
    return jnp.take_along_axis(x, cols[:, None, :], axis=-1)


@functools.lru_cache(maxsize=16)
def make_step(cfg: AEConfig, lr: float, weights: tuple, *, schedule: str = "constant",
              steps: int = 1, warmup_steps: int = 0, noise_std: float = 0.0,
              max_shift: int = 0):
    """Jitted train step and validation sum, cached so repeated ``train`` calls reuse the compile.

    ``step(params, batch_stats, opt_state, data, idx, key) -> (params, batch_stats, opt_state,
    loss)`` on the spectra ``data[idx]``; ``key`` draws the augmentation (:func:`augment`, then
    Gaussian input noise of standard deviation ``noise_std`` on the model's input, clipped to
    [0, 1]: a denoising auto-encoder, the clean spectrum is the target) and is unused without
    it. ``eval_sum(params, batch_stats, data, idx, mask)``: the masked sum of per-spectrum
    losses (BatchNorm in inference mode, no augmentation).
    """
    model = AutoEncoder(cfg)
    tx = optax.adam(lr_schedule(lr, schedule, steps, warmup_steps))
    weights = np.asarray(weights, np.float32)

    def loss_fn(params, batch_stats, x, key):
        k_shift, k_noise = jax.random.split(key)
        x = model_input(cfg, augment(k_shift, x, max_shift=max_shift))
        inp = x
        if noise_std:
            inp = jnp.clip(x + noise_std * jax.random.normal(k_noise, x.shape, x.dtype), 0, 1)
        recon, upd = model.apply({"params": params, "batch_stats": batch_stats}, inp[..., None],
                                 train=True, mutable=["batch_stats"])
        return weighted_loss(recon, x, weights), upd["batch_stats"]

    @jax.jit
    def step(params, batch_stats, opt_state, data, idx, key):
        x = as_float(data[idx])
        (loss, stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, batch_stats, x,
                                                                         key)
        updates, opt_state = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), stats, opt_state, loss

    @jax.jit
    def eval_sum(params, batch_stats, data, idx, mask):
        x = model_input(cfg, as_float(data[idx]))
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


def mean_spectrum_loss(data: np.ndarray, train_idx, val_idx, weights, cfg=None) -> float:
    """Validation loss of predicting the mean training spectrum (the trivial baseline), in the
    space the model reconstructs (``cfg.input_norm``)."""
    def f(i):
        x = data[i]
        x = x.astype(np.float64) / 255.0 if x.dtype == np.uint8 else x.astype(np.float64)
        if cfg is not None and cfg.input_norm != "minmax":
            x = np.asarray(model_input(cfg, jnp.asarray(x, jnp.float32)), np.float64)
        return x
    mean = sum(f(i) for i in train_idx) / len(train_idx)
    w = np.asarray(weights)[:, None]
    return float(np.mean([np.mean(w * (f(i) - mean) ** 2) for i in val_idx]))


def train(key, spectra, *, config="compact", lr: float = 1e-4, batch_size: int = 4,
          steps: int = DEFAULT_STEPS, val_fraction: float = 0.1, patience: int = 5,
          eval_every: int = 50, freq_cutoff_hz: float = 6000.0, fs: float = 48000,
          nfft: int = 1024, groups=None, cache_dir=None, use_cache: bool = True,
          progress: bool = True, max_time_s: float | None = None, schedule: str = "constant",
          warmup_steps: int = 0, noise_std: float = 0.0, max_shift: int = 0) -> AEParams:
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
      schedule, warmup_steps: the learning-rate schedule (:func:`lr_schedule`; ``'cosine'``
        decays to 0 at ``steps``).
      noise_std: standard deviation of Gaussian noise added to the model's input (denoising).
      max_shift: random time shift of each training spectrum, in frames (:func:`augment`).
    Returns:
      :class:`AEParams` (best validation loss; the last step's if ``val_fraction == 0``).
      ``train.last_summary`` then holds the summary dict also written to ``<hash>.json``
      (cache key, best/baseline validation loss, best and stop steps, times and
      :func:`training_environment`) plus ``cache_hit`` and ``checkpoint``; on a cache hit it is
      the stored summary of the run that trained the checkpoint.
    """
    cfg = resolve_config(config)
    check_spectra("spectra", spectra)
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
    check_int("warmup_steps", warmup_steps, min_value=0)
    check_int("max_shift", max_shift, min_value=0, max_value=SPECTRUM_SHAPE[1] - 1)
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule: expected one of {SCHEDULES}, got {schedule!r}")
    if schedule == "cosine" and warmup_steps >= steps:
        raise ValueError(f"warmup_steps: expected fewer than steps ({steps}) with the cosine "
                         f"schedule, got {warmup_steps}")
    if not (isinstance(noise_std, (int, float)) and 0.0 <= noise_std < 1.0):
        raise ValueError(f"noise_std: expected a number in [0, 1), got {noise_std!r}")
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction: expected in [0, 1), got {val_fraction!r}")
    if n < 2 and val_fraction > 0:
        raise ValueError("spectra: need at least 2 spectra for a validation split")
    weights = freq_weights(SPECTRUM_SHAPE[0], fs=fs, nfft=nfft, cutoff_hz=freq_cutoff_hz)

    kd = key_data(key)
    hyper = {"lr": float(lr), "batch_size": int(batch_size), "steps": int(steps),
             "val_fraction": float(val_fraction), "patience": int(patience),
             "eval_every": int(eval_every), "freq_cutoff_hz": float(freq_cutoff_hz),
             "fs": float(fs), "nfft": int(nfft), "optimizer": "adam", "version": 1}
    # recipe options enter the key only when set, so earlier checkpoints keep their keys
    if schedule != "constant":
        hyper.update(schedule=schedule, warmup_steps=int(warmup_steps))
    if noise_std:
        hyper["noise_std"] = float(noise_std)
    if max_shift:
        hyper["max_shift"] = int(max_shift)
    cacheable = use_cache and max_time_s is None
    ck = cache.hash_key(config_key(cfg), data, None if groups is None else np.asarray(groups), kd, hyper)
    path = cache.entry_path("autoencoder", ck, ".msgpack", cache_dir) if cacheable else None
    if path is not None and path.exists():
        meta = path.with_suffix(".json")
        # the stored summary of the run that trained it (never a previous call's)
        train.last_summary = {**(cache.load_json(meta) if meta.exists() else {"cache_key": ck}),
                              "cache_hit": True, "checkpoint": str(path)}
        return load(path)

    key = as_key(jnp.asarray(kd) if not hasattr(key, "dtype") else key)
    k_init, k_split, k_batch = jax.random.split(key, 3)
    train_idx, val_idx = validation_split(k_split, n, val_fraction, groups)
    if len(train_idx) < 1:
        raise ValueError("spectra: no training spectra left after the validation split")
    params, best, log, summary = _train_loop(
        cfg, data, train_idx, val_idx, weights, k_init, k_batch, lr=lr, batch_size=batch_size,
        steps=steps, patience=patience, eval_every=eval_every, progress=progress,
        max_time_s=max_time_s, recipe=dict(schedule=schedule, steps=int(steps),
                                           warmup_steps=int(warmup_steps),
                                           noise_std=float(noise_std), max_shift=int(max_shift)))
    summary.update({"config": cfg.to_dict(), "hyper": hyper, "n_spectra": int(n),
                    "n_train": int(len(train_idx)), "n_val": int(len(val_idx)),
                    "cache_key": ck, "environment": training_environment()})
    if len(val_idx):
        base = mean_spectrum_loss(data, train_idx, val_idx, weights, cfg)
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


def _train_loop(cfg, data, train_idx, val_idx, weights, k_init, k_batch, *, lr, batch_size,
                steps, patience, eval_every, progress, max_time_s, recipe):
    from tqdm.auto import tqdm

    p0 = init(k_init, cfg)
    tx, step_fn, eval_sum = make_step(cfg, float(lr), tuple(float(w) for w in weights), **recipe)
    k_aug = jax.random.fold_in(k_batch, 0x7FFFFFFF)  # apart from the epochs' fold_in(k_batch, e)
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
        params, stats, opt_state, loss = step_fn(params, stats, opt_state, dev_data, idx,
                                                 jax.random.fold_in(k_aug, i))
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
