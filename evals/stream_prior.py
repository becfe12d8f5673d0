"""How far below chance a learner that follows the rooms already seen falls in a random-homes stream.

Each random home's stream is ``n_stream`` samples drawn without replacement from a pool balanced
over its rooms, so a room seen more often so far is *less* likely to come next. This script
simulates the extreme case in plain NumPy: a ranker that puts first the room seen most often so
far (ties broken uniformly), on the pools of ``evals/random_homes.toml`` (126-135 samples, equal
per room). It prints its per-step first-hit rate at the given steps and its cumulative rate,
against chance ``1 / R``. A learner that only partly tracks the label counts (MLP+AE with Adam
lr 1e-4) sits between this ranker and chance.

    python evals/stream_prior.py            # the pools of the 1,000-home run
    python evals/stream_prior.py --orderings 20000 --seed 1
"""

from __future__ import annotations

import argparse
import json

import numpy as np

# rooms -> pool size of the 1,000-home run (layouts.csv `n_samples`; equal count per room)
POOLS = {2: 126, 3: 126, 4: 132, 5: 135, 6: 126}


def count_ranker_hits(rng, n_rooms, pool, n_stream, orderings):
    """Per-step first-hit rate ``[n_stream]`` of the most-seen-room ranker (ties uniform)."""
    if pool % n_rooms:
        raise ValueError(f"pool: {pool} samples do not split equally over {n_rooms} rooms")
    if not 1 <= n_stream <= pool:
        raise ValueError(f"n_stream: expected 1..{pool}, got {n_stream}")
    labels = np.repeat(np.arange(n_rooms), pool // n_rooms)
    streams = rng.permuted(np.broadcast_to(labels, (orderings, pool)), axis=1)[:, :n_stream]
    onehot = np.eye(n_rooms)[streams]  # [O, T, R]
    seen = np.cumsum(onehot, axis=1) - onehot  # counts before each step
    top = seen == seen.max(axis=2, keepdims=True)
    hit = np.sum(top * onehot, axis=2) / top.sum(axis=2)  # expected hit, ties uniform
    return hit.mean(axis=0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--orderings", type=int, default=10000, help="simulated orderings per pool")
    ap.add_argument("--stream", type=int, default=120, help="samples per stream")
    ap.add_argument("--steps", type=int, nargs="+", default=[2, 20, 60, 120])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the rates here")
    a = ap.parse_args(argv)
    if a.orderings < 1:
        ap.error(f"--orderings: expected >= 1, got {a.orderings}")
    if any(not 1 <= s <= a.stream for s in a.steps):
        ap.error(f"--steps: expected values in 1..{a.stream}, got {a.steps}")
    rng = np.random.default_rng(a.seed)
    out = {}
    print("rooms pool chance " + " ".join(f"@{s:<5d}" for s in a.steps) + " cum")
    for r, pool in POOLS.items():
        h = count_ranker_hits(rng, r, pool, a.stream, a.orderings)
        out[r] = {"pool": pool, "chance": 1 / r, "cum": float(h.mean()),
                  **{f"@{s}": float(h[s - 1]) for s in a.steps}}
        print(f"{r:5d} {pool:4d} {1 / r:6.3f} " + " ".join(f"{h[s - 1]:6.3f}" for s in a.steps)
              + f" {h.mean():.3f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
