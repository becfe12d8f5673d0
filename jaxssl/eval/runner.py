"""The experiment runner: scene -> bank -> auto-encoder -> features -> episodes -> metrics -> files.

(Specs with random ``layouts`` instead of a ``scene`` go to :func:`jaxssl.eval.multi.run_layouts`.)

``run_experiment(spec)`` executes every arm of an :class:`~jaxssl.eval.spec.ExperimentSpec`:

1. load the scene (``jaxssl.scene.scene_from_spec`` on the scene TOML with the
   spec's ``scene_overrides`` merged in, so the bank cache key sees them);
2. build (or reuse) the SampleBank (``jaxssl.data.build_bank``) with the
   features the arms need;
3. split the samples with the auto-encoder policy
   (``jaxssl.nn.autoencoder.select_training``): the held-out samples train the
   auto-encoder and are excluded from *every* arm's stream (the thesis: 35
   train, 120 stream);
4. train (or reuse) the auto-encoder and encode every channel of every sample
   (embeddings cached under ``<cache>/embeddings``);
5. per arm, build ``X [n, D]`` in [0, 1] (AE embeddings of the arm's uniform mic
   subset, GCC-PHAT / GCCFB of the pairs within the subset, the geometry
   feature; concatenated in the arm's order) and run all orderings vmapped
   (:func:`jaxssl.explore.run_episodes`); every arm sees the same orderings
   and the same episode key (paired comparison);
6. write ``steps.csv``, ``blocks.csv``, ``wrong_visits_blocks.csv``,
   ``visits.csv``, ``summary.json`` and the figures; print a table.

References: thesis seeds/000 chapter 4 (protocol: 35 AE samples, 120 streamed,
100 random orderings, 95 % bands).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import os
import sys
import time
import tomllib
from pathlib import Path

import jax
import numpy as np

from jaxssl import cache
from jaxssl.eval import metrics as M
from jaxssl.eval.layouts import _deep_merge
from jaxssl.eval.spec import ArmSpec, ExperimentSpec

__all__ = ["run_experiment", "load_experiment_scene", "arm_features", "make_learner",
           "prepare_run", "episode_setup",
           "make_orders", "headline", "format_table", "THESIS_HEADLINE", "RunResult"]

# Thesis section 4 / chapter 5: HARAM+AE, 16 mics.
THESIS_HEADLINE = {"first_hit": {20: 0.67, 120: 0.90}, "second_hit": {20: 0.84, 120: 0.96}}


@dataclasses.dataclass
class RunResult:
    """What :func:`run_experiment` produced: output folder, summary dict, per-arm traces."""

    out: Path
    summary: dict
    traces: dict
    timings: dict


def _say(msg, progress):
    if progress:
        print(msg, file=sys.stderr, flush=True)


def load_experiment_scene(scene_path, overrides=None):
    """The scene of an experiment: the scene TOML with ``overrides`` deep-merged in."""
    from jaxssl.scene import load_scene, scene_from_spec

    scene_path = Path(scene_path)
    if not overrides:
        return load_scene(scene_path)
    if not scene_path.is_file():
        raise FileNotFoundError(f"{scene_path}: scene file not found")
    raw = tomllib.loads(scene_path.read_text())
    return scene_from_spec(_deep_merge(raw, overrides), path=scene_path)


def _needed_bank_features(arms, encoded: bool = False) -> tuple[str, ...]:
    """The bank features the arms read: an arm's ``'ae'`` needs the spectra (the auto-encoder
    is trained on the bank's own samples), or with ``encoded`` the bank's embeddings
    (feature ``'ae'``, a pretrained auto-encoder)."""
    from jaxssl.data.bank import FEATURES

    need = set()
    for a in arms:
        for f in a.features:
            need.add("spectrum" if f == "ae" and not encoded else f)
    return tuple(f for f in FEATURES if f in need)


def make_orders(stream_idx, n_orderings: int, seed: int) -> np.ndarray:
    """``[n_orderings, len(stream_idx)]`` int32 random permutations of the stream samples."""
    rng = np.random.default_rng(seed)
    s = np.asarray(stream_idx)
    return np.stack([rng.permutation(s) for _ in range(n_orderings)]).astype(np.int32)


def _pair_rows(n_mics: int, subset: np.ndarray, pairs=None) -> np.ndarray:
    from jaxssl.arrays import mic_pairs

    pairs = mic_pairs(n_mics) if pairs is None else np.asarray(pairs)
    keep = np.isin(pairs[:, 0], subset) & np.isin(pairs[:, 1], subset)
    return np.nonzero(keep)[0]


def arm_features(arm: ArmSpec, bank, embeddings=None) -> np.ndarray:
    """The arm's feature matrix ``X [n_samples, D]`` float32 in [0, 1].

    Args:
      arm: the arm (features in concatenation order, ``mics``).
      bank: a ``jaxssl.data.SampleBank``.
      embeddings: ``[n, n_mics, 256]`` auto-encoder embeddings (for ``'ae'``).
    """
    from jaxssl.arrays import uniform_subset

    n_mics = int(np.asarray(bank.mic_xyz).shape[0])
    k = n_mics if arm.mics is None else arm.mics
    if k > n_mics:
        raise ValueError(f"arms '{arm.name}': mics = {k} but the scene's array has {n_mics}")
    subset = uniform_subset(n_mics, k)
    parts = []
    for f in arm.features:
        if f == "ae":
            if embeddings is None:
                raise ValueError(f"arms '{arm.name}': 'ae' needs auto-encoder embeddings")
            parts.append(np.asarray(embeddings)[:, subset].reshape(len(embeddings), -1))
        elif f in ("gcc", "gccfb"):
            if k < 2:
                raise ValueError(f"arms '{arm.name}': {f} needs at least 2 mics, got {k}")
            v = np.asarray(bank.feature(f))
            pairs = (bank.meta or {}).get("pairs") if isinstance(bank.meta, dict) else None
            rows = _pair_rows(n_mics, subset, pairs)
            if v.shape[1] != (len(pairs) if pairs is not None else n_mics * (n_mics - 1) // 2):
                raise ValueError(f"bank feature {f!r}: {v.shape[1]} pairs, expected all pairs "
                                 f"of {n_mics} mics")
            v = v[:, rows]
            if f == "gccfb" and arm.gccfb_bands is not None:
                nb = v.shape[2]
                if not 1 <= arm.gccfb_bands <= nb:
                    raise ValueError(f"arms '{arm.name}': gccfb_bands = {arm.gccfb_bands}, "
                                     f"the bank has {nb} mel bands")
                groups = np.array_split(np.arange(nb), arm.gccfb_bands)
                v = np.stack([v[:, :, g].mean(2) for g in groups], axis=2)
            parts.append(v.reshape(len(v), -1))
        elif f == "geometry":
            parts.append(np.asarray(bank.feature("geometry")).reshape(len(bank.room), -1))
    X = np.concatenate([np.asarray(p, np.float32) for p in parts], axis=1)
    X = np.clip(X, 0.0, 1.0)  # float16/uint8 dequantisation can land 1 ulp outside
    if not np.all(np.isfinite(X)):
        raise ValueError(f"arms '{arm.name}': non-finite features in the bank")
    return X


def episode_mode(arm: ArmSpec) -> dict:
    """How :func:`jaxssl.explore.run_episodes` runs an arm's orderings on CPU (identical
    results either way, only the speed differs): HARAM one group of 16 orderings after
    another (``lax.map``; its step cost follows the group's largest fill: 1.8x on the
    thesis arm), the MLP two at a time (each ordering's Adam state, 3 x 1.7 MB at D = 4228,
    stays in the cache across its steps instead of streaming all orderings' states through
    memory at every step: 2.1x, BENCHMARKS "MLP episodes"), the others one vmap."""
    if arm.learner == "haram":
        return {"sequential": True}
    if arm.learner == "mlp":
        return {"sequential": True, "batch_size": 2}
    return {"sequential": False}


def make_learner(arm: ArmSpec, n_steps: int):
    """The ``jaxssl.learn`` learner of an arm (HARAM capacity defaults to ``n_steps``)."""
    from jaxssl import learn

    p = arm.param_dict
    if arm.learner == "haram":
        p.setdefault("capacity", max(int(n_steps), 1))
        return learn.haram(**p)
    if arm.learner == "mlp":
        seed = int(p.pop("seed", 0))
        return learn.online_mlp(key=jax.random.key(seed), **p)
    if arm.learner == "random":
        return learn.random_ranking(jax.random.key(int(p.get("seed", 0))))
    if arm.learner == "frequency":
        return learn.frequency_prior()
    raise ValueError(f"arms '{arm.name}': unknown learner {arm.learner!r}")


def _embeddings(spec: ExperimentSpec, bank, train_idx, *, cache_dir, progress):
    """Train (or reuse) the auto-encoder; embeddings ``[n, n_mics, 256]`` of every sample."""
    from jaxssl.nn import autoencoder as ae

    a = spec.autoencoder
    spectra = bank.features["spectrum"]
    train_spec, groups = ae.spectra_of(spectra, train_idx)
    key = jax.random.key(a.seed)
    params = ae.train(key, train_spec, config=a.config, lr=a.lr, batch_size=a.batch_size,
                      steps=a.steps, val_fraction=a.val_fraction, patience=a.patience,
                      eval_every=a.eval_every, freq_cutoff_hz=a.freq_cutoff_hz, fs=bank.fs,
                      groups=groups, cache_dir=cache_dir, progress=progress,
                      max_time_s=a.max_time_s)
    pbytes = ae.to_bytes(params)
    ae_info = autoencoder_info(ae.train.last_summary, pbytes)
    ekey = cache.hash_key("embeddings-v1", hashlib.sha256(pbytes).hexdigest(), np.asarray(spectra))
    path = cache.entry_path("embeddings", ekey, ".npz", cache_dir)
    if path.exists():
        return cache.load_npz(path)["emb"], {"embeddings": str(path), "cached": True,
                                             "autoencoder": ae_info}
    _say(f"[jaxssl] encoding {spectra.shape[0]} x {spectra.shape[1]} spectra", progress)
    emb = np.asarray(ae.encode(params, spectra), np.float32)
    cache.save_npz(path, emb=emb)
    return emb, {"embeddings": str(path), "cached": False, "autoencoder": ae_info}


def autoencoder_info(summary, pbytes: bytes) -> dict:
    """Which auto-encoder a run used, for its summary.json: the training summary's cache
    key, cache hit, best / stop step, validation losses, skill against the mean spectrum and
    training environment (``jaxssl.nn.autoencoder.train.last_summary``), and the SHA-256 of
    the parameters actually used (``pbytes``, :func:`jaxssl.nn.autoencoder.to_bytes`)."""
    s = summary or {}
    keys = ("cache_key", "cache_hit", "best_step", "stopped_at_step", "best_val_loss",
            "mean_spectrum_val_loss", "skill_vs_mean", "environment")
    return {k: s.get(k) for k in keys} | {"params_sha256": hashlib.sha256(pbytes).hexdigest()}


def run_environment() -> dict:
    """The software and host of a run (summary.json ``environment``): library versions,
    CPU model and SIMD flags, XLA_FLAGS (:func:`jaxssl.nn.autoencoder.training_environment`:
    the auto-encoder's trained weights depend on the host's floating-point code path), and
    pyroomacoustics' version (the acoustics and the bank cache keys depend on it)."""
    from importlib import metadata

    from jaxssl.nn.autoencoder import training_environment

    env = training_environment()
    try:
        env["pyroomacoustics"] = metadata.version("pyroomacoustics")
    except metadata.PackageNotFoundError:  # pragma: no cover - a hard dependency
        env["pyroomacoustics"] = None
    return env


def _ci_at(rows, metric, step):
    for r in rows:
        if r["metric"] == metric and r["step"] == step:
            return {k: r[k] for k in ("mean", "ci_low", "ci_high", "boot_low", "boot_high", "n")}
    return None


def headline(step_rows, arms, n_steps) -> dict:
    """First/second hit at 20 and at the last step (120 in the thesis), both definitions."""
    steps = sorted({min(20, n_steps), n_steps})
    out = {}
    for arm in arms:
        rows = [r for r in step_rows if r["arm"] == arm]
        d = {}
        for m in ("first_hit", "second_hit"):
            for s in steps:
                d[f"{m}@{s}"] = _ci_at(rows, m, s)
                d[f"{m}_cum@{s}"] = _ci_at(rows, f"{m}_cum", s)
        out[arm] = d
    return out


def format_table(head: dict, blocks: dict, n_steps: int) -> str:
    """The terminal table: hit rates at 20 / last step (cumulative | per-step), wrong visits."""
    steps = sorted({min(20, n_steps), n_steps})
    cols = [f"{m}@{s}" for s in steps for m in ("1st", "2nd")]
    w = max([len(a) for a in head] + [8])
    lines = [f"{'arm':<{w}}  " + "  ".join(f"{c:>15}" for c in cols) + "  wrong/10 (last)",
             f"{'':<{w}}  " + "  ".join(f"{'cum | step':>15}" for _ in cols)]
    for arm, d in head.items():
        cells = []
        for s in steps:
            for m in ("first_hit", "second_hit"):
                c, p = d[f"{m}_cum@{s}"], d[f"{m}@{s}"]
                cells.append(f"{c['mean']:6.1%} | {p['mean']:6.1%}")
        b = blocks.get(arm)
        tail = f"{b['median']:.0f} (mean {b['mean']:.2f})" if b else "-"
        lines.append(f"{arm:<{w}}  " + "  ".join(f"{c:>15}" for c in cells) + f"  {tail}")
    return "\n".join(lines)


def _write_csv(path: Path, rows: list[dict], fields=None):
    fields = fields or (list(rows[0].keys()) if rows else [])
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    os.replace(tmp, path)


def prepare_run(spec: ExperimentSpec, *, orderings=None, out=None, cache_dir=None):
    """Shared start of a run: ``--orderings`` override (checked), output folder (created),
    persistent XLA compile cache. Returns ``(spec, out)``."""
    if orderings is not None:
        if isinstance(orderings, bool) or not isinstance(orderings, int) or orderings < 1:
            raise ValueError(f"--orderings: expected a positive integer, got {orderings!r}")
        spec = dataclasses.replace(spec, orderings=orderings)
    out = Path(out if out is not None else spec.out)
    out.mkdir(parents=True, exist_ok=True)
    cache.enable_compile_cache(cache_dir)
    return spec, out


def episode_setup(spec: ExperimentSpec):
    """The detector and the episode key every arm shares (paired comparison):
    ``(jaxssl.explore.Detector(p_detect, p_false), jax.random.key(spec.seed))``."""
    from jaxssl.explore import Detector

    return Detector(spec.p_detect, spec.p_false), jax.random.key(spec.seed)


def run_experiment(spec: ExperimentSpec, *, orderings: int | None = None, out=None,
                   jobs: int | None = None, cache_dir=None, figures: bool = True,
                   progress: bool = True, print_table: bool = True,
                   prepare_only: bool = False) -> RunResult:
    """Run every arm of ``spec`` and write the results (see the module docstring).

    Args:
      spec: a validated experiment spec (``load_spec``).
      orderings: override ``spec.orderings``.
      out: output folder (default ``spec.out``).
      jobs: bank-building processes (default ``spec.jobs`` / all cores).
      cache_dir: cache root (default ``$JAXSSL_CACHE`` / ``~/.cache/jaxssl``).
      figures: also draw every figure into ``out/figures``.
      progress: progress bars and stage messages on stderr.
      print_table: print the final table to stdout.
      prepare_only: specs with ``layouts`` only: build the banks, auto-encoder and
        embeddings and stop (``jaxssl.eval.multi.run_layouts``).

    Returns:
      :class:`RunResult`.
    """
    from tqdm.auto import tqdm

    from jaxssl.data import build_bank
    from jaxssl.explore import run_episodes

    if spec.layouts is not None:
        from jaxssl.eval.multi import run_layouts

        return run_layouts(spec, orderings=orderings, out=out, jobs=jobs, cache_dir=cache_dir,
                           figures=figures, progress=progress, print_table=print_table,
                           prepare_only=prepare_only)
    if prepare_only:
        raise ValueError("prepare_only: only for specs with random 'layouts' (a single "
                         "scene's bank is built by the run itself)")
    t_start = time.perf_counter()
    timings = {}
    spec, out = prepare_run(spec, orderings=orderings, out=out, cache_dir=cache_dir)
    if spec.keyframes["ordering"] >= spec.orderings:
        spec = dataclasses.replace(spec, keyframes={**spec.keyframes, "ordering": 0})

    t = time.perf_counter()
    _say(f"[jaxssl] scene {spec.scene}", progress)
    scene = load_experiment_scene(spec.scene, spec.scene_overrides)
    timings["scene_s"] = time.perf_counter() - t

    t = time.perf_counter()
    feats = _needed_bank_features(spec.arms)
    _say(f"[jaxssl] sample bank ({', '.join(feats)})", progress)
    bank = build_bank(scene, features=feats, jobs=jobs or spec.jobs, cache_dir=cache_dir,
                      progress=progress)
    timings["bank_s"] = time.perf_counter() - t
    n_samples = int(len(bank.room))
    rooms = np.asarray(bank.room, np.int32)
    travel = np.asarray(bank.travel, np.float32)
    n_rooms = travel.shape[-1] - 1

    from jaxssl.nn.autoencoder import select_training

    a = spec.autoencoder
    uses_ae = any("ae" in arm.features for arm in spec.arms)
    if a.n_train >= n_samples:
        raise ValueError(f"autoencoder.n_train: {a.n_train} held-out samples but the bank has "
                         f"only {n_samples}")
    train_idx, stream_idx = select_training(a.policy, n_samples, key=jax.random.key(a.seed),
                                            n_held_out=a.n_train)
    if spec.n_stream is not None:
        if spec.n_stream > len(stream_idx):
            raise ValueError(f"n_stream: {spec.n_stream} requested but only {len(stream_idx)} "
                             f"samples remain after {len(train_idx)} auto-encoder samples "
                             f"(bank: {n_samples})")
        pick = np.random.default_rng(spec.seed).permutation(len(stream_idx))[:spec.n_stream]
        stream_idx = np.sort(stream_idx[pick])
    n_steps = len(stream_idx)

    t = time.perf_counter()
    emb, emb_info = None, {}
    if uses_ae:
        _say(f"[jaxssl] auto-encoder ({a.config}, {len(train_idx)} held-out samples)", progress)
        emb, emb_info = _embeddings(spec, bank, train_idx, cache_dir=cache_dir, progress=progress)
    timings["autoencoder_s"] = time.perf_counter() - t

    orders = make_orders(stream_idx, spec.orderings, spec.seed)
    det, key = episode_setup(spec)
    st = spec.stats
    step_rows, block_rows, raw_blocks, visit_rows, traces = [], [], [], [], {}
    last_block = {}
    arm_info = {}
    t_eps = time.perf_counter()
    bar = tqdm(spec.arms, desc="arms", unit="arm", disable=not progress, file=sys.stderr)
    for arm in bar:
        bar.set_postfix_str(arm.name)
        t = time.perf_counter()
        X = arm_features(arm, bank, emb)
        learner = make_learner(arm, n_steps)
        tr = run_episodes(key, learner, X, rooms, orders, travel, detector=det,
                          **episode_mode(arm))
        tr = jax.device_get(tr)
        dt = time.perf_counter() - t
        traces[arm.name] = tr
        arm_info[arm.name] = {"dim": int(X.shape[1]), "episodes_s": dt}
        rows, blocks = M.summarize(tr, arm=arm.name, level=st.level, n_boot=st.n_boot,
                                   seed=st.seed, block=st.block)
        step_rows += rows
        block_rows += blocks
        if blocks:
            last_block[arm.name] = blocks[-1]
        wb = M.wrong_visits_per_block(tr, st.block)
        for o in range(wb.shape[0]):
            for b in range(wb.shape[1]):
                raw_blocks.append({"arm": arm.name, "ordering": o, "block": b + 1,
                                   "first_step": b * st.block + 1,
                                   "last_step": (b + 1) * st.block,
                                   "wrong_visits": int(wb[o, b])})
        o = spec.keyframes["ordering"]
        spot = np.asarray(bank.spot)
        for s in range(n_steps):
            i = int(tr.sample[o, s])
            row = {"arm": arm.name, "ordering": o, "step": s + 1, "sample": i,
                   "spot": int(spot[i]), "room": int(tr.room[o, s]),
                   "n_visits": int(tr.n_visits[o, s]), "hit_visit": int(tr.hit_visit[o, s]),
                   "label": int(tr.label[o, s]), "travel_m": float(tr.travel[o, s])}
            for v in range(n_rooms):
                row[f"visit_{v + 1}"] = int(tr.visits[o, s, v])
            visit_rows.append(row)
    timings["episodes_s"] = time.perf_counter() - t_eps

    _write_csv(out / "steps.csv", step_rows)
    _write_csv(out / "blocks.csv", block_rows)
    _write_csv(out / "wrong_visits_blocks.csv", raw_blocks)
    _write_csv(out / "visits.csv", visit_rows)
    head = headline(step_rows, [arm.name for arm in spec.arms], n_steps)
    timings["total_s"] = time.perf_counter() - t_start
    summary = {
        "name": spec.name,
        "headline": head,
        "thesis_headline": {m: {str(k): v for k, v in d.items()}
                            for m, d in THESIS_HEADLINE.items()},
        "hit_rate_definitions": {
            "first_hit / second_hit": "per step: mean over orderings of 'found in the user's "
                                      "room within 1 / 2 visits' for the t-th streamed sample",
            "first_hit_cum / second_hit_cum": "cumulative (CIESSL-py Evaluator): per ordering "
                                              "the fraction of samples 1..t found within 1 / 2 "
                                              "visits, then the mean over orderings",
        },
        "random_expectation": M.random_expectation(n_rooms),
        "last_block": last_block,
        "n_samples": n_samples, "n_stream": n_steps, "n_rooms": n_rooms,
        "room_names": list(bank.room_names), "stream_idx": [int(i) for i in stream_idx],
        "ae_train_idx": [int(i) for i in train_idx], "orderings": spec.orderings,
        "arms": arm_info, "embeddings": emb_info,
        "bank_meta": _jsonable(getattr(bank, "meta", {})),
        "config": spec.resolved(), "scene_spec": _jsonable(getattr(scene, "spec", {})),
        "timings": timings,
        "environment": run_environment(),
        "files": {"steps": "steps.csv", "blocks": "blocks.csv",
                  "wrong_visits_blocks": "wrong_visits_blocks.csv", "visits": "visits.csv"},
    }
    cache.save_json(out / "summary.json", summary)
    if figures:
        from jaxssl.eval import plots

        t = time.perf_counter()
        _say("[jaxssl] figures", progress)
        summary["figures"] = plots.draw_all(out, scene=scene)
        timings["figures_s"] = time.perf_counter() - t
        timings["total_s"] = time.perf_counter() - t_start
        cache.save_json(out / "summary.json", summary)
    if print_table:
        print(format_table(head, last_block, n_steps))
        print("hit rates: cum = cumulative (original CIESSL-py definition) | step = per-step; "
              "thesis HARAM+AE 16 mics: 67%/84% at 20, 90%/96% at 120")
        print(f"wrote {out} in {timings['total_s']:.1f} s")
    return RunResult(out=out, summary=summary, traces=traces, timings=timings)


def _jsonable(obj):
    try:
        return json.loads(json.dumps(obj, default=_default))
    except (TypeError, ValueError):
        return str(obj)


def _default(o):
    if isinstance(o, np.ndarray):
        return o.tolist() if o.size <= 64 else {"shape": list(o.shape), "dtype": str(o.dtype)}
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    return str(o)
