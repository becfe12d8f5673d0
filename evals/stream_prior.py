"""How far below chance a learner that follows the rooms already seen falls in a random-homes stream.

Each random home's stream is ``n_stream`` samples drawn without replacement from a pool balanced
over its rooms, so a room seen more often so far is *less* likely to come next. This script
simulates the extreme case in plain NumPy: a ranker that puts first the room seen most often so
far (ties broken uniformly), on the pools of ``evals/random_homes.toml`` (126-135 samples, equal
per room). It prints its per-step first-hit rate at the given steps and its cumulative rate,
against chance ``1 / R``. A learner that only partly tracks the label counts (MLP+AE with Adam
lr 1e-4) sits between this ranker and chance.

``--mlp-bank BANK.npz`` adds the ablation: the thesis MLP (``jaxssl.learn.online_mlp``, hidden
100, Adam lr 1e-4, one step per sample) on *room-free* features shaped like that bank's: its
mean AE + geometry feature plus fresh Gaussian noise of the embeddings' spread, every sample new.
Labels come once without replacement from the balanced pool (the experiment's stream) and once
i.i.d. uniform. Only the first falls below chance, so the deficit is the stream's, not a
property of the features.

    python evals/stream_prior.py            # the pools of the 1,000-home run
    python evals/stream_prior.py --orderings 20000 --seed 1
    python evals/stream_prior.py --mlp-bank ~/.cache/jaxssl/banks/<key>.npz --mlp-rooms 6
"""

from __future__ import annotations

import argparse
import json

import numpy as np

# rooms -> pool size of the 1,000-home run (layouts.csv `n_samples`; equal count per room)
POOLS = {2: 126, 3: 126, 4: 132, 5: 135, 6: 126}


def balanced_streams(rng, n_rooms, pool, n_stream, orderings):
    """Room labels ``[orderings, n_stream]``: the first ``n_stream`` of a permuted pool of
    ``pool`` samples, ``pool / n_rooms`` per room (the experiment's without-replacement stream)."""
    labels = np.repeat(np.arange(n_rooms), pool // n_rooms)
    return rng.permuted(np.broadcast_to(labels, (orderings, pool)), axis=1)[:, :n_stream]


def count_ranker_hits(rng, n_rooms, pool, n_stream, orderings):
    """Per-step first-hit rate ``[n_stream]`` of the most-seen-room ranker (ties uniform)."""
    if pool % n_rooms:
        raise ValueError(f"pool: {pool} samples do not split equally over {n_rooms} rooms")
    if not 1 <= n_stream <= pool:
        raise ValueError(f"n_stream: expected 1..{pool}, got {n_stream}")
    streams = balanced_streams(rng, n_rooms, pool, n_stream, orderings)
    onehot = np.eye(n_rooms)[streams]  # [O, T, R]
    seen = np.cumsum(onehot, axis=1) - onehot  # counts before each step
    top = seen == seen.max(axis=2, keepdims=True)
    hit = np.sum(top * onehot, axis=2) / top.sum(axis=2)  # expected hit, ties uniform
    return hit.mean(axis=0)


def mlp_hits(key, mean_x, sd, labels, n_rooms, *, hidden=100, learning_rate=1e-4):
    """Per-step first-hit indicators ``[O, T]`` of the online MLP on room-free features.

    Args:
      key: ``jax.random`` key (initial weights from ``key``, features from its splits).
      mean_x: ``[D]`` the common feature; sample ``t`` is ``mean_x + sd * N(0, 1)``, fresh.
      sd: per-dimension spread of the noise.
      labels: ``[O, T]`` int room of each step.
      n_rooms: ``R``.
    """
    import jax
    import jax.numpy as jnp

    from jaxssl.learn import online_mlp

    k_init, k_x = jax.random.split(key)
    mean_x = jnp.asarray(mean_x, jnp.float32)
    labels = jnp.asarray(labels, jnp.int32)
    learner = online_mlp(hidden=hidden, learning_rate=learning_rate, key=k_init)

    def run(k, lab):
        def step(state, inp):
            t, y = inp
            x = mean_x + sd * jax.random.normal(jax.random.fold_in(k, t), mean_x.shape)
            hit = jnp.argmax(learner.scores(state, x)) == y
            return learner.update(state, x, y), hit
        state = learner.init(mean_x.shape[0], n_rooms)
        return jax.lax.scan(step, state, (jnp.arange(lab.shape[0]), lab))[1]

    keys = jax.random.split(k_x, labels.shape[0])
    return np.asarray(jax.jit(jax.vmap(run))(keys, labels))


def _bank_feature_stats(path):
    """Mean ``[D]`` of the MLP+AE arm's input on a bank (``jaxssl.eval.steps.arm_features``:
    16-mic AE embeddings, then geometry) and the embeddings' per-dimension spread."""
    from jaxssl.data.bank import load_bank
    from jaxssl.eval.spec import ArmSpec
    from jaxssl.eval.steps import arm_features

    try:
        bank = load_bank(path)
        emb = bank.features["ae"]
    except (OSError, KeyError, ValueError) as e:
        raise SystemExit(f"--mlp-bank: {path}: expected a jaxssl bank with the 'ae' feature "
                         f"({e!r})") from e
    arm = ArmSpec(name="MLP+AE", features=("ae", "geometry"), mics=16, learner="mlp",
                  params=(), groups=())
    x = arm_features(arm, bank, embeddings=emb)
    n_ae = int(np.prod(emb.shape[1:]))
    dev = x[:, :n_ae] - x[:, :n_ae].mean(0)
    return x.mean(0), float(np.sqrt(np.mean(np.sum(dev**2, axis=1)) / n_ae))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--orderings", type=int, default=10000, help="simulated orderings per pool")
    ap.add_argument("--stream", type=int, default=120, help="samples per stream")
    ap.add_argument("--steps", type=int, nargs="+", default=[2, 20, 60, 120])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the rates here")
    ap.add_argument("--mlp-bank", help="also run the MLP ablation on this bank's feature scale")
    ap.add_argument("--mlp-rooms", type=int, default=6, help="rooms of the MLP ablation")
    ap.add_argument("--mlp-orderings", type=int, default=1000)
    a = ap.parse_args(argv)
    if a.orderings < 1:
        ap.error(f"--orderings: expected >= 1, got {a.orderings}")
    if any(not 1 <= s <= a.stream for s in a.steps):
        ap.error(f"--steps: expected values in 1..{a.stream}, got {a.steps}")
    if a.mlp_bank and a.mlp_rooms not in POOLS:
        ap.error(f"--mlp-rooms: expected one of {sorted(POOLS)}, got {a.mlp_rooms}")
    if a.mlp_orderings < 1:
        ap.error(f"--mlp-orderings: expected >= 1, got {a.mlp_orderings}")
    rng = np.random.default_rng(a.seed)
    out = {}
    print("rooms pool chance " + " ".join(f"@{s:<5d}" for s in a.steps) + " cum")
    for r, pool in POOLS.items():
        h = count_ranker_hits(rng, r, pool, a.stream, a.orderings)
        out[r] = {"pool": pool, "chance": 1 / r, "cum": float(h.mean()),
                  **{f"@{s}": float(h[s - 1]) for s in a.steps}}
        print(f"{r:5d} {pool:4d} {1 / r:6.3f} " + " ".join(f"{h[s - 1]:6.3f}" for s in a.steps)
              + f" {h.mean():.3f}")
    if a.mlp_bank:
        r = a.mlp_rooms
        import jax

        mean_x, sd = _bank_feature_stats(a.mlp_bank)
        streams = {"without replacement": balanced_streams(rng, r, POOLS[r], a.stream,
                                                           a.mlp_orderings),
                   "iid uniform": rng.integers(0, r, (a.mlp_orderings, a.stream))}
        print(f"MLP on room-free features (|mean| {np.linalg.norm(mean_x):.1f}, sd {sd:.3f}), "
              f"{r} rooms, chance {1 / r:.3f}")
        for name, lab in streams.items():
            hits = mlp_hits(jax.random.PRNGKey(a.seed), mean_x, sd, lab, r)
            cum = hits.mean(1)
            ci = 1.96 * cum.std() / np.sqrt(len(cum))
            out[f"mlp {name}"] = {"rooms": r, "cum": float(cum.mean()), "ci95": float(ci),
                                  **{f"@{s}": float(hits[:, s - 1].mean()) for s in a.steps}}
            print(f"  labels {name:20s} cum {cum.mean():.4f} +- {ci:.4f} "
                  + " ".join(f"@{s} {hits[:, s - 1].mean():.3f}" for s in a.steps))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
