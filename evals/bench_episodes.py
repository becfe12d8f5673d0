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

``--layouts N``: instead, the multi-layout episodes of ``jaxssl run evals/random_homes.toml
--layouts N --arms HARAM+GCC,random``: the first N random homes' banks from the
cache (never built here: run the spec first), grouped by room count and stacked as
``jaxssl.eval.multi.run_layouts`` does (``group_inputs``), 100 orderings each. Per group and
arm it times ``run_episodes`` on the previous path (one jitted call per CPU device from
threads, the last vmapped group a remainder) and the current one (one SPMD program over the
devices, whole groups), each first call (compile + run) and a warm call, in CPU and wall
seconds, checks that every EpisodeTrace field is identical, and extrapolates to 1,000 homes.
Run it with one CPU device per core, as the ``jaxssl`` command does
(``XLA_FLAGS=--xla_force_host_platform_device_count=2``; set here if XLA_FLAGS is unset).

Usage: python evals/bench_episodes.py [--orderings 10000] [--loop 100] [--mlaram 3]
       [--replicate] [--cold]
       python evals/bench_episodes.py --layouts 10 [--arms HARAM+GCC,random]
       python evals/bench_episodes.py --mlp --orderings 1000 [--sklearn 5]
       python evals/bench_episodes.py --synthetic 10 [--arms HARAM,MLP]

``--mlp``: the thesis bank's MLP+AE arm (16-mic AE embeddings + geometry, D = 4228): one vmap
over the orderings (the previous path) vs ``jaxssl.eval.steps.episode_mode`` (2 orderings at a
time, ``sequential``), first and warm calls, every EpisodeTrace field compared; and the
thesis's own learner, scikit-learn's ``MLPClassifier`` with ``partial_fit`` per sample, on
``--sklearn`` orderings (CPU ms per ordering; its first-hit rate beside jaxssl's on the same
orderings: different initial weights, so they agree only in distribution).

``--synthetic N``: no cache needed. N synthetic homes (room counts 2-6 in turn; 125 samples
of 3 source spots per room, a centre per spot plus noise, in 1/255 steps; D = 4228 as the
16-mic AE + geometry features), 120 streamed samples x ``--orderings`` (100) orderings each,
stacked per room count as ``jaxssl.eval.multi.run_layouts`` does. Per arm (``HARAM``:
quantized, vigilance 0.965, threshold 0.02, 16 orderings per group; ``MLP``: hidden 100, Adam
lr 1e-4, 2 per group, the spec's settings) it times the first call (compile + run) and a warm
call of ``run_episodes`` per room count, in CPU and wall seconds, prints CPU s per home and
orderings/min, checks two episodes per group against single jitted episodes, and times the
peer (scikit-multilearn-ng MLARAM / scikit-learn MLPClassifier loops) on ``--peer`` orderings
of the first home. Only public API: the same script times an older checkout
(``PYTHONPATH=that/checkout``) for a before/after.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
if "--layouts" in sys.argv and "XLA_FLAGS" not in os.environ:  # one device per core, as jaxssl
    os.environ["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={os.cpu_count() or 1}"

import jax  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def thesis_inputs(arm_name=None):
    """X (of ``arm_name``, default the first arm: HARAM+AE 16 mics), rooms, stream indices,
    travel of the thesis spec (from the cache)."""
    from jaxssl.data import build_bank
    from jaxssl.eval import steps
    from jaxssl.eval.spec import load_spec
    from jaxssl.nn.autoencoder import select_training

    spec = load_spec(ROOT / "evals" / "thesis.toml")
    scene = steps.load_experiment_scene(spec.scene, spec.scene_overrides)
    bank = build_bank(scene, features=steps.needed_bank_features(spec.arms), progress=False)
    a = spec.autoencoder
    train_idx, stream_idx = select_training(a.policy, len(bank.room),
                                            key=jax.random.key(a.seed), n_held_out=a.n_train)
    if spec.n_stream is not None and spec.n_stream < len(stream_idx):
        pick = np.random.default_rng(spec.seed).permutation(len(stream_idx))[:spec.n_stream]
        stream_idx = np.sort(stream_idx[pick])
    emb, _ = steps.bank_embeddings(spec, bank, train_idx, cache_dir=None, progress=False)
    arm = spec.arms[0] if arm_name is None else next(a for a in spec.arms if a.name == arm_name)
    X = steps.arm_features(arm, bank, emb)
    return spec, arm, X, np.asarray(bank.room, np.int32), stream_idx, np.asarray(bank.travel)


def layouts_inputs(n_layouts, arm_names):
    """Homes 0..n_layouts-1 of evals/random_homes.toml as ``jaxssl.eval.multi.run_layouts``
    sees them: ``(spec, arms, homes, feats {arm: [X per home]}, groups {R: [home index]})``.
    Banks must be in the cache (raises FileNotFoundError naming the missing ones)."""
    from jaxssl.data.bank import bank_path, load_bank
    from jaxssl.eval.homes import stream_orders
    from jaxssl.eval.layouts import layout_scene, layout_settings
    from jaxssl.eval.spec import load_spec
    from jaxssl.eval.steps import arm_features, needed_bank_features
    from jaxssl.scene.random_homes import load_random_homes

    spec = load_spec(ROOT / "evals" / "random_homes.toml")
    arms = [a for a in spec.arms if a.name in arm_names]
    if any("ae" in a.features for a in arms):
        raise ValueError("--arms: the auto-encoder arms are not supported here")
    lay = spec.layouts
    settings = layout_settings(load_random_homes(lay.settings), lay.room_counts)
    need = needed_bank_features(arms)
    homes, feats, groups = [], {a.name: [] for a in arms}, {}
    for s in range(n_layouts):
        sc = layout_scene(settings, s, min_samples=lay.min_samples,
                          overrides=spec.scene_overrides or None)
        path = bank_path(sc, need)
        if not path.exists():
            raise FileNotFoundError(f"bank of home {s} not in the cache ({path}); run "
                                    f"`jaxssl run evals/random_homes.toml --layouts {n_layouts}`")
        bank = load_bank(path)
        h = {"n_samples": int(bank.n_samples), "rooms": np.asarray(bank.room, np.int32),
             "travel": np.asarray(bank.travel, np.float32)}
        h["stream"], h["orders"] = stream_orders(h["n_samples"], spec.n_stream, spec.orderings,
                                                 spec.seed, s)
        for a in arms:
            feats[a.name].append(arm_features(a, bank))
        groups.setdefault(int(sc.n_rooms), []).append(len(homes))
        homes.append(h)
    return spec, arms, homes, feats, groups


def layouts_main(args):
    """The ``--layouts`` benchmark (module docstring): old vs current episode path."""
    import jaxssl.explore.batch  # noqa: F401
    from jaxssl.eval.multi import group_inputs
    from jaxssl.eval.steps import episode_mode, episode_setup, make_learner
    from jaxssl.explore import run_episodes

    ep = sys.modules["jaxssl.explore.batch"]
    spec, arms, homes, feats, groups = layouts_inputs(args.layouts, args.arms.split(","))
    det, key = episode_setup(spec)
    from jaxssl._parallel import n_workers

    print(f"{args.layouts} homes x {spec.orderings} orderings, groups (rooms: homes) "
          f"{ {r: len(i) for r, i in sorted(groups.items())} }; jax {jax.__version__}, "
          f"{jax.local_device_count()} CPU devices, {n_workers()} parts (JAXSSL_THREADS); "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}, "
          f"JAX_COMPILATION_CACHE_DIR={os.environ.get('JAX_COMPILATION_CACHE_DIR')!r}; "
          f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)

    def timed(fn):
        t, c = time.perf_counter(), time.process_time()
        out = jax.device_get(fn())
        return out, time.process_time() - c, time.perf_counter() - t

    rows, all_same = [], True
    for arm in arms:
        for r, idx in sorted(groups.items()):
            xs, rooms, orders, travel = group_inputs(homes, feats[arm.name], idx)
            learner = make_learner(arm, orders.shape[-1])
            n_ep = orders.shape[0] * orders.shape[1]
            res = {}
            for path, spmd in [x for x in (("current", True), ("previous", False))
                               if x[0] in args.paths.split(",")]:  # current first:
                ep._SPMD = spmd  # the previous path then reuses its traces (fairer to it)
                run = functools.partial(run_episodes, jax.random.fold_in(key, r), learner, xs,
                                        rooms, orders, travel, detector=det,
                                        **episode_mode(arm))
                tr, c1, w1 = timed(run)
                best = (np.inf, np.inf)
                for _ in range(args.repeats):
                    tr, c, w = timed(run)
                    best = (min(best[0], c), min(best[1], w))
                res[path] = tr
                rows.append((arm.name, r, len(idx), n_ep, path, c1, w1, best[0], best[1],
                             os.getloadavg()[0]))
                print(f"{arm.name}, {r} rooms, {len(idx)} homes, {path}: first call "
                      f"{c1:.1f} CPU s / {w1:.1f} s, warm {best[0]:.2f} CPU s / {best[1]:.2f} s "
                      f"({best[0] / n_ep * 1e3:.2f} CPU ms/ordering), load "
                      f"{os.getloadavg()[0]:.1f}", flush=True)
            if len(res) == 2:
                same = all(np.array_equal(np.asarray(a), np.asarray(b),
                                          equal_nan=a.dtype.kind == "f")
                           for a, b in zip(res["current"], res["previous"], strict=True))
                all_same &= same
                print(f"  EpisodeTrace identical (every field): {same}", flush=True)
    ep._SPMD = True
    if args.reference:
        # the HARAM bench's path (evals/bench_haram.py: run_orderings, uint8, batch 16, the
        # orderings split over the devices by threads; it also returns the final states) on
        # home 0's features, in the same process and conditions: the learner's own rate
        from jaxssl.learn import run_orderings

        arm = next(a for a in arms if a.learner == "haram")
        h, x = homes[0], feats[arm.name][0]
        xq = np.round(x * np.float32(255)).astype(np.uint8)
        o = np.concatenate([h["orders"]] * -(-args.reference // spec.orderings))[:args.reference]
        lrn = make_learner(arm, o.shape[1])
        r0 = int(h["travel"].shape[0] - 1)
        run = functools.partial(run_orderings, lrn, xq, h["rooms"], o, n_rooms=r0, batch_size=16)
        _, c1, w1 = timed(run)
        best = (np.inf, np.inf)
        for _ in range(args.repeats):
            _, c, w = timed(run)
            best = (min(best[0], c), min(best[1], w))
        print(f"reference (bench_haram path: run_orderings uint8 batch 16, home 0, {len(o)} "
              f"orderings): first call {c1:.1f} CPU s / {w1:.1f} s, warm {best[0]:.2f} CPU s / "
              f"{best[1]:.2f} s = {best[0] / len(o) * 1e3:.2f} CPU ms/ordering, load "
              f"{os.getloadavg()[0]:.1f}", flush=True)

    print("\n| arm | path | first calls CPU s (wall s) | warm CPU s (wall s) | compile CPU s "
          "(first - warm) | warm CPU ms/ordering | 1,000 homes: CPU s | 1,000 homes: wall s "
          "on 2 cores |")
    print("|---|---|---|---|---|---|---|---|")
    for arm in arms:
        for path in ("previous", "current"):
            rr = [x for x in rows if x[0] == arm.name and x[4] == path]
            if not rr:
                continue
            c1, w1 = sum(x[5] for x in rr), sum(x[6] for x in rr)
            c2, w2 = sum(x[7] for x in rr), sum(x[8] for x in rr)
            n_ep = sum(x[3] for x in rr)
            per = c2 / n_ep
            comp = c1 - c2
            # 1,000 homes: the same compiles (one per room count; shapes grow, the program
            # does not) + 100,000 orderings at the warm rate; wall: the warm wall rate, the
            # compiles at their measured wall
            big_cpu = comp + per * 1000 * spec.orderings
            big_wall = (w1 - w2) + w2 / n_ep * 1000 * spec.orderings
            print(f"| {arm.name} | {path} | {c1:.1f} ({w1:.1f}) | {c2:.2f} ({w2:.2f}) | "
                  f"{comp:.1f} | {per * 1e3:.2f} | {big_cpu:.0f} | {big_wall:.0f} |")
    print(f"traces identical: {all_same}; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0 if all_same else 1


def sklearn_mlp_loop(X, rooms, orders, n_rooms, hidden, lr):
    """The thesis's own MLP: per ordering a fresh scikit-learn ``MLPClassifier`` (adam), per
    sample ``predict_proba`` -> rank (before the first fit: room order) -> ``partial_fit`` on
    that sample. Returns the 1-based rank of the true room ``[O, T]``."""
    import warnings

    from sklearn.neural_network import MLPClassifier

    ranks = np.zeros(orders.shape, np.int32)
    classes = np.arange(n_rooms)
    for o, order in enumerate(orders):
        clf = MLPClassifier(hidden_layer_sizes=(hidden,), solver="adam", learning_rate_init=lr,
                            random_state=o)
        fitted = False
        for t, i in enumerate(order):
            x = X[i][None]
            p = clf.predict_proba(x)[0] if fitted else np.zeros(n_rooms)
            rank = np.argsort(-p, kind="stable")
            ranks[o, t] = int(np.nonzero(rank == rooms[i])[0][0]) + 1
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                clf.partial_fit(x, [rooms[i]], classes=classes)
            fitted = True
    return ranks


def mlp_main(args):
    """``--mlp``: the thesis bank's MLP+AE arm, one vmap over the orderings (the previous
    path) vs the runner's :func:`jaxssl.eval.steps.episode_mode` (2 orderings at a time),
    and scikit-learn's MLPClassifier loop (the thesis's learner) on a few orderings."""
    from jaxssl.eval.steps import episode_mode, make_learner, make_orders
    from jaxssl.explore import run_episodes

    spec, arm, X, rooms, stream_idx, travel = thesis_inputs("MLP+AE")
    n_rooms = travel.shape[0] - 1
    orders = make_orders(stream_idx, args.orderings, spec.seed)
    key = jax.random.key(spec.seed)
    learner = make_learner(arm, len(stream_idx))
    print(f"MLP+AE on the thesis bank: X {X.shape}, {orders.shape[1]} steps, {n_rooms} rooms, "
          f"{args.orderings} orderings, params {arm.param_dict}; jax {jax.__version__}, "
          f"{jax.local_device_count()} CPU devices; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    res, rows = {}, []
    for path, kw in (("current", episode_mode(arm)), ("previous", {"sequential": False})):
        times = []
        for _ in range(1 + args.repeats):
            t, c = time.perf_counter(), time.process_time()
            tr = jax.device_get(run_episodes(key, learner, X, rooms, orders, travel, **kw))
            times.append((time.process_time() - c, time.perf_counter() - t))
        res[path] = tr
        best = min(times[1:])
        rows.append((path, kw, times[0], best))
        print(f"{path} {kw}: first call {times[0][0]:.1f} CPU s / {times[0][1]:.1f} s, warm "
              f"{best[0]:.2f} CPU s / {best[1]:.2f} s = {best[0] / args.orderings * 1e3:.1f} CPU "
              f"ms/ordering; first hit {np.mean(np.asarray(tr.hit_visit) == 1):.3f}", flush=True)
    same = all(np.array_equal(np.asarray(a), np.asarray(b))
               for a, b in zip(res["current"], res["previous"], strict=True))
    p = arm.param_dict
    o = orders[: args.sklearn]
    c = time.process_time()
    ranks = sklearn_mlp_loop(X, rooms, o, n_rooms, int(p["hidden"]), float(p["learning_rate"]))
    c_sk = (time.process_time() - c) / len(o)
    ours = np.asarray(res["current"].hit_visit)[: len(o)]
    cur = rows[0][3][0] / args.orderings
    print(f"scikit-learn MLPClassifier loop, {len(o)} orderings: {c_sk * 1e3:.0f} CPU ms/ordering"
          f"; first hit {np.mean(ranks == 1):.3f} (jaxssl on the same orderings "
          f"{np.mean(ours == 1):.3f}; different initial weights, so not equal draw for draw)")
    print("\n| path | first call CPU s (wall s) | warm CPU s (wall s) | CPU ms/ordering | x "
          "scikit-learn (CPU) |")
    print("|---|---|---|---|---|")
    print(f"| scikit-learn MLPClassifier loop ({len(o)} orderings) | - | - | {c_sk * 1e3:.0f} | 1 |")
    for path, kw, first, best in rows:
        print(f"| {path}: run_episodes({', '.join(f'{k}={v}' for k, v in kw.items())}) | "
              f"{first[0]:.1f} ({first[1]:.1f}) | {best[0]:.2f} ({best[1]:.2f}) | "
              f"{best[0] / args.orderings * 1e3:.1f} | {c_sk / (best[0] / args.orderings):.0f} |")
    print(f"EpisodeTrace identical (every field, current vs previous): {same}; current "
          f"{rows[1][3][0] / args.orderings / cur:.2f}x fewer CPU s than previous; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0 if same else 1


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


def synthetic_homes(n_homes, n_orderings, seed=0, n=125, dim=16 * 256 + 132, t=120):
    """``{R: (X [L, n, D], rooms [L, n], orders [L, O, t], travel [L, R+1, R+1])}`` of
    ``n_homes`` synthetic homes with 2-6 rooms in turn (module docstring)."""
    groups = {}
    for h in range(n_homes):
        r = 2 + h % 5
        rng = np.random.default_rng(seed + h)
        centres = rng.uniform(0.15, 0.85, (r * 3, dim))
        spot = np.arange(n) % (r * 3)
        x = np.clip(centres[spot] + 0.02 * rng.standard_normal((n, dim)), 0, 1)
        x = (np.round(x * 255) / 255).astype(np.float32)
        pos = rng.uniform(0, 10, (r + 1, 2))
        travel = np.linalg.norm(pos[:, None] - pos[None], axis=-1).astype(np.float32)
        orders = np.stack([rng.permutation(n)[:t] for _ in range(n_orderings)]).astype(np.int32)
        groups.setdefault(r, []).append((x, (spot // 3).astype(np.int32), orders, travel))
    return {r: tuple(np.stack(a) for a in zip(*hs, strict=True))
            for r, hs in sorted(groups.items())}


def synthetic_main(args):
    """``--synthetic N`` (module docstring): per-home cost of the HARAM and MLP arms."""
    from jaxssl import learn
    from jaxssl.explore import episode, run_episodes

    groups = synthetic_homes(args.synthetic, args.orderings)
    arms = {"HARAM": (lambda: learn.haram(vigilance=0.965, threshold=0.02, capacity=120,
                                          quantized=True), {"sequential": True}),
            "MLP": (lambda: learn.online_mlp(hidden=100, learning_rate=1e-4,
                                             key=jax.random.key(0)),
                    {"sequential": True, "batch_size": 2})}
    names = [a for a in args.arms.split(",") if a in arms]
    print(f"{args.synthetic} synthetic homes x {args.orderings} orderings x 120 steps, D 4228, "
          f"rooms {sorted(groups)}; jax {jax.__version__}, {jax.local_device_count()} CPU "
          f"devices; load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}", flush=True)
    ok, table = True, []
    for name in names:
        make, mode = arms[name]
        learner = make()
        first = warm = (0.0, 0.0)
        for r, (X, rooms, orders, travel) in groups.items():
            key = jax.random.key(r)
            times = []
            for _ in range(2):
                t, c = time.perf_counter(), time.process_time()
                tr = jax.device_get(run_episodes(key, learner, X, rooms, orders, travel, **mode))
                times.append((time.process_time() - c, time.perf_counter() - t))
            first = (first[0] + times[0][0], first[1] + times[0][1])
            warm = (warm[0] + times[1][0], warm[1] + times[1][1])
            keys = jax.random.split(key, orders.shape[0] * orders.shape[1])
            one = jax.jit(functools.partial(episode, learner=learner, always_found=True))
            for lay, o in ((0, 0), (len(X) - 1, orders.shape[1] - 1)):
                ref = one(keys[lay * orders.shape[1] + o], X=X[lay], rooms=rooms[lay],
                          order=orders[lay, o], travel=travel[lay])
                for f in ref._fields:
                    a, b = np.asarray(getattr(tr, f))[lay, o], np.asarray(getattr(ref, f))
                    same = (np.allclose(a, b, rtol=1e-5, atol=1e-6) if f == "scores"
                            else np.array_equal(a, b))
                    ok &= bool(same)
            print(f"{name}, {r} rooms, {len(X)} homes: first {times[0][0]:.1f} CPU s / "
                  f"{times[0][1]:.1f} s, warm {times[1][0]:.2f} CPU s / {times[1][1]:.2f} s; "
                  f"first hit {np.mean(np.asarray(tr.hit_visit) == 1):.3f}; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
        n_o = args.synthetic * args.orderings
        table.append((name, first, warm, n_o))
    x0, r0, o0, t0 = (a[0] for a in groups[min(groups)])
    peer = {}
    k = min(args.peer, args.orderings)
    if "HARAM" in names and k:
        keys = jax.random.split(jax.random.key(0), k)
        dt, _ = mlaram_loop(x0, r0, o0[:k], keys, 0.965, 0.02, t0.shape[0] - 1)
        peer["HARAM"] = ("skmultilearn-ng MLARAM loop", dt / k)
    if "MLP" in names and k:
        c = time.process_time()
        sklearn_mlp_loop(x0, r0, o0[:k], t0.shape[0] - 1, 100, 1e-4)
        peer["MLP"] = ("scikit-learn MLPClassifier loop", (time.process_time() - c) / k)
    print("\n| arm | first calls CPU s (wall s) | warm CPU s (wall s) | warm CPU s per home | "
          "orderings/min (wall) | peer CPU s per ordering | x peer |")
    print("|---|---|---|---|---|---|---|")
    for name, first, warm, n_o in table:
        pname, pt = peer.get(name, ("-", float("nan")))
        print(f"| {name} | {first[0]:.1f} ({first[1]:.1f}) | {warm[0]:.2f} ({warm[1]:.2f}) | "
              f"{warm[0] / args.synthetic:.2f} | {n_o / warm[1] * 60:,.0f} | {pname}: {pt:.2f} | "
              f"{pt / (warm[0] / n_o):.0f} |")
    print(f"single episodes agree: {ok}; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0 if ok else 1


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--orderings", type=int, default=10_000)
    p.add_argument("--loop", type=int, default=100, help="orderings timed in the Python loop")
    p.add_argument("--mlaram", type=int, default=3, help="orderings timed with MLARAM")
    p.add_argument("--replicate", action="store_true", help="time `jaxssl replicate` (warm)")
    p.add_argument("--cold", action="store_true", help="also time it with an empty cache")
    p.add_argument("--layouts", type=int, default=0,
                   help="multi-layout mode: the first N random homes (banks from the cache)")
    p.add_argument("--arms", default="HARAM+GCC,random", help="--layouts mode: arms to time")
    p.add_argument("--repeats", type=int, default=2, help="--layouts mode: warm calls per path")
    p.add_argument("--paths", default="current,previous",
                   help="--layouts mode: episode paths to time (current, previous)")
    p.add_argument("--reference", type=int, default=0,
                   help="--layouts mode: also time the HARAM bench's path (run_orderings) on "
                        "this many orderings of home 0")
    p.add_argument("--mlp", action="store_true",
                   help="MLP+AE mode: the MLP episode paths and scikit-learn's MLPClassifier")
    p.add_argument("--sklearn", type=int, default=5,
                   help="--mlp mode: orderings timed with scikit-learn's MLPClassifier")
    p.add_argument("--synthetic", type=int, default=0,
                   help="synthetic-homes mode: this many homes, no cache needed")
    p.add_argument("--peer", type=int, default=2,
                   help="--synthetic mode: orderings timed with the peer loops")
    args = p.parse_args(argv)
    if args.synthetic:
        if args.orderings == p.get_default("orderings"):
            args.orderings = 100
        if args.arms == p.get_default("arms"):
            args.arms = "HARAM,MLP"
        return synthetic_main(args)
    if args.layouts:
        return layouts_main(args)
    if args.mlp:
        return mlp_main(args)

    from jaxssl.eval.steps import make_learner, make_orders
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
    sys.exit(main())
