"""Why does a fresh machine not reproduce the thesis run's auto-encoder arms?

Measurements on the thesis bank (``evals/thesis.toml``: the runner's 35 held-out AE samples):

* ``determinism``: train the runner's AE for ``--steps`` steps (cache off) ``--repeats`` times
  in this process and once in a child process; print each run's SHA-256 of the parameter
  bytes, best step and the validation losses, and whether they are bit-identical.
* ``fingerprint CHECKPOINT...``: the embeddings cache key (``jaxssl.eval.steps.bank_embeddings``:
  ``hash_key('embeddings-v1', sha256(params bytes), bank spectra)``) of each AE checkpoint, to
  compare with the recorded run's ``summary.json`` ``embeddings`` path — a bit-exact test of
  which parameters the recorded run encoded with.
* ``inputs``: the bank key, the spectra hash and the AE cache key the code on ``PYTHONPATH``
  computes (run it under an old worktree to compare versions).

Usage:
  JAX_PLATFORMS=cpu .venv/bin/python evals/diag_ae_repro.py determinism --steps 200
  JAX_PLATFORMS=cpu .venv/bin/python evals/diag_ae_repro.py fingerprint ~/.cache/jaxssl/autoencoder/*.msgpack
  JAX_PLATFORMS=cpu PYTHONPATH=/tmp/wt80 .venv/bin/python evals/diag_ae_repro.py inputs
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RECORDED = ROOT / "evals" / "results" / "thesis" / "summary.json"


def _sha(b: bytes, n: int = 16) -> str:
    return hashlib.sha256(b).hexdigest()[:n]


def load_ae_inputs(spec_path, cache_dir=None):
    """``(spec, bank, train spectra [k*16, 255, 255], groups)`` exactly as the runner builds them."""
    from jaxssl.data import build_bank
    from jaxssl.eval import steps
    from jaxssl.eval.spec import load_spec
    from jaxssl.nn import autoencoder as ae

    spec = load_spec(spec_path)
    scene = steps.load_experiment_scene(spec.scene, spec.scene_overrides)
    bank = build_bank(scene, features=steps.needed_bank_features(spec.arms),
                      cache_dir=cache_dir, progress=False)
    a = spec.autoencoder
    train_idx, _ = ae.select_training(a.policy, len(bank.room), key=jax.random.key(a.seed),
                                      n_held_out=a.n_train)
    x, groups = ae.spectra_of(bank.features["spectrum"], train_idx)
    return spec, bank, x, groups


def train_once(spec, bank, x, groups, steps):
    """The runner's ``ae.train`` call with ``steps`` and the cache off; a summary dict."""
    from jaxssl.nn import autoencoder as ae

    a = spec.autoencoder
    t = time.process_time()
    p = ae.train(jax.random.key(a.seed), x, config=a.config, lr=a.lr, batch_size=a.batch_size,
                 steps=steps, val_fraction=a.val_fraction, patience=a.patience,
                 eval_every=a.eval_every, freq_cutoff_hz=a.freq_cutoff_hz, fs=bank.fs,
                 groups=groups, use_cache=False, progress=False)
    s = ae.train.last_summary
    return {"params_sha": _sha(ae.to_bytes(p)), "best_step": s["best_step"],
            "best_val_loss": s["best_val_loss"],
            "cpu_s": round(time.process_time() - t, 1)}


def cmd_determinism(args):
    spec, bank, x, groups = load_ae_inputs(args.spec)
    print(f"AE inputs: {x.shape} spectra sha {_sha(x.tobytes())}; XLA_FLAGS="
          f"{os.environ.get('XLA_FLAGS', '')!r}", flush=True)
    runs = []
    for r in range(args.repeats):
        res = train_once(spec, bank, x, groups, args.steps)
        res["where"] = f"in-process #{r + 1}"
        runs.append(res)
        print(json.dumps(res), flush=True)
    if args.child:
        out = subprocess.run([sys.executable, __file__, "--spec", args.spec, "determinism",
                              "--steps", str(args.steps), "--repeats", "1", "--no-child",
                              "--json"], capture_output=True, text=True, check=True)
        res = json.loads(out.stdout.strip().splitlines()[-1])
        res["where"] = "child process"
        runs.append(res)
        print(json.dumps(res), flush=True)
    same = len({r["params_sha"] for r in runs}) == 1
    if args.json:
        print(json.dumps(runs[0]))
    else:
        print(f"bit-identical over {len(runs)} trainings: {same}")


def cmd_fingerprint(args):
    from jaxssl import cache

    _, bank, _, _ = load_ae_inputs(args.spec)
    spectra = np.asarray(bank.features["spectrum"])
    rec = json.loads(RECORDED.read_text())["embeddings"]["embeddings"]
    print(f"recorded run encoded with: {Path(rec).stem}")
    for path in args.checkpoints:
        b = Path(path).expanduser().read_bytes()
        k = cache.hash_key("embeddings-v1", hashlib.sha256(b).hexdigest(), spectra)
        print(f"{Path(path).stem}: embeddings key {k} {'== recorded' if k == Path(rec).stem else ''}")


def run_arms(spec, bank, emb, names):
    """The runner's episodes for the arms ``names`` on embeddings ``emb``; headline per arm
    (cumulative first / second hit at 20 and 120, in %)."""
    from jaxssl.eval import metrics as M
    from jaxssl.eval import steps
    from jaxssl.explore import run_episodes
    from jaxssl.nn import autoencoder as ae

    a = spec.autoencoder
    n = len(bank.room)
    _, stream_idx = ae.select_training(a.policy, n, key=jax.random.key(a.seed),
                                       n_held_out=a.n_train)
    if spec.n_stream is not None:  # identical to run_experiment's stream
        pick = np.random.default_rng(spec.seed).permutation(len(stream_idx))[:spec.n_stream]
        stream_idx = np.sort(stream_idx[pick])
    orders = steps.make_orders(stream_idx, spec.orderings, spec.seed)
    det, key = steps.episode_setup(spec)
    rooms = np.asarray(bank.room, np.int32)
    travel = np.asarray(bank.travel, np.float32)
    out = {}
    for arm in spec.arms:
        if arm.name not in names:
            continue
        X = steps.arm_features(arm, bank, emb)
        tr = jax.device_get(run_episodes(key, steps.make_learner(arm, len(stream_idx)), X,
                                         rooms, orders, travel, detector=det,
                                         sequential=arm.learner == "haram"))
        rows, _ = M.summarize(tr, arm=arm.name, level=spec.stats.level, n_boot=10,
                              seed=spec.stats.seed, block=spec.stats.block)
        h = steps.headline(rows, [arm.name], len(stream_idx))[arm.name]
        out[arm.name] = [round(100 * h[f"{m}_cum@{t}"]["mean"], 1)
                         for t in (20, len(stream_idx)) for m in ("first_hit", "second_hit")]
    return out


def cmd_arm(args):
    """Encode the bank with each checkpoint and run the AE arms (runner's stream/orderings)."""
    from jaxssl.nn import autoencoder as ae

    spec, bank, _, _ = load_ae_inputs(args.spec)
    names = args.arms.split(",")
    print("cumulative first@20 / second@20 / first@120 / second@120 (%)")
    for path in args.checkpoints:
        p = ae.load(Path(path).expanduser())
        emb = np.asarray(ae.encode(p, bank.features["spectrum"]), np.float32)
        t = time.process_time()
        res = run_arms(spec, bank, emb, names)
        print(json.dumps({"checkpoint": Path(path).stem, **res,
                          "cpu_s": round(time.process_time() - t, 1)}), flush=True)


def cmd_train(args):
    """Full runner training (its steps unless --steps) into --cache-dir; summary + fingerprint."""
    from jaxssl import cache
    from jaxssl.nn import autoencoder as ae

    spec, bank, x, groups = load_ae_inputs(args.spec)
    a = spec.autoencoder
    t = time.process_time()
    seed = a.seed if args.seed is None else args.seed  # the AE key only (same samples)
    p = ae.train(jax.random.key(seed), x, config=a.config, lr=a.lr, batch_size=a.batch_size,
                 steps=args.steps or a.steps, val_fraction=a.val_fraction,
                 patience=a.patience if args.patience is None else args.patience,
                 eval_every=a.eval_every, freq_cutoff_hz=a.freq_cutoff_hz, fs=bank.fs,
                 groups=groups, cache_dir=args.cache_dir, progress=False)
    s = ae.train.last_summary or {}
    b = ae.to_bytes(p)
    ek = cache.hash_key("embeddings-v1", hashlib.sha256(b).hexdigest(),
                        np.asarray(bank.features["spectrum"]))
    rec = Path(json.loads(RECORDED.read_text())["embeddings"]["embeddings"]).stem
    print(json.dumps({k: s.get(k) for k in ("cache_key", "best_step", "stopped_at_step",
                                            "best_val_loss", "skill_vs_mean")}))
    print(f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r} cpu {time.process_time() - t:.0f} s; "
          f"embeddings key {ek} (recorded {rec}: {'MATCH' if ek == rec else 'differs'})")


def cmd_inputs(args):
    import jaxssl
    from jaxssl import cache
    from jaxssl.nn import autoencoder as ae
    from jaxssl.nn.training import key_data

    spec, bank, x, groups = load_ae_inputs(args.spec, args.cache_dir)
    a = spec.autoencoder
    cfg = ae.resolve_config(a.config)
    hyper = {"lr": float(a.lr), "batch_size": int(a.batch_size), "steps": int(a.steps),
             "val_fraction": float(a.val_fraction), "patience": int(a.patience),
             "eval_every": int(a.eval_every), "freq_cutoff_hz": float(a.freq_cutoff_hz),
             "fs": float(bank.fs), "nfft": 1024, "optimizer": "adam", "version": 1}
    ck = cache.hash_key(ae.config_key(cfg), x, np.asarray(groups),
                        key_data(jax.random.key(a.seed)), hyper)
    print(f"code {jaxssl.__file__}")
    print(f"bank {bank.meta['bank_key']} (cache hit {bank.meta['cache_hit']})")
    print(f"all spectra sha {_sha(np.asarray(bank.features['spectrum']).tobytes())}")
    print(f"AE training spectra {x.shape} sha {_sha(x.tobytes())}")
    print(f"AE cache key {ck}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default=str(ROOT / "evals" / "thesis.toml"))
    sub = ap.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("determinism")
    d.add_argument("--steps", type=int, default=200)
    d.add_argument("--repeats", type=int, default=2)
    d.add_argument("--no-child", dest="child", action="store_false")
    d.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    f = sub.add_parser("fingerprint")
    f.add_argument("checkpoints", nargs="+")
    r = sub.add_parser("arm")
    r.add_argument("checkpoints", nargs="+")
    r.add_argument("--arms", default="HARAM+AE 16 mics")
    t = sub.add_parser("train")
    t.add_argument("--cache-dir", required=True, help="AE cache root (keep the shared one clean)")
    t.add_argument("--steps", type=int, default=None)
    t.add_argument("--patience", type=int, default=None, help="0: no early stopping")
    t.add_argument("--seed", type=int, default=None, help="AE key seed (default: the spec's)")
    i = sub.add_parser("inputs")
    i.add_argument("--cache-dir", default=None)
    args = ap.parse_args(argv)
    # subparser defaults for --spec placed before the subcommand
    {"determinism": cmd_determinism, "fingerprint": cmd_fingerprint, "inputs": cmd_inputs,
     "arm": cmd_arm, "train": cmd_train}[
        args.cmd](args)


if __name__ == "__main__":
    main()
