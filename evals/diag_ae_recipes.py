"""Auto-encoder recipes on the thesis lab, judged by what the learner downstream gets out of them.

For each recipe and seed (``evals/thesis.toml``: its bank, its 35 held-out samples, its 120
streamed samples and orderings):

* ``recon`` / ``recon_mean``: frequency-weighted reconstruction loss of ``--recon-spectra``
  streamed spectra (never trained on) next to that of the mean training spectrum, in the
  space the model reconstructs; ``skill`` = 1 - recon / recon_mean;
* ``nn1_room``: leave-one-out 1-NN room accuracy (L1) of the 16-mic codes of the streamed
  samples (what fast-learning ARAM with one node per sample approximates);
* ``first@20`` ... ``second@120``: the runner's HARAM+AE arm (``[[arms]]`` of the spec, the same
  learner, orderings and episode key), cumulative first / second hit after 20 and 120
  samples, for each ``--mics`` count;
* the training's own summary (validation loss, steps, seconds).

Rows are appended to ``OUT/rows.csv`` and ``OUT/rows.json`` as they finish, so a cut-off study
keeps what it measured. ``pca8`` is the linear reference (:mod:`jaxssl.nn.pca`, 8 components
per channel fitted on the held-out spectra).

Usage:
  JAX_PLATFORMS=cpu .venv/bin/python evals/diag_ae_recipes.py --recipes cos300,pca8 --seeds 0
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import os
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxssl import cache  # noqa: E402
from jaxssl.data import build_bank  # noqa: E402
from jaxssl.eval import metrics as M  # noqa: E402
from jaxssl.eval import steps  # noqa: E402
from jaxssl.eval.spec import load_spec  # noqa: E402
from jaxssl.explore import run_episodes  # noqa: E402
from jaxssl.nn import autoencoder as ae  # noqa: E402
from jaxssl.nn import pca  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

#: name -> ``jaxssl.nn.autoencoder.train`` keyword arguments (besides key, spectra, groups, fs).
RECIPES = {
    # the recorded thesis run's recipe before this study
    "const1500": dict(config="compact-std", lr=1e-3, steps=1500, patience=5, eval_every=100),
    "const300": dict(config="compact-std", lr=1e-3, steps=300, patience=0, eval_every=100),
    "cos300": dict(config="compact-std", lr=2e-3, steps=300, patience=0, eval_every=100,
                   schedule="cosine", warmup_steps=20),
    "cos600": dict(config="compact-std", lr=2e-3, steps=600, patience=0, eval_every=100,
                   schedule="cosine", warmup_steps=20),
    "cos300-shift4": dict(config="compact-std", lr=2e-3, steps=300, patience=0, eval_every=100,
                          schedule="cosine", warmup_steps=20, max_shift=4),
    "cos300-noise": dict(config="compact-std", lr=2e-3, steps=300, patience=0, eval_every=100,
                         schedule="cosine", warmup_steps=20, noise_std=0.05),
    "cos300-minmax": dict(config="compact", lr=2e-3, steps=300, patience=0, eval_every=100,
                          schedule="cosine", warmup_steps=20),
}
COLS = ["recipe", "seed", "xla_flags", "recon", "recon_mean", "skill", "nn1_room", "mics",
        "first@20", "second@20", "first@120", "second@120", "best_val_loss",
        "mean_spectrum_val_loss", "steps_run", "train_s", "cache_hit", "wall_s"]


def setup(spec_path):
    """The runner's spec, bank, held-out split and stream."""
    spec = load_spec(spec_path)
    scene = steps.load_experiment_scene(spec.scene, spec.scene_overrides)
    bank = build_bank(scene, features=steps.needed_bank_features(spec.arms), progress=True)
    a = spec.autoencoder
    train_idx, stream_idx = ae.select_training(a.policy, len(bank.room),
                                               key=jax.random.key(a.seed), n_held_out=a.n_train)
    if spec.n_stream is not None:  # identical to run_experiment's stream
        pick = np.random.default_rng(spec.seed).permutation(len(stream_idx))[:spec.n_stream]
        stream_idx = np.sort(stream_idx[pick])
    return spec, bank, train_idx, stream_idx


def loo_1nn_l1(X, y) -> float:
    """Leave-one-out 1-NN accuracy with the L1 distance."""
    X = np.asarray(X, np.float32)
    d = np.stack([np.abs(X - x).sum(1) for x in X])
    np.fill_diagonal(d, np.inf)
    return float(np.mean(y[np.argmin(d, 1)] == y))


def downstream(spec, bank, emb, stream_idx, mics, orderings):
    """The runner's HARAM+AE arm for each mic count: cumulative hit rates at 20 and 120 (%)."""
    arms = {arm.name: arm for arm in spec.arms}
    orders = steps.make_orders(stream_idx, orderings, spec.seed)
    det, key = steps.episode_setup(spec)
    rooms = np.asarray(bank.room, np.int32)
    travel = np.asarray(bank.travel, np.float32)
    out = {}
    for m in mics:
        arm = arms[f"HARAM+AE {m} mics"]
        X = steps.arm_features(arm, bank, emb)
        tr = jax.device_get(run_episodes(key, steps.make_learner(arm, orders.shape[1]), X, rooms,
                                         orders, travel, detector=det,
                                         **steps.episode_mode(arm)))
        r = {}
        for k, name in ((1, "first"), (2, "second")):
            c = M.cumulative_hit_rate(tr, k).mean(0)
            # after 20 samples (the last one of a shorter stream) and after the whole stream
            r[f"{name}@20"], r[f"{name}@120"] = 100 * float(c[min(20, len(c)) - 1]), 100 * float(c[-1])
        out[m] = r
    return out


def recon_losses(codes_fn, recon_fn, bank, train_idx, stream_idx, n_spectra, norm_fn):
    """Weighted reconstruction loss of ``n_spectra`` streamed spectra and of the mean training
    spectrum, both in the model's input space (``norm_fn``)."""
    sp = bank.features["spectrum"]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(stream_idx) * sp.shape[1], n_spectra, replace=False)
    s, m = stream_idx[pick // sp.shape[1]], pick % sp.shape[1]
    x = np.asarray(norm_fn(sp[s, m]), np.float64)
    tr = np.asarray(norm_fn(ae.spectra_of(sp, train_idx)[0]), np.float64)
    w = ae.freq_weights()[:, None]
    r = np.asarray(recon_fn(sp[s, m]), np.float64)
    return (float(np.mean(w * (r - x) ** 2)), float(np.mean(w * (tr.mean(0) - x) ** 2)))


def run_one(name, seed, spec, bank, train_idx, stream_idx, args):
    t0 = time.perf_counter()
    sp = bank.features["spectrum"]
    y = np.asarray(bank.room)[stream_idx]
    smoke = args.steps is not None and not name.startswith("pca")
    row = {"recipe": f"{name}@{args.steps}steps" if smoke else name, "seed": seed,
           "xla_flags": os.environ.get("XLA_FLAGS", "")}
    if name.startswith("pca"):
        k = int(name[3:])
        tr_spec, _ = ae.spectra_of(sp, train_idx)
        p = pca.fit_pca(tr_spec, k)
        emb = np.asarray(pca.encode_pca(p, sp), np.float32)  # [n, 16, k]

        def recon_fn(x):
            z = (x.reshape(len(x), -1).astype(np.float32) / 255 - p.mean) @ p.components.T
            return (p.mean + z @ p.components).reshape(x.shape)
        row["recon"], row["recon_mean"] = recon_losses(
            None, recon_fn, bank, train_idx, stream_idx, args.recon_spectra,
            lambda x: np.asarray(x, np.float32) / 255)
        row.update(steps_run=0, train_s=0.0, cache_hit=False)
    else:
        kw = dict(RECIPES[name])
        if args.steps is not None:  # a smoke run
            kw.update(steps=args.steps,
                      warmup_steps=min(kw.get("warmup_steps", 0), args.steps - 1),
                      eval_every=min(kw["eval_every"], args.steps))
        tr_spec, groups = ae.spectra_of(sp, train_idx)
        t = time.perf_counter()
        params = ae.train(jax.random.key(seed), tr_spec, groups=groups, fs=bank.fs,
                          progress=not args.quiet, **kw)
        s = ae.train.last_summary
        row.update(best_val_loss=s.get("best_val_loss"),
                   mean_spectrum_val_loss=s.get("mean_spectrum_val_loss"),
                   steps_run=s.get("stopped_at_step"), cache_hit=s.get("cache_hit"),
                   train_s=round(time.perf_counter() - t, 1))
        emb = np.asarray(ae.encode(params, sp), np.float32)
        row["recon"], row["recon_mean"] = recon_losses(
            None, lambda x: ae.reconstruct(params, x), bank, train_idx, stream_idx,
            args.recon_spectra, lambda x: ae.normalize_input(params, x))
    row["skill"] = 1 - row["recon"] / row["recon_mean"]
    row["nn1_room"] = 100 * loo_1nn_l1(emb[stream_idx].reshape(len(stream_idx), -1), y)
    rows = []
    for m, r in downstream(spec, bank, emb, stream_idx, args.mics, args.orderings).items():
        rows.append({**row, "mics": m, **r, "wall_s": round(time.perf_counter() - t0, 1)})
    return rows


def append(out: Path, rows):
    out.mkdir(parents=True, exist_ok=True)
    f = out / "rows.csv"
    new = not f.exists()
    with open(f, "a", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLS, extrasaction="ignore")
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: (round(v, 5) if isinstance(v, float) else v) for k, v in r.items()})
    j = out / "rows.json"
    old = json.loads(j.read_text()) if j.exists() else []
    cache.save_json(j, old + rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "evals" / "thesis.toml"))
    ap.add_argument("--recipes", default="cos300,pca8",
                    help=f"comma-separated: {', '.join(RECIPES)}, pcaK")
    ap.add_argument("--seeds", default="0", help="comma-separated auto-encoder seeds")
    ap.add_argument("--mics", default="16", help="comma-separated mic counts (arms of the spec)")
    ap.add_argument("--orderings", type=int, default=100)
    ap.add_argument("--recon-spectra", type=int, default=64)
    ap.add_argument("--out", default=str(ROOT / "evals" / "results" / "ae_recipes"))
    ap.add_argument("--steps", type=int, default=None,
                    help="override every recipe's training steps (smoke runs; not a recipe)")
    ap.add_argument("--quiet", action="store_true")
    args = ap.parse_args(argv)
    args.mics = [int(m) for m in args.mics.split(",")]
    names = args.recipes.split(",")
    for n in names:
        if n not in RECIPES and not (n.startswith("pca") and n[3:].isdigit()):
            raise SystemExit(f"--recipes: unknown recipe {n!r} (known: {', '.join(RECIPES)}, pcaK)")
    cache.enable_compile_cache(None)
    spec, bank, train_idx, stream_idx = setup(args.spec)
    spec = dataclasses.replace(spec, orderings=args.orderings)
    for name in names:
        for seed in ([0] if name.startswith("pca") else [int(s) for s in args.seeds.split(",")]):
            rows = run_one(name, seed, spec, bank, train_idx, stream_idx, args)
            append(Path(args.out), rows)
            for r in rows:
                print(" ".join(f"{k}={r[k]:.4g}" if isinstance(r.get(k), float) else
                               f"{k}={r.get(k)}" for k in COLS), flush=True)


if __name__ == "__main__":
    main()
