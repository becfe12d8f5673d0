"""Multi-layout experiments: many random homes, one pretrained auto-encoder, hierarchical CIs.

``run_layouts(spec)`` runs an :class:`~jaxssl.eval.spec.ExperimentSpec` with
``layouts`` (instead of ``scene``):

1. the evaluated homes are ``jaxssl.eval.layouts.layout_scene(settings, seed)``
   for ``seed in layouts.seed .. layouts.seed + n - 1`` (``samples_per_spot``
   raised per home to ``layouts.min_samples``; ``scene_overrides`` merged in;
   ``layouts.room_counts = "balanced"``: seed s has ``2 + s % 5`` rooms);
2. ``autoencoder.policy = "pretrained"``: ``autoencoder.n_train`` samples drawn
   at random from ``autoencoder.layouts`` *other* homes (seeds
   ``layout_seed ..``, disjoint from the evaluated ones, checked by the spec)
   train one auto-encoder (cached, ``jaxssl.nn.autoencoder.train``), which then
   encodes every evaluated home as its bank is built: the banks store the
   embeddings (bank feature ``'ae'``), never the evaluated homes' spectra
   (~2 MB instead of ~144 MB per home);
3. the missing banks are built first, all in one :func:`jaxssl.data.build_banks`
   call (one cache entry per home; with ``jobs > 1`` one set of worker processes
   for the whole run, layouts grouped by wall count), then loaded a few homes at a
   time; only the arms' feature matrices are kept, so memory does not grow with
   the embeddings;
4. each home streams ``n_stream`` of its samples (a seeded subset; all of them
   if it has fewer, the missing steps are padding) in ``orderings`` random
   orders; homes are grouped by room count and each group runs as one stacked
   batch (:func:`jaxssl.explore.run_episodes` with ``[L, n, D]`` inputs), every
   arm with the same orders and keys (paired comparison);
5. statistics: per-step metrics per (home, ordering); 95 % intervals by a
   hierarchical percentile bootstrap (homes, then orderings within each drawn
   home; :func:`jaxssl.eval.stats.hierarchical_bootstrap_ci`) and by the normal
   approximation pooled over homes x orderings; for all homes and per room
   count.

Files in the output folder: ``steps.csv`` (arm x n_rooms x metric x step;
``n_rooms = all`` pools every home), ``blocks.csv`` (wrong visits per block),
``layouts.csv`` (arm x home: mean over orderings of the headline metrics),
``summary.json`` (headline numbers, per room count, resolved config, timings)
and the figures (``jaxssl.eval.plots``).

References: issue 8 ("The experiment it enables"); Davison & Hinkley (1997)
sec. 3.8 (two-stage bootstrap).
"""

from __future__ import annotations

import os
import sys
import time

import jax
import numpy as np

from jaxssl import cache
from jaxssl.eval import metrics as M

__all__ = ["run_layouts", "headline_steps", "pretrained_autoencoder",
           "stream_orders", "group_inputs"]


def _say(msg, progress):
    if progress:
        print(msg, file=sys.stderr, flush=True)


def headline_steps(n_steps: int) -> list[int]:
    """Steps reported in tables and the room-count figure: 20, 60, 120 (those <= n_steps)."""
    return [t for t in (20, 60, 120) if t <= n_steps] or [int(n_steps)]


def pretrained_autoencoder(spec, banks, *, cache_dir=None, progress=True):
    """Train (or reuse) one auto-encoder on ``n_train`` samples drawn from ``banks``.

    Args:
      spec: the experiment spec (``spec.autoencoder`` hyper-parameters).
      banks: SampleBanks of the held-out homes (with ``'spectrum'``).

    Returns:
      ``(params, info)``; ``info['train']`` lists ``[bank index, sample index]`` pairs.
    """
    from jaxssl.nn import autoencoder as ae

    a = spec.autoencoder
    pool = [(b, i) for b, bank in enumerate(banks) for i in range(bank.n_samples)]
    if a.n_train > len(pool):
        raise ValueError(f"autoencoder.n_train: {a.n_train} samples requested but the "
                         f"{len(banks)} auto-encoder layouts have {len(pool)}")
    pick = sorted(np.random.default_rng(a.seed).permutation(len(pool))[:a.n_train].tolist())
    chosen = [pool[j] for j in pick]
    specs, groups = [], []
    for b, bank in enumerate(banks):
        idx = np.asarray([i for bb, i in chosen if bb == b], np.int64)
        if idx.size:
            s, g = ae.spectra_of(bank.features["spectrum"], idx)
            specs.append(s)
            groups.append(g + 100_000 * b)
    spectra, groups = np.concatenate(specs), np.concatenate(groups)
    params = ae.train(jax.random.key(a.seed), spectra, config=a.config, lr=a.lr,
                      batch_size=a.batch_size, steps=a.steps, val_fraction=a.val_fraction,
                      patience=a.patience, eval_every=a.eval_every,
                      freq_cutoff_hz=a.freq_cutoff_hz, fs=banks[0].fs, groups=groups,
                      cache_dir=cache_dir, progress=progress, max_time_s=a.max_time_s)
    from jaxssl.eval.steps import autoencoder_info

    return params, {"train": [[int(b), int(i)] for b, i in chosen],
                    "n_spectra": int(len(spectra))} | autoencoder_info(
                        ae.train.last_summary, ae.to_bytes(params))


def stream_orders(n_samples: int, n_stream, n_orderings: int, seed: int, layout_seed: int):
    """Stream subset and orderings of one home.

    Returns:
      ``(stream_idx [k], orders [n_orderings, k])`` with ``k = min(n_stream, n_samples)``
      (all samples when ``n_stream`` is None); seeded by ``(seed, layout_seed)`` so a home's
      orders do not depend on which other homes run.
    """
    rng = np.random.default_rng([int(seed), int(layout_seed)])
    if n_stream is None or n_stream >= n_samples:
        stream = np.arange(n_samples)
    else:
        stream = np.sort(rng.permutation(n_samples)[:n_stream])
    orders = np.stack([rng.permutation(stream) for _ in range(n_orderings)]).astype(np.int32)
    return stream, orders


def group_inputs(homes, feats, idx):
    """Stacked episode inputs of the homes ``idx`` (one room count, one arm).

    Args:
      homes: per-home dicts with ``n_samples``, ``rooms [n]``, ``travel [R+1, R+1]`` and
        ``orders [O, k]`` (:func:`stream_orders`).
      feats: per-home feature matrices ``[n, D]`` (indexed like ``homes``).
      idx: the homes of the group.

    Returns:
      ``(X [L, n_max, D] float32, rooms [L, n_max] int32, orders [L, O, t_max] int32,
      travel [L, R+1, R+1])``: samples and steps padded to the group's largest home
      (padded samples are zero and never streamed; padded steps are -1).
    """
    n_max = max(homes[i]["n_samples"] for i in idx)
    tg = max(homes[i]["orders"].shape[1] for i in idx)
    n_o = homes[idx[0]]["orders"].shape[0]
    xs = np.zeros((len(idx), n_max, feats[idx[0]].shape[1]), np.float32)
    rooms = np.zeros((len(idx), n_max), np.int32)
    orders = np.full((len(idx), n_o, tg), -1, np.int32)
    for j, i in enumerate(idx):
        h = homes[i]
        xs[j, : h["n_samples"]] = feats[i]
        rooms[j, : h["n_samples"]] = h["rooms"]
        orders[j, :, : h["orders"].shape[1]] = h["orders"]
    return xs, rooms, orders, np.stack([homes[i]["travel"] for i in idx])


def _feature_key(arm):
    return (arm.features, arm.mics, arm.gccfb_bands)


def _pad_steps(v, t):
    if v.shape[-1] == t:
        return v
    pad = np.full(v.shape[:-1] + (t - v.shape[-1],), np.nan)
    return np.concatenate([v, pad], axis=-1)


def _mean_at(v, t):
    """Mean over orderings of ``[L, O, T]`` values at 1-based step t -> ``[L]`` (NaN if absent)."""
    if t > v.shape[-1]:
        return np.full(v.shape[0], np.nan)
    col = v[:, :, t - 1]
    with np.errstate(invalid="ignore"):
        return np.nanmean(col, axis=1) if np.isfinite(col).any() else np.full(v.shape[0], np.nan)


def _head_cells(rows, steps):
    out = {}
    for r in rows:
        if r["step"] in steps and r["metric"] in ("first_hit", "second_hit", "first_hit_cum",
                                                   "second_hit_cum"):
            out[f"{r['metric']}@{r['step']}"] = {k: r[k] for k in (
                "mean", "ci_low", "ci_high", "boot_low", "boot_high", "n")}
    return out


def run_layouts(spec, *, orderings=None, out=None, jobs=None, cache_dir=None, figures=True,
                progress=True, print_table=True, prepare_only=False):
    """Run a multi-layout spec (see the module docstring); returns a ``RunResult``.

    ``prepare_only``: stop after steps 1-3 (banks, auto-encoder, embeddings, all cached per
    home; an interrupted call keeps every finished home) and write only
    ``prepare.json`` (homes and timings): a later run of the same spec, or with fewer
    ``--layouts``, then only loads them and runs the episodes.
    """
    from tqdm.auto import tqdm

    from jaxssl.data.bank import bank_path, build_banks, load_bank
    from jaxssl.eval.layouts import layout_scene, layout_settings
    from jaxssl.eval.steps import (
        RunResult,
        arm_features,
        episode_mode,
        episode_setup,
        jsonable,
        make_learner,
        needed_bank_features,
        prepare_run,
        run_environment,
        write_csv,
    )
    from jaxssl.explore import run_episodes
    from jaxssl.scene.random_homes import load_random_homes

    t_start = time.perf_counter()
    timings = {}
    spec, out = prepare_run(spec, orderings=orderings, out=out, cache_dir=cache_dir)
    lay = spec.layouts
    settings = layout_settings(load_random_homes(lay.settings), lay.room_counts)
    over = spec.scene_overrides or None

    def scenes_of(seeds):
        return [layout_scene(settings, s, min_samples=lay.min_samples, overrides=over)
                for s in seeds]

    feats = needed_bank_features(spec.arms, encoded=True)
    uses_ae = any("ae" in arm.features for arm in spec.arms)
    a = spec.autoencoder
    jobs = jobs or spec.jobs

    # ---- auto-encoder on held-out homes
    t = time.perf_counter()
    params, ae_info = None, {}
    if uses_ae:
        ae_seeds = list(range(a.layout_seed, a.layout_seed + a.layouts))
        _say(f"[jaxssl] auto-encoder: {a.n_train} samples of {a.layouts} held-out homes "
             f"(seeds {ae_seeds[0]}..{ae_seeds[-1]})", progress)
        ae_banks = build_banks(scenes_of(ae_seeds), ("spectrum",), cache_dir=cache_dir,
                               progress=progress, jobs=jobs)
        params, ae_info = pretrained_autoencoder(spec, ae_banks, cache_dir=cache_dir,
                                                 progress=progress)
        ae_info["layout_seeds"] = ae_seeds
        del ae_banks
    timings["autoencoder_s"] = time.perf_counter() - t

    # ---- banks: build the missing ones in one call (one set of worker processes), then
    # load -> features a few homes at a time
    t = time.perf_counter()
    seeds = lay.seeds
    _say(f"[jaxssl] banks of {len(seeds)} homes ({', '.join(feats)})", progress)
    scenes = scenes_of(seeds)
    paths = [str(bank_path(sc, feats, cache_dir=cache_dir, encoder=params)) for sc in scenes]
    hits = [os.path.exists(p) for p in paths]
    missing = [i for i, h in enumerate(hits) if not h]
    if missing:  # plan (bank_path) only the missing homes again, not all of them
        built = build_banks([scenes[i] for i in missing], feats, cache_dir=cache_dir,
                            progress=progress, jobs=jobs, keep=False, encoder=params)
        for i, p in zip(missing, built, strict=True):
            paths[i] = p
    t_bank = time.perf_counter() - t
    keys = {}
    for arm in spec.arms:
        keys.setdefault(_feature_key(arm), arm)
    X = {k: [] for k in keys}
    homes = []
    n_emb_cached = sum(hits) if uses_ae else 0  # embeddings are the banks' feature 'ae'
    bar = tqdm(total=len(seeds), desc="features" if not prepare_only else "checks",
               unit="home", disable=not progress, file=sys.stderr)
    for s, sc, path, hit in zip(seeds, scenes, paths, hits, strict=True):
        t0 = time.perf_counter()
        bank = load_bank(path)
        t_bank += time.perf_counter() - t0
        emb = bank.features["ae"] if uses_ae else None
        if not prepare_only:
            for k, arm in keys.items():
                X[k].append(arm_features(arm, bank, emb))
        homes.append({"seed": int(s), "name": sc.name, "n_rooms": int(sc.n_rooms),
                      "n_spots": int(len(sc.spots)),
                      "samples_per_spot": int(sc.samples_per_spot),
                      "n_samples": int(bank.n_samples),
                      "n_dropped": int(bank.meta.get("n_dropped", 0)),
                      "rooms": np.asarray(bank.room, np.int32),
                      "travel": np.asarray(bank.travel, np.float32),
                      "bank_cache_hit": hit})
        del bank
        bar.update()
    bar.close()
    timings["banks_s"] = t_bank  # building (with the encoding) and loading
    timings["features_s"] = time.perf_counter() - t - t_bank
    if prepare_only:
        timings["total_s"] = time.perf_counter() - t_start
        info = {"name": spec.name, "kind": "layouts-prepare", "n_layouts": len(homes),
                "layouts": [{k: v for k, v in h.items() if k not in ("rooms", "travel")}
                            for h in homes],
                "autoencoder": ae_info, "embeddings": {"cached_layouts": n_emb_cached},
                "timings": timings, "loadavg": list(os.getloadavg())}
        cache.save_json(out / "prepare.json", jsonable(info))
        _say(f"[jaxssl] prepared {len(homes)} homes in {timings['total_s']:.1f} s "
             f"(banks {t_bank:.1f} s)", progress)
        return RunResult(out=out, summary=info, traces={}, timings=timings)

    # ---- streams, grouped by room count
    for h in homes:
        h["stream"], h["orders"] = stream_orders(h["n_samples"], spec.n_stream, spec.orderings,
                                                 spec.seed, h["seed"])
    t_all = max(len(h["stream"]) for h in homes)
    groups = {}
    for i, h in enumerate(homes):
        groups.setdefault(h["n_rooms"], []).append(i)
    det, key = episode_setup(spec)

    t_eps = time.perf_counter()
    metrics = {arm.name: {} for arm in spec.arms}  # arm -> R -> {metric: [Lg, O, t_all]}
    arm_info = {arm.name: {"episodes_s": 0.0} for arm in spec.arms}
    bar = tqdm(total=len(spec.arms) * len(groups), desc="episodes", unit="group",
               disable=not progress, file=sys.stderr)
    for arm in spec.arms:
        k = _feature_key(arm)
        arm_info[arm.name]["dim"] = int(X[k][0].shape[1])
        for r, idx in sorted(groups.items()):
            bar.set_postfix_str(f"{arm.name}, {r} rooms")
            t1 = time.perf_counter()
            xs, rooms, orders, travel = group_inputs(homes, X[k], idx)
            learner = make_learner(arm, orders.shape[-1])
            tr = run_episodes(jax.random.fold_in(key, r), learner, xs, rooms, orders, travel,
                              detector=det, **episode_mode(arm))
            tr = jax.device_get(tr)
            metrics[arm.name][r] = {m: _pad_steps(v, t_all)
                                    for m, v in M.per_ordering_metrics(tr).items()}
            del tr
            arm_info[arm.name]["episodes_s"] += time.perf_counter() - t1
            bar.update()
    bar.close()
    timings["episodes_s"] = time.perf_counter() - t_eps

    # ---- statistics
    t = time.perf_counter()
    st = spec.stats
    steps = headline_steps(t_all)
    step_rows, block_rows, layout_rows = [], [], []
    head = {}
    order = [i for _, idx in sorted(groups.items()) for i in idx]
    for arm in spec.arms:
        per_r = metrics[arm.name]
        pooled = {m: np.concatenate([per_r[r][m] for r in sorted(per_r)]) for m in M.STEP_METRICS}
        head[arm.name] = {}
        for r_key, vals in [("all", pooled)] + [(r, per_r[r]) for r in sorted(per_r)]:
            extra = {"arm": arm.name, "n_rooms": r_key,
                     "n_layouts": int(vals["first_hit"].shape[0])}
            rows = M.summarize_values(vals, lead=2, extra=extra, level=st.level,
                                      n_boot=st.n_boot, seed=st.seed)
            step_rows += rows
            block_rows += M.summarize_blocks(vals["wrong_visits"], lead=2, extra=extra,
                                             block=st.block, level=st.level, n_boot=st.n_boot,
                                             seed=st.seed)
            head[arm.name][str(r_key)] = {"n_layouts": extra["n_layouts"],
                                          **_head_cells(rows, steps)}
        cols = {f"{m}@{s}": _mean_at(pooled[m], s) for m in ("first_hit", "second_hit")
                for s in steps}
        cols.update({f"{m}@{t_all}": _mean_at(pooled[m], t_all)
                     for m in ("first_hit_cum", "second_hit_cum")})
        for j, i in enumerate(order):
            h = homes[i]
            layout_rows.append({"arm": arm.name, "seed": h["seed"], "n_rooms": h["n_rooms"],
                                "n_samples": h["n_samples"], "n_stream": len(h["stream"]),
                                **{c: float(v[j]) for c, v in cols.items()}})
    timings["stats_s"] = time.perf_counter() - t

    write_csv(out / "steps.csv", step_rows)
    write_csv(out / "blocks.csv", block_rows)
    write_csv(out / "layouts.csv", layout_rows)
    for stale in ("wrong_visits_blocks.csv", "visits.csv"):  # single-scene files
        (out / stale).unlink(missing_ok=True)
    rooms_n = {str(r): len(idx) for r, idx in sorted(groups.items())}
    rand = {str(r): M.random_expectation(r) for r in sorted(groups)}
    mix = {m: float(np.mean([M.random_expectation(homes[i]["n_rooms"])[m] for i in order]))
           for m in ("first_hit", "second_hit", "wrong_visits_per_sample",
                     "wrong_visits_per_10")}
    timings["total_s"] = time.perf_counter() - t_start
    summary = {
        "name": spec.name, "kind": "layouts",
        "headline": head, "headline_steps": steps,
        "hit_rate_definitions": {
            "first_hit / second_hit": "per step: mean over homes x orderings of 'found in the "
                                      "user's room within 1 / 2 visits' for the t-th sample",
            "first_hit_cum / second_hit_cum": "cumulative (CIESSL-py Evaluator): per "
                                              "ordering the fraction of samples 1..t found "
                                              "within 1 / 2 visits, then the mean",
            "intervals": "ci_*: normal approximation pooled over homes x orderings; boot_*: "
                         "hierarchical percentile bootstrap (homes, then orderings)",
        },
        "random_expectation": mix, "random_expectation_by_rooms": rand,
        "n_layouts": len(homes), "n_layouts_by_rooms": rooms_n, "n_stream": t_all,
        "n_rooms": "2-6" if len(groups) > 1 else next(iter(groups)),
        "orderings": spec.orderings,
        "layouts": [{k: v for k, v in h.items() if k not in ("rooms", "travel", "stream",
                                                               "orders")}
                    | {"n_stream": int(len(h["stream"]))} for h in homes],
        "arms": arm_info, "autoencoder": ae_info,
        "embeddings": {"cached_layouts": n_emb_cached},
        "config": spec.resolved(), "timings": timings,
        "environment": run_environment() | {"loadavg": list(os.getloadavg())},
        "files": {"steps": "steps.csv", "blocks": "blocks.csv", "layouts": "layouts.csv"},
    }
    cache.save_json(out / "summary.json", jsonable(summary))
    if figures:
        from jaxssl.eval import plots

        t = time.perf_counter()
        _say("[jaxssl] figures", progress)
        summary["figures"] = plots.draw_all(out)
        timings["figures_s"] = time.perf_counter() - t
        timings["total_s"] = time.perf_counter() - t_start
        cache.save_json(out / "summary.json", jsonable(summary))
    if print_table:
        from jaxssl.eval import plots

        print(plots.rooms_table_text(summary))
        print(f"wrote {out} in {timings['total_s']:.1f} s")
    return RunResult(out=out, summary=summary, traces=metrics, timings=timings)
