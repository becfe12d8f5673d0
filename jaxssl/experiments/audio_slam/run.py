"""``jaxssl run evals/audio_slam.toml``: speaker following with virtual landmarks, as Table 4.

Renders a pool of GCC-PHAT bearing errors per robot pose (ReSpeaker-like
6-mic array, image-source room, real speech, diffuse noise), then runs
``trajectories`` speaker-following runs (:func:`.follow.follow_run`, one
``jax.vmap``) and reports position, orientation and landmark errors of dead
reckoning, EKF-SLAM and the ellipsoidal set-membership filter with 95 %
intervals over runs, plus the bearing error distribution and figures.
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

from jaxssl._checks import read_toml
from jaxssl.eval.stats import normal_ci
from jaxssl.experiments.audio_slam.bearings import ArrayConfig, render_bearing_pool
from jaxssl.experiments.audio_slam.follow import FollowConfig, follow_run
from jaxssl.experiments.speaker_id.corpus import read_wav

__all__ = ["main", "load_spec", "run_metrics"]

METHODS = ("dead_reckoning", "ekf", "ellipsoidal")
_TOP = {"experiment", "description", "out", "seed", "trajectories", "render_poses", "speech",
        "scenario", "array"}


def _fill(path, key, table, base):
    if not isinstance(table, dict):
        raise ValueError(f"{path}: [{key}]: expected a table")
    bad = set(table) - set(base._fields)
    if bad:
        raise ValueError(f"{path}: [{key}]: unknown keys {sorted(bad)} "
                         f"(allowed: {sorted(base._fields)})")
    kw = {}
    for k, v in table.items():
        ref = getattr(base, k)
        if isinstance(ref, tuple):
            if not isinstance(v, list) or len(v) != len(ref):
                raise ValueError(f"{path}: {key}.{k}: expected {len(ref)} numbers, got {v!r}")
            v = tuple(float(x) for x in v)
        elif isinstance(ref, int) and not isinstance(ref, bool):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{path}: {key}.{k}: expected a positive integer, got {v!r}")
        elif not isinstance(v, (int, float)) or isinstance(v, bool) or v < 0:
            raise ValueError(f"{path}: {key}.{k}: expected a number >= 0, got {v!r}")
        kw[k] = type(ref)(v) if not isinstance(ref, tuple) else v
    return base._replace(**kw)


def load_spec(path) -> dict:
    """Read and validate an ``audio_slam`` spec (errors name the file and key)."""
    path = Path(path)
    doc = read_toml(path, "audio_slam spec")
    bad = set(doc) - _TOP
    if bad:
        raise ValueError(f"{path}: unknown keys {sorted(bad)} (allowed: {sorted(_TOP)})")
    spec = {"path": path, "out": Path(doc.get("out", "runs/audio_slam"))}
    for k, d in (("seed", 0), ("trajectories", 1000), ("render_poses", 200)):
        v = doc.get(k, d)
        if not isinstance(v, int) or isinstance(v, bool) or v < (0 if k == "seed" else 1):
            raise ValueError(f"{path}: {k}: expected a {'non-negative' if k == 'seed' else 'positive'}"
                             f" integer, got {v!r}")
        spec[k] = v
    speech = Path(doc.get("speech", "../scenes/speech"))
    speech = speech if speech.is_absolute() else path.parent / speech
    if not speech.is_dir() or not sorted(speech.glob("*.wav")):
        raise ValueError(f"{path}: speech: {speech} is not a folder of .wav clips")
    spec["speech"] = speech
    spec["scenario"] = _fill(path, "scenario", doc.get("scenario", {}), FollowConfig())
    spec["array"] = _fill(path, "array", doc.get("array", {}), ArrayConfig())
    sc = spec["scenario"]
    if sc.trunc <= 0 or sc.scale_sd * sc.trunc >= 1:
        raise ValueError(f"{path}: scenario.trunc / scale_sd: need trunc > 0 and "
                         f"trunc * scale_sd < 1")
    return spec


def run_metrics(runs) -> dict:
    """Per-run errors ``{metric: {method: [R]}}`` of a batch of :class:`.follow.FollowRun`."""
    truth = np.asarray(runs.truth)
    out = {"position_error_m": {}, "orientation_error_rad": {}, "landmark_error_m": {},
           "final_position_error_m": {}}
    lm_true = np.asarray(runs.landmarks)
    for m, lm in zip(METHODS, ("lm_dead_reckoning", "lm_ekf", "lm_ellipsoidal"), strict=True):
        est = np.asarray(getattr(runs, m))
        pos = np.linalg.norm(est[..., :2] - truth[..., :2], axis=-1)  # [R, K]
        ori = np.abs((est[..., 2] - truth[..., 2] + np.pi) % (2 * np.pi) - np.pi)
        out["position_error_m"][m] = pos.mean(1)
        out["final_position_error_m"][m] = pos[:, -1]
        out["orientation_error_rad"][m] = ori.mean(1)
        out["landmark_error_m"][m] = np.linalg.norm(np.asarray(getattr(runs, lm)) - lm_true,
                                                    axis=-1).mean(1)
    return out


def _parser():
    p = argparse.ArgumentParser(prog="jaxssl run SPEC (audio_slam)",
                                description="Speaker-following bearing-only SLAM with virtual "
                                            "landmarks: dead reckoning vs EKF vs ellipsoidal.")
    p.add_argument("--out", default=None, help="output folder (default: the spec's 'out')")
    p.add_argument("--trajectories", type=int, default=None, help="runs (default: the spec's)")
    p.add_argument("--render-poses", type=int, default=None,
                   help="rendered poses of the bearing pool (default: the spec's)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _ci(v):
    iv = normal_ci(np.asarray(v)[:, None])
    return {"mean": float(iv.mean[0]), "low": float(iv.low[0]), "high": float(iv.high[0])}


def main(spec_path, argv) -> int:
    """Run the audio SLAM spec; writes summary.json, errors.csv, bearings.csv and figures."""
    args = _parser().parse_args(argv)
    spec = load_spec(spec_path)
    for k in ("trajectories", "render_poses"):
        v = getattr(args, k)
        if v is not None:
            if v < 1:
                raise ValueError(f"--{k.replace('_', '-')}: expected >= 1, got {v}")
            spec[k] = v
    out = Path(args.out) if args.out else spec["out"]
    out.mkdir(parents=True, exist_ok=True)
    cfg, arr = spec["scenario"], spec["array"]
    t0 = time.time()
    speech = []
    for p in sorted(spec["speech"].glob("*.wav")):
        x, fs = read_wav(p)
        if fs != arr.fs:
            raise ValueError(f"{p}: sample rate {fs} Hz, the array runs at array.fs = {arr.fs} Hz")
        speech.append(x)
    bar = tqdm(total=spec["render_poses"], disable=args.quiet, desc="render bearings")
    pool = render_bearing_pool(spec["seed"], spec["render_poses"], cfg.room, speech, arr,
                               progress=bar.update)
    bar.close()
    t_render = time.time() - t0
    keys = jax.random.split(jax.random.PRNGKey(spec["seed"]), spec["trajectories"])
    runs = jax.jit(jax.vmap(follow_run, in_axes=(0, None, None)), static_argnums=2)(
        keys, jnp.asarray(pool.error, jnp.float32), cfg)
    runs = jax.tree_util.tree_map(np.asarray, runs)
    metrics = run_metrics(runs)
    abs_deg = np.degrees(np.abs(pool.error))
    summary = {
        "experiment": "audio_slam",
        "spec": str(spec["path"]),
        **{k: {m: _ci(v) for m, v in by.items()} for k, by in metrics.items()},
        "ellipsoid_contains_truth": float(np.asarray(runs.contained).mean()),
        "bearing_error_deg": {"mean_abs": float(abs_deg.mean()),
                              "median_abs": float(np.median(abs_deg)),
                              "rms": float(np.sqrt(np.mean(abs_deg**2))),
                              "mean_signed": float(np.degrees(pool.error).mean()),
                              "within_5deg": float((abs_deg <= 5).mean()),
                              "n": int(abs_deg.size)},
        "config": {"trajectories": spec["trajectories"], "render_poses": spec["render_poses"],
                   "seed": spec["seed"], "scenario": cfg._asdict(), "array": arr._asdict()},
        "seconds": {"render": round(t_render, 1), "total": round(time.time() - t0, 1)},
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    with (out / "errors.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["metric", "method", "mean", "low", "high"])
        for k in metrics:
            for m in METHODS:
                s = summary[k][m]
                w.writerow([k, m, f"{s['mean']:.5f}", f"{s['low']:.5f}", f"{s['high']:.5f}"])
    with (out / "bearings.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["true_bearing_rad", "distance_m", "error_rad"])
        w.writerows(zip(pool.truth, pool.distance, pool.error, strict=True))
    if not args.no_figures:
        from jaxssl.experiments.audio_slam.figures import draw_figures

        draw_figures(out, runs, pool, cfg)
    if not args.quiet:
        print(f"audio_slam: wrote {out}/summary.json, errors.csv, bearings.csv")
    return 0
