"""Benchmark: exploration episodes of HARAM+AE on the thesis bank, and the whole replication.

Compares, on the same features (the thesis bank's AE embeddings of 16 mics + the
geometry feature, 120 streamed samples, 3 rooms, perfect detector):

1. ``jaxssl.explore.run_episodes``: N orderings vmapped and jitted (default 10,000);
2. a plain Python loop over orderings calling one jitted ``episode`` per ordering
   (same learner; timed on a subset and extrapolated);
3. the user's alternative: a Python loop with scikit-multilearn-ng ``MLARAM`` (fresh model
   per ordering; per sample ``predict_proba`` -> rank -> visit -> ``fit`` on that sample),
   timed on a few orderings and extrapolated. Its rankings use the same tie-breaking
   draws as the episode, so the hit sequences can be compared with flat HARAM
   (``hierarchical=False``, the MLARAM rule): the agreement is printed.
4. optionally (``--replicate``) the whole ``jaxssl replicate`` in a subprocess with the
   caches as they are (warm after one run), and (``--cold``) with an empty cache.

Needs the thesis bank and auto-encoder in the cache (run ``jaxssl replicate`` once).
Usage: python evals/bench_episodes.py [--orderings 10000] [--loop 100] [--mlaram 3]
       [--replicate] [--cold]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def thesis_inputs():
    """X (HARAM+AE 16 mics), rooms, stream indices, travel of the thesis spec (from the cache)."""
    from jaxssl.data import build_bank
    from jaxssl.eval import runner
    from jaxssl.eval.spec import load_spec
    from jaxssl.nn.autoencoder import select_training

    spec = load_spec(ROOT / "evals" / "thesis.toml")
    scene = runner.load_experiment_scene(spec.scene, spec.scene_overrides)
    bank = build_bank(scene, features=runner._needed_bank_features(spec.arms), progress=False)
    a = spec.autoencoder
    train_idx, stream_idx = select_training(a.policy, len(bank.room),
                                            key=jax.random.key(a.seed), n_held_out=a.n_train)
    if spec.n_stream is not None and spec.n_stream < len(stream_idx):
        pick = np.random.default_rng(spec.seed).permutation(len(stream_idx))[:spec.n_stream]
        stream_idx = np.sort(stream_idx[pick])
    emb, _ = runner._embeddings(spec, bank, train_idx, cache_dir=None, progress=False)
    arm = spec.arms[0]
    X = runner.arm_features(arm, bank, emb)
    return spec, arm, X, np.asarray(bank.room, np.int32), stream_idx, np.asarray(bank.travel)


def mlaram_loop(X, rooms, orders, keys, vigilance, threshold, n_rooms):
    """Episodes with skmultilearn-ng MLARAM; returns (seconds, hit_visit [O, T])."""
    from skmultilearn.adapt import MLARAM

    X = np.asarray(X, np.float64)
    eye = np.eye(n_rooms, dtype=np.int64)
    hits = np.zeros(orders.shape, np.int32)
    t0 = time.perf_counter()
    for o, (order, key) in enumerate(zip(orders, keys, strict=True)):
        u = np.asarray(jax.random.uniform(key, (order.shape[0], 2, n_rooms), dtype=np.float32))
        m = MLARAM(vigilance=vigilance, threshold=threshold)
        for t, i in enumerate(order):
            if t == 0:
                primary = np.zeros(n_rooms)
            elif len(m.neurons) == 1:  # MLARAM.predict_proba fails on a single neuron
                primary = -np.asarray(m.neurons[0].label, float).reshape(-1)[:n_rooms]
            else:
                primary = -np.asarray(m.predict_proba(X[i:i + 1])).reshape(-1)[:n_rooms]
            ranking = np.lexsort((u[t, 0], primary))
            hits[o, t] = int(np.nonzero(ranking == rooms[i])[0][0]) + 1
            m.fit(X[i:i + 1], eye[rooms[i]][None].copy())
    return time.perf_counter() - t0, hits


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--orderings", type=int, default=10_000)
    p.add_argument("--loop", type=int, default=100, help="orderings timed in the Python loop")
    p.add_argument("--mlaram", type=int, default=3, help="orderings timed with MLARAM")
    p.add_argument("--replicate", action="store_true", help="time `jaxssl replicate` (warm)")
    p.add_argument("--cold", action="store_true", help="also time it with an empty cache")
    args = p.parse_args(argv)

    from jaxssl.eval.runner import make_learner, make_orders
    from jaxssl.explore import episode, run_episodes

    spec, arm, X, rooms, stream_idx, travel = thesis_inputs()
    n_rooms = travel.shape[0] - 1
    T = len(stream_idx)
    from jaxssl._parallel import n_workers

    print(f"nproc {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}; X {X.shape}, "
          f"{T} steps, {n_rooms} rooms, jax {jax.__version__}, {n_workers()} threads; "
          f"arm {arm.name} params {arm.param_dict}")
    orders = make_orders(stream_idx, args.orderings, spec.seed)
    key = jax.random.key(spec.seed)
    rows = []
    for name, kw in (("HARAM (hierarchical)", {}), ("flat HARAM (MLARAM rule)",
                                                     {"hierarchical": False})):
        learner = make_learner(dataclasses.replace(arm, params=arm.params + tuple(kw.items())), T)
        # the runner's path: groups of 16 vmapped orderings in a lax.map, split over the cores
        times = []
        for _ in range(2):  # first call compiles, second is warm
            t = time.perf_counter()
            tr = run_episodes(key, learner, X, rooms, orders, travel, sequential=True)
            hv = np.asarray(tr.hit_visit)
            times.append(time.perf_counter() - t)
        rows.append((f"jaxssl run_episodes, {name}", args.orderings, times[1],
                     args.orderings / times[1],
                     f"first call incl. compile {times[0]:.1f} s; first-hit "
                     f"{np.mean(hv == 1):.3f}"))
        print(rows[-1], flush=True)
        if kw:
            flat_learner, flat_hv = learner, hv

    keys = jax.random.split(key, args.orderings)
    one = jax.jit(lambda k, o: episode(k, flat_learner, X, rooms, o, travel))
    np.asarray(one(keys[0], orders[0]).travel)  # compile
    n = min(args.loop, args.orderings)
    t = time.perf_counter()
    loop_hv = [np.asarray(one(keys[i], orders[i]).hit_visit) for i in range(n)]
    dt = time.perf_counter() - t
    same = np.mean(np.stack(loop_hv) == flat_hv[:n])
    rows.append(("Python loop of jitted episode, flat HARAM", n, dt, n / dt,
                 f"hit sequences == vmapped: {same:.1%}"))
    print(rows[-1], flush=True)

    k = min(args.mlaram, args.orderings)
    p0 = arm.param_dict
    dt, ml_hv = mlaram_loop(X, rooms, orders[:k], keys[:k], p0.get("vigilance", 0.965),
                            p0.get("threshold", 0.02), n_rooms)
    agree = np.mean(ml_hv == flat_hv[:k])
    rows.append(("skmultilearn-ng MLARAM loop", k, dt, k / dt,
                 f"hit visits == flat HARAM: {agree:.1%} of steps"))

    ml_rate = rows[-1][3]
    print("\n| path | orderings timed | seconds | orderings/s | time for 10,000 | x MLARAM | note |")
    print("|---|---|---|---|---|---|---|")
    for name, n_o, dt, rate, note in rows:
        print(f"| {name} | {n_o} | {dt:.2f} | {rate:.1f} | {10_000 / rate:.1f} s | "
              f"{rate / ml_rate:.0f} | {note} |")

    if args.replicate or args.cold:
        runs = [("warm", None)] if args.replicate else []
        if args.cold:
            runs.append(("cold", tempfile.mkdtemp(prefix="jaxssl-cold-")))
        for label, cache_dir in runs:
            env = dict(os.environ)
            if cache_dir:
                env["JAXSSL_CACHE"] = cache_dir
            out = tempfile.mkdtemp(prefix=f"jaxssl-rep-{label}-")
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "jaxssl.cli", "replicate", "--out", out,
                                "--quiet"], env=env, capture_output=True, text=True)
            dt = time.perf_counter() - t
            print(f"\njaxssl replicate ({label} cache): {dt:.1f} s, exit {r.returncode}")
            print(r.stdout[-3000:])
            if r.returncode:
                print(r.stderr[-3000:])


if __name__ == "__main__":
    main()
