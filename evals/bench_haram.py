"""Benchmark: HARAM over many sample orderings vs scikit-multilearn-ng MLARAM.

The thesis-sized problem: 120 samples, D = 16*256 + 132 = 4228, 3 rooms,
vigilance 0.965, 1,000 orderings. Features (``--data``): ``synthetic`` (default;
13 source spots in 3 rooms, a centre per spot plus noise: nodes merge, the hard
case) or ``thesis`` (the 120 streamed samples' HARAM+AE 16-mic features of
evals/thesis.toml, from the cache as in bench_episodes.py: every sample commits its
own node), stored as 8-bit values (multiples of 1/255) so the float and the
uint8 (quantized) paths see identical inputs.

Peer: MLARAM, one fresh model per ordering, ``fit`` over the ordering plus
``predict_proba`` on every sample (the work of scores + update per step).
jaxssl: ``run_orderings`` (scores before each update, vmapped over orderings in
batches). Prints orderings/s, the ratio, peak memory, achieved memory
bandwidth against a measured copy bandwidth, and checks that the final
prototypes, labels and rankings agree with MLARAM on the orderings it ran.

The script re-executes itself once with ``GLIBC_TUNABLES=glibc.malloc.hugetlb=1``
(malloc asks for transparent huge pages, so XLA's ~1 GB of fresh output states
fault in 2 MiB instead of 4 KiB pages: measured ~4 us per 4 KiB fault in this VM,
i.e. ~1 ms per ordering); ``--no-hugepages`` keeps the default allocator.

Usage: python evals/bench_haram.py [--orderings 1000] [--mlaram 8] [--batch 8]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")
_HUGE = "glibc.malloc.hugetlb=1"
if ("--no-hugepages" not in sys.argv and __name__ == "__main__"
        and _HUGE not in os.environ.get("GLIBC_TUNABLES", "")):
    # glibc reads its tunables at process start only
    tun = ":".join(t for t in (os.environ.get("GLIBC_TUNABLES"), _HUGE) if t)
    os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, "GLIBC_TUNABLES": tun})

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxssl._parallel import n_workers  # noqa: E402
from jaxssl.learn import Learner, haram, run_orderings  # noqa: E402


def make_data(seed=0, n=120, dim=16 * 256 + 132, n_rooms=3, n_spots=13, noise=0.02):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0.1, 0.9, (n_spots, dim))
    spot_room = np.arange(n_spots) % n_rooms
    spot = rng.integers(0, n_spots, n)
    X = np.clip(centres[spot] + noise * rng.standard_normal((n, dim)), 0, 1)
    Xq = np.round(X * 255).astype(np.uint8)
    return Xq.astype(np.float64) / 255, Xq, spot_room[spot].astype(np.int32)


def thesis_data():
    """The thesis spec's streamed HARAM+AE 16-mic features, rounded to 1/255 (bench_episodes)."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from bench_episodes import thesis_inputs

    _, _, X, rooms, stream_idx, _ = thesis_inputs()
    Xq = np.round(np.clip(np.asarray(X, np.float64)[stream_idx], 0, 1) * 255).astype(np.uint8)
    return Xq.astype(np.float64) / 255, Xq, np.asarray(rooms)[stream_idx].astype(np.int32)


def peak_rss_mb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def copy_bandwidth_gbs(n_bytes=1 << 28, reps=5):
    a = np.ones(n_bytes, np.uint8)
    b = np.empty_like(a)
    best = np.inf
    for _ in range(reps):
        t = time.perf_counter()
        np.copyto(b, a)
        best = min(best, time.perf_counter() - t)
    return 2 * n_bytes / best / 1e9  # read + write


def run_mlaram(X, rooms, orders, vigilance, threshold):
    from skmultilearn.adapt import MLARAM, mlaram

    class StableNumpy:  # stable ties, as in tests/learn (see test_haram.py)
        def __getattr__(self, name):
            return getattr(np, name)

        @staticmethod
        def argsort(a, *args, **kwargs):
            return np.argsort(a, kind="stable")

    mlaram.numpy = StableNumpy()
    Y = np.eye(int(rooms.max()) + 1, dtype=np.int64)[rooms]
    models, probas = [], []
    t, c = time.perf_counter(), time.process_time()
    for o in orders:
        m = MLARAM(vigilance=vigilance, threshold=threshold)
        m.fit(X[o], Y[o].copy())
        probas.append(m.predict_proba(X[o]))
        models.append(m)
    return time.perf_counter() - t, time.process_time() - c, models, probas


def final_scores(learner, data, states):
    """Scores of every sample under each final state, ``[n_orderings, n, n_rooms]``."""
    d = jnp.asarray(data)
    one = jax.jit(lambda s: jax.lax.map(lambda x: learner.scores(s, x), d))
    n = jax.tree.leaves(states)[0].shape[0]
    return np.stack([np.asarray(one(jax.tree.map(lambda a, i=i: a[i], states)))
                     for i in range(n)])


def fill_counts(learner, X, rooms, orders):
    """Node + cluster rows present before each step, ``[n_orderings, n_steps]``."""
    probe = Learner(learner.init, learner.update,
                    lambda st, x: jnp.broadcast_to(st.n + st.n_clusters, (1,)).astype(jnp.float32))
    s, _ = run_orderings(probe, X, rooms, orders, n_rooms=3, batch_size=16)
    return np.asarray(s[..., 0])


def compiled(learner, data, rooms, orders, batch):
    """``orders -> run_orderings(...)`` (the public path: orderings split over the
    CPU devices as one SPMD program, ``jaxssl._parallel.over_devices``), compiled by one warm-up call on the
    same shapes."""
    f = lambda o: run_orderings(learner, data, rooms, o, n_rooms=3, batch_size=batch)  # noqa: E731
    jax.block_until_ready(f(orders))
    return f


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--orderings", type=int, default=1000)
    p.add_argument("--slow-orderings", type=int, default=200,
                   help="orderings timed for the float32 and hierarchical paths")
    p.add_argument("--mlaram", type=int, default=8, help="orderings timed for MLARAM")
    p.add_argument("--batch", type=int, default=16,
                   help="orderings vmapped per group (uint8 paths)")
    p.add_argument("--repeats", type=int, default=3,
                   help="timed runs per jaxssl path after the warm-up; the best is reported")
    p.add_argument("--batch-other", type=int, default=1,
                   help="orderings vmapped per group for float32 (1 = one at a time)")
    p.add_argument("--capacity", type=int, default=128,
                   help="HARAM node capacity (120 samples make at most 120 nodes)")
    p.add_argument("--vigilance", type=float, default=0.965)
    p.add_argument("--data", choices=("synthetic", "thesis"), default="synthetic",
                   help="synthetic spot clusters (nodes merge) or the thesis HARAM+AE 16-mic "
                        "features (from the cache; every sample its own node)")
    p.add_argument("--no-hugepages", action="store_true",
                   help="do not re-run with GLIBC_TUNABLES=glibc.malloc.hugetlb=1")
    args = p.parse_args(argv)

    X, Xq, rooms = make_data() if args.data == "synthetic" else thesis_data()
    n, dim = X.shape
    rng = np.random.default_rng(1)
    orders = np.stack([rng.permutation(n) for _ in range(args.orderings)]).astype(np.int32)
    print(f"problem ({args.data} features): {n} samples, D = {dim}, 3 rooms, vigilance {args.vigilance}, "
          f"{args.orderings} orderings; nproc = {os.cpu_count()}, jax {jax.__version__} "
          f"{jax.devices()[0].platform}; orderings split over {n_workers()} threads "
          f"(JAXSSL_THREADS) on {jax.local_device_count()} CPU devices; malloc huge pages "
          f"{'on' if _HUGE in os.environ.get('GLIBC_TUNABLES', '') else 'off'} (GLIBC_TUNABLES={os.environ.get('GLIBC_TUNABLES', '')!r}); "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}; load average "
          + " ".join(f"{v:.1f}" for v in os.getloadavg()))
    bw = copy_bandwidth_gbs()
    print(f"measured copy bandwidth (numpy, 256 MiB): {bw:.1f} GB/s")

    t_ml, c_ml, models, probas = run_mlaram(X, rooms, orders[: args.mlaram], args.vigilance,
                                            0.02)
    ml_rate, ml_cpu = args.mlaram / t_ml, c_ml / args.mlaram
    print(f"MLARAM: {args.mlaram} orderings in {t_ml:.2f} s = {ml_rate:.2f} orderings/s, "
          f"{ml_cpu * 1e3:.1f} CPU ms/ordering (peak RSS so far {peak_rss_mb():.0f} MB)")

    rows = []
    for name, learner, data, itemsize in [
        ("float32", haram(vigilance=args.vigilance, hierarchical=False, capacity=args.capacity),
         X.astype(np.float32), 4),
        ("uint8 (quantized)", haram(vigilance=args.vigilance, hierarchical=False,
                                     quantized=True, capacity=args.capacity), Xq, 1),
        ("uint8 + hierarchical", haram(vigilance=args.vigilance, hierarchical=True,
                                        quantized=True, capacity=args.capacity), Xq, 1),
    ]:
        fast = itemsize == 1
        n_ord = args.orderings if fast else args.slow_orderings
        batch = args.batch if fast else args.batch_other
        o = orders[:n_ord]
        t = time.perf_counter()  # compile (one warm-up run), then the timed runs
        f = compiled(learner, data, rooms, o, batch)
        t_compile = time.perf_counter() - t
        dt = cpu = np.inf  # best of --repeats timed runs (wall and CPU separately)
        for _ in range(args.repeats):
            scores = st = None  # free the previous run's outputs first
            t, c = time.perf_counter(), time.process_time()
            scores, st = jax.block_until_ready(f(o))
            dt = min(dt, time.perf_counter() - t)
            cpu = min(cpu, (time.process_time() - c) / n_ord)
        rate = n_ord / dt
        # agreement with MLARAM on the orderings it ran
        k = args.mlaram
        ok_proto = ok_rank = True
        fin = final_scores(learner, data, jax.tree.map(lambda a, k=k: a[:k], st))
        for i in range(k):
            m = models[i]
            nn = int(st.n[i])
            w = np.asarray(st.w[i, :nn]).astype(np.float64)
            if itemsize == 1:
                w = np.concatenate([w[:, :dim] / 255, 1 - (255 - w[:, dim:]) / 255], 1)
            ref = np.stack([q.vc for q in m.neurons])
            # float32 path: equal to MLARAM's float64 prototypes up to float32 rounding
            tol = 1e-6 if itemsize == 4 else 0
            ok_proto &= nn == len(m.neurons) and np.allclose(w, ref, rtol=0, atol=tol)
            ok_proto &= np.array_equal(np.asarray(st.labels[i, :nn]),
                                       np.stack([q.label for q in m.neurons]))
            mine = np.asarray(fin[i])[orders[i]]
            ok_rank &= np.array_equal(np.argsort(-mine, 1, kind="stable"),
                                      np.argsort(-probas[i], 1, kind="stable"))
        fills = fill_counts(learner, data, rooms, orders[:64]).mean(0)
        useful = fills.sum() * 2 * dim * itemsize  # one read of the filled prototypes per step
        rows.append((f"{name}, batch {batch}, {n_ord} orderings", rate, rate / ml_rate, rate * 60, t_compile,
                     useful * n_ord / dt / 1e9, ok_proto, ok_rank,
                     float(np.asarray(st.n).mean()), int(np.asarray(st.overflow).sum()), cpu))
        print(f"jaxssl {name} ({n_ord} orderings, batch {batch}): {rate:.0f} orderings/s ({rate / ml_rate:.0f}x MLARAM, "
              f"{rate * 60:.0f}/min), compile {t_compile:.1f} s, "
              f"useful bandwidth {rows[-1][5]:.1f} GB/s, {cpu * 1e3:.2f} CPU ms/ordering "
              f"({ml_cpu / cpu:.0f}x MLARAM per CPU second), mean nodes {rows[-1][8]:.1f}, "
              f"prototypes==MLARAM {ok_proto}, rankings==MLARAM {ok_rank}, "
              f"peak RSS {peak_rss_mb():.0f} MB")
        del scores, st

    print()
    # CPU ms per ordering: robust to a shared machine's load; jaxssl's runs use
    # every core (one part of the orderings per core), MLARAM one
    print("| path | orderings/s | x MLARAM | orderings/min | CPU ms/ordering | x MLARAM (CPU) "
          f"| compile s | useful GB/s (copy {bw:.1f}) | == MLARAM (prototypes / rankings) |")
    print("|---|---|---|---|---|---|---|---|---|")
    print(f"| MLARAM (skmultilearn-ng) | {ml_rate:.2f} | 1 | {ml_rate * 60:.0f} | "
          f"{ml_cpu * 1e3:.1f} | 1 | - | - | - |")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.0f} | {r[2]:.0f} | {r[3]:.0f} | {r[10] * 1e3:.2f} | "
              f"{ml_cpu / r[10]:.0f} | {r[4]:.1f} | {r[5]:.1f} | {r[6]} / {r[7]} |")
    print(f"peak RSS {peak_rss_mb():.0f} MB; mean nodes per ordering {rows[0][8]:.1f}, "
          f"overflows {rows[0][9]}")
    return 0 if all(r[6] and r[7] for r in rows[:2]) else 1


if __name__ == "__main__":
    sys.exit(main())
