"""``jaxssl run evals/sound_pretext.toml``: simulate, train every arm over the seeds, report.

Writes to the output folder: ``summary.json`` (``arms[name][metric] = {mean,
low, high}``, the configuration and timings), ``summary.csv`` (one row per
arm), ``per_seed.csv`` (one row per arm and seed), ``predictions.npz`` (test
predictions of every arm and seed with the ground truth) and the figures
(``fig6_summary.png``, ``fig4_scatter.png``, ``fig5_frames.png``).
"""

from __future__ import annotations

import argparse
import csv
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from jaxssl import cache
from jaxssl.experiments.sound_pretext import metrics as mt
from jaxssl.experiments.sound_pretext import train as tr
from jaxssl.experiments.sound_pretext.dataset import SPLITS, PairedData, simulate
from jaxssl.experiments.sound_pretext.spec import Spec, load_spec

__all__ = ["main", "parse_args", "load_data", "arm_sets", "run_arms"]


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="jaxssl run SPEC", description="Sound as pretext: learn to localize a quadrotor in "
        "camera frames, with its own noise as a pretext task (Nava et al., RA-L 2022).")
    p.add_argument("--out", default=None, help="output folder (default: the spec's 'out')")
    p.add_argument("--full", action="store_true",
                   help="apply the spec's [full] table (the paper-size run)")
    p.add_argument("--seeds", type=int, default=None, help="training seeds (default: the spec's)")
    p.add_argument("--arms", default=None, help="comma-separated arms (default: the spec's)")
    p.add_argument("--steps", type=int, default=None, help="training steps per arm")
    p.add_argument("--cache-dir", default=None, help="cache of simulated data and programs")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    return p.parse_args(argv)


def load_data(spec: Spec, *, cache_dir=None, progress: bool = True) -> PairedData:
    """The simulated instances of a spec, from the cache when present."""
    photos = ""
    if spec.sim.backgrounds:  # the photographs' content, not only the folder's name
        import hashlib

        from jaxssl.experiments.sound_pretext.dataset import load_backgrounds

        photos = hashlib.sha1(load_backgrounds(spec.sim.backgrounds).tobytes()).hexdigest()
    key = cache.hash_key("sound_pretext-data-v1", repr(spec.sim), photos)
    path = cache.entry_path("sound_pretext", key, ".npz", cache_dir)
    hit = cache.cached_npz(path)
    if hit is not None:
        return PairedData(**hit)
    s = spec.sim
    total = s.train_sessions * s.frames_per_session + s.test_sessions * s.test_frames
    with tqdm(total=total, desc="simulate frames", disable=not progress) as bar:
        data = simulate(s, progress=bar.update)
    cache.save_npz(path, **data._asdict())
    return data


def arm_sets(data: PairedData, arm: tr.Arm):
    """Rows ``(labelled, pretext)`` of an arm: the first ``label_frac`` of each session's
    ``T_l`` (UB: all of ``T_l`` and ``T_u``), and ``T_u`` plus those labelled rows."""
    t_u = np.flatnonzero(data.split == SPLITS["T_u"])
    lab = []
    for s in np.unique(data.session[data.split == SPLITS["T_l"]]):
        rows = np.flatnonzero((data.split == SPLITS["T_l"]) & (data.session == s))
        lab.append(rows[:max(1, int(round(arm.label_frac * rows.size)))])
    lab = np.concatenate(lab)
    if arm.all_labels:
        lab = np.union1d(lab, t_u)
    return lab.astype(np.int32), np.union1d(t_u, lab).astype(np.int32)


def _aux(data, arm: tr.Arm):
    if arm.pretext in ("band", "mono", "mel"):
        return getattr(data, arm.pretext)
    return np.zeros((data.pos.shape[0], 0), np.float32)


def run_arms(spec: Spec, data: PairedData, arms, seeds: int, *, progress: bool = True,
             after_arm=None):
    """Train and test every arm; returns ``(per_seed metrics, predictions, seconds)``.

    ``after_arm(per_seed, preds, secs)`` is called after each arm (e.g. to write the results
    so far, so that an interrupted run keeps its finished arms)."""
    test = np.flatnonzero(data.split == SPLITS["Q"])
    truth = data.pos[test]
    images = jnp.asarray(data.images)
    keys = jax.random.split(jax.random.PRNGKey(1000 + spec.sim.seed), seeds)
    per_seed, preds, secs = {}, {}, {}
    known = tr.arm_names(spec.label_fractions)
    cnn_steps = sum(spec.train.steps for a in arms if known[a].model != "dummy")
    bar = tqdm(total=cnn_steps, desc="train arms", disable=not progress)
    for name in arms:
        arm = known[name]
        t0 = time.perf_counter()
        lab, pre = arm_sets(data, arm)
        pos_std = tr.Standardizer.fit(data.pos[lab])
        if arm.model == "dummy":
            pred = np.broadcast_to(data.pos[lab].mean(0), (seeds,) + truth.shape)
        else:
            train_rows = np.flatnonzero(data.split != SPLITS["Q"])
            band_std = tr.Standardizer.fit(data.band[train_rows])
            aux_raw = _aux(data, arm)
            aux_std = tr.Standardizer.fit(aux_raw[train_rows]) if aux_raw.shape[1] else None
            aux = aux_std(aux_raw) if aux_std is not None else aux_raw
            bar.set_postfix_str(name)
            state, _ = tr.train_arm(keys, arm, spec.train, images,
                                    jnp.asarray(pos_std(data.pos)), jnp.asarray(band_std(data.band)),
                                    jnp.asarray(aux), lab, pre, progress=bar.update)
            z = tr.predict(state, arm, spec.train, images, jnp.asarray(band_std(data.band)), test,
                           aux.shape[1])
            pred = pos_std.inverse(z)
        preds[name] = np.asarray(pred, np.float32)
        per_seed[name] = mt.position_metrics(pred, truth)
        secs[name] = time.perf_counter() - t0
        if after_arm is not None:
            after_arm(per_seed, preds, secs)
    bar.close()
    return per_seed, preds, secs


def _write(out: Path, spec: Spec, per_seed, preds, secs, data, args):
    out.mkdir(parents=True, exist_ok=True)
    arms = {a: {m: mt.seed_interval(v[m]) for m in mt.METRICS} for a, v in per_seed.items()}
    test = np.flatnonzero(data.split == SPLITS["Q"])
    counts = {k: int((data.split == c).sum()) for k, c in SPLITS.items()}
    summary = {"experiment": "sound_pretext", "spec": str(spec.path), "full": bool(args.full),
               "seeds": int(next(iter(per_seed.values()))["MAE_xy"].size), "arms": arms,
               "sets": counts, "seconds": {k: round(v, 1) for k, v in secs.items()},
               "sim": repr(spec.sim), "train": spec.train._asdict()}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    with (out / "summary.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["arm"] + [f"{m}_{s}" for m in mt.METRICS for s in ("mean", "low", "high")])
        for a, v in arms.items():
            w.writerow([a] + [f"{v[m][s]:.3f}" for m in mt.METRICS for s in ("mean", "low", "high")])
    with (out / "per_seed.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["arm", "seed", *mt.METRICS])
        for a, v in per_seed.items():
            for s in range(v["MAE_xy"].size):
                w.writerow([a, s] + [f"{float(np.ravel(v[m])[s]):.4f}" for m in mt.METRICS])
    np.savez_compressed(out / "predictions.npz", truth=data.pos[test], time=data.time[test],
                        test_rows=test, **{f"pred_{a}": p for a, p in preds.items()})
    return summary


def main(spec_path: Path, argv: list[str]) -> int:
    """Entry point of ``jaxssl run`` for ``experiment = "sound_pretext"``."""
    args = parse_args(argv)
    spec = load_spec(spec_path, full=args.full)
    if args.seeds is not None and args.seeds < 1:
        raise ValueError(f"--seeds: expected >= 1, got {args.seeds}")
    if args.steps is not None:
        if args.steps < 2:
            raise ValueError(f"--steps: expected >= 2, got {args.steps}")
        chunk = max(d for d in range(1, 51) if args.steps % d == 0)
        spec = spec._replace(train=spec.train._replace(steps=args.steps, chunk=chunk))
    arms = spec.arms
    if args.arms:
        arms = tuple(a.strip() for a in args.arms.split(",") if a.strip())
        known = tr.arm_names(spec.label_fractions)
        bad = [a for a in arms if a not in known]
        if bad or not arms:
            raise ValueError(f"--arms: unknown arm(s) {bad}; expected some of {list(known)}")
    seeds = args.seeds or spec.seeds
    out = Path(args.out) if args.out else spec.out
    cache.enable_compile_cache(args.cache_dir)
    t0 = time.perf_counter()
    data = load_data(spec, cache_dir=args.cache_dir, progress=not args.quiet)
    per_seed, preds, secs = run_arms(
        spec, data, arms, seeds, progress=not args.quiet,
        after_arm=lambda p, q, s: _write(out, spec, p, q, s, data, args))
    secs["total"] = time.perf_counter() - t0
    summary = _write(out, spec, per_seed, preds, secs, data, args)
    if not args.no_figures:
        from jaxssl.experiments.sound_pretext import figures
        figures.draw_all(out, data, preds, summary)
    print(f"sound_pretext: {len(arms)} arms x {seeds} seeds -> {out}")
    for a, v in summary["arms"].items():
        print(f"  {a:9s} " + "  ".join(f"{m} {v[m]['mean']:7.2f}" for m in mt.METRICS))
    return 0
