"""Benchmark: building the thesis_lab SampleBank, and pyroomacoustics' cost per source.

1. ``build_bank(thesis_lab)`` from an empty cache with 1 and 2 RIR jobs, split into
   RIRs / mixing / features, with peak memory (each configuration runs in a fresh
   subprocess: ``ru_maxrss`` of the parent and of its RIR workers).
2. pyroomacoustics itself on the thesis plan (the map's acoustic polygon, 16 mics, 48 kHz):
   seconds per source for image-source orders 2..5, image sources only and hybrid with
   the scene's ray tracing; a configuration that takes longer than ``--limit`` seconds is
   stopped and the larger orders skipped. The same source is rendered through
   ``render_polygon`` and through pyroomacoustics directly: outputs must agree bit for bit.
3. One source per room simulation (the default) vs all sources in one room object.
4. ``--homes N``: :func:`jaxssl.data.build_banks` (JAX backend, batched) on N random homes
   (``scenes/random_homes.toml``, seeds ``--seed`` ..) in a fresh cache (or ``--cache-dir``;
   ``--from-cache`` only reads the timings stored in already built banks): per layout
   RIRs / mixing / features (wall and CPU seconds), the steady state without the first
   batch of each wall count (which holds the compiles), the WebRTC VAD's share, and the
   1,000-home extrapolation. ``--min-samples M`` raises samples per spot as the
   random-homes experiment does (``jaxssl.eval.layouts.layout_scene``).

Usage: ``python evals/bench_bank.py [--samples N] [--jobs 1,2] [--orders 2,3,4,5]``;
``python evals/bench_bank.py --homes 8 [--features spectrum,gcc,geometry] [--min-samples 125]``.
Results go to evals/BENCHMARKS.md, "Sample bank (bench_bank.py)".
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "scenes" / "thesis_lab.toml"


def _scene(n_samples=None, **acoustics):
    from jaxssl.scene import load_scene

    s = load_scene(SCENE)
    if acoustics:
        s = dataclasses.replace(s, acoustics=dataclasses.replace(s.acoustics, **acoustics))
    return s if n_samples is None else dataclasses.replace(s, n_samples=int(n_samples))


def one_bank(jobs: int, n_samples: int) -> dict:
    """Build the bank in a fresh cache (called in a subprocess)."""
    from jaxssl.data import build_bank

    with tempfile.TemporaryDirectory() as d:
        s = _scene(n_samples)
        t = time.perf_counter()
        b = build_bank(s, jobs=jobs, cache_dir=d, progress=False)
        total = time.perf_counter() - t
        size = os.path.getsize(b.meta["path"])
        rir_bytes = sum(p.stat().st_size for p in (Path(d) / "rirs").iterdir())
    return {"jobs": jobs, "n": b.n_samples, "dropped": b.meta["n_dropped"], "total": total,
            **b.meta["timings"], "cpu": b.meta["cpu_seconds"], "bank_mib": size / 2**20, "rir_cache_mib": rir_bytes / 2**20,
            "n_taps": b.meta["n_taps"],
            "peak_parent_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "peak_worker_mib": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}


def one_source(order: int, rt: bool) -> dict:
    """pyroomacoustics directly and via render_polygon, one source (called in a subprocess)."""
    import numpy as np
    import pyroomacoustics as pra

    from jaxssl.scene.acoustics import render_polygon
    from jaxssl.scene.acoustics.pyroom import _apply_guard, get_setting, to_pra_material
    from jaxssl.scene.acoustics.rirs import sample_positions, scene_geometry

    s = _scene(ism_order=order, ray_tracing=rt)
    corners, walls, floor, ceiling, height, _ = scene_geometry(s)
    src = sample_positions(s)[0][:1]
    mic = s.mic_xyz()
    a = s.acoustics
    pra.constants.set("num_threads", 1)
    # pyroomacoustics directly
    t = time.perf_counter()
    room = pra.Room.from_corners(corners.T, fs=s.fs, max_order=order,
                                 materials=[to_pra_material(w) for w in walls],
                                 air_absorption=a.air_absorption)
    room.extrude(height, materials={"floor": to_pra_material(floor),
                                    "ceiling": to_pra_material(ceiling)})
    if rt:
        room.set_ray_tracing(n_rays=a.n_rays, receiver_radius=0.5, energy_thres=1e-7,
                             time_thres=a.rir_max_len_s, hist_bin_size=0.004)
    room.add_microphone_array(mic.T)
    room.add_source(src[0])
    pra.random.seed(123)
    t_ism = time.perf_counter()
    room.image_source_model()
    t_ism = time.perf_counter() - t_ism
    n_vis = int(np.asarray(room.visibility[0]).astype(bool).any(axis=0).sum())
    _apply_guard(room, True)  # same visibility-bug guard, else occluded sources differ
    room.compute_rir()
    t_pra = time.perf_counter() - t
    cap = round(get_setting(a, "rir_max_len_s") * s.fs)
    direct = [np.asarray(room.rir[m][0][:cap], np.float32) for m in range(len(mic))]
    # through render_polygon
    t = time.perf_counter()
    ours = render_polygon(corners, height, walls, floor, ceiling, mic, src, fs=s.fs,
                          settings=a, seed=123)
    t_ours = time.perf_counter() - t
    same = all(np.array_equal(ours[0, m, : len(h)], h) for m, h in enumerate(direct))
    return {"order": order, "rt": rt, "n_walls": len(corners), "pra_s": t_pra,
            "ism_s": t_ism, "ours_s": t_ours, "visible_images": n_vis, "identical": same}


def sources_at_once(n: int) -> dict:
    from jaxssl.scene.acoustics import render_polygon
    from jaxssl.scene.acoustics.rirs import sample_positions, scene_geometry

    s = _scene()
    corners, walls, floor, ceiling, height, _ = scene_geometry(s)
    src = sample_positions(s)[0][:: 155 // n][:n]
    out = {}
    for mode in (False, True):
        t = time.perf_counter()
        render_polygon(corners, height, walls, floor, ceiling, s.mic_xyz(), src, fs=s.fs,
                       settings=s.acoustics, all_at_once=mode)
        out["all_at_once" if mode else "one_per_room"] = (time.perf_counter() - t) / n
    return out


def _home_scenes(seeds, min_samples):
    from jaxssl.scene.random_homes import load_random_homes, random_home

    settings = load_random_homes(ROOT / "scenes" / "random_homes.toml")
    over = {"acoustics": {"backend": "jax"}}
    if min_samples:
        from jaxssl.eval.layouts import layout_scene

        return [layout_scene(settings, s, min_samples=min_samples, overrides=over)
                for s in seeds]
    return [dataclasses.replace(sc, acoustics=dataclasses.replace(sc.acoustics, backend="jax"))
            for sc in (random_home(settings, s) for s in seeds)]


def _stored_meta(path):
    import numpy as np

    with np.load(path) as z:
        return json.loads(str(z["meta"]))


def vad_share(scene, n=16):
    """Seconds per sample of the host WebRTC VAD vs the jitted mixing, one chunk of n."""
    import jax
    import numpy as np

    from jaxssl.data import batched
    from jaxssl.scene import noise as noise_mod
    from jaxssl.scene.acoustics.rirs import TAG_SPEECH, rir_plan, sample_rng
    from jaxssl.scene.sources import draw_speech

    plan = rir_plan(scene)
    keys = plan["keys"][:n]
    taps = int(round(scene.acoustics.rir_max_len_s * scene.fs))
    rng = np.random.default_rng(0)
    rirs = (rng.standard_normal((n, len(plan["mic_xyz"]), taps)) *
            np.exp(-np.arange(taps) / (0.05 * scene.fs))).astype(np.float32)
    rirs[:, :, 40] += 1.0
    src = np.stack([draw_speech(sample_rng(k, TAG_SPEECH), scene.speech, scene.fs,
                                scene_path=scene.path)[0] for k in keys])
    mixing = noise_mod.diffuse_mixing(plan["mic_xyz"], scene.fs, 1024)
    t = time.perf_counter()
    w, s_ = batched.host_draws(keys, scene, len(plan["mic_xyz"]), src.shape[1] + taps - 1)
    t_draw = time.perf_counter() - t
    rec = jax.block_until_ready(batched.mix_batch(src, rirs, w, s_, mixing, scene)[0])  # compile
    t = time.perf_counter()
    rec = jax.block_until_ready(batched.mix_batch(src, rirs, w, s_, mixing, scene)[0])
    t_mix = time.perf_counter() - t
    ch0 = np.asarray(rec[:, 0])
    t = time.perf_counter()
    batched.vad_starts(ch0, scene)
    t_vad = time.perf_counter() - t
    return {"draws": t_draw / n, "mix": t_mix / n, "vad": t_vad / n}


def homes(a):
    """Section 4 (see the module docstring)."""
    import numpy as np

    from jaxssl.data import build_banks

    seeds = list(range(a.seed, a.seed + a.homes))
    t = time.perf_counter()
    scenes = _home_scenes(seeds, a.min_samples)
    t_scenes = time.perf_counter() - t
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        cache_dir = a.cache_dir or tmp
        t, c = time.perf_counter(), time.process_time()
        if a.from_cache:  # only the layouts already built (timings stored in their meta)
            from jaxssl.data.bank import _check_features, _plan_bank

            feats = _check_features(a.features)
            plans = [_plan_bank(sc, feats, "jax", cache_dir)[3] for sc in scenes]
            seeds = [sd for sd, p in zip(seeds, plans, strict=True) if p.exists()]
            paths = [str(p) for p in plans if p.exists()]
            if not paths:
                raise SystemExit(f"--from-cache: none of the layouts is in {cache_dir}")
        else:
            paths = build_banks(scenes, a.features, cache_dir=cache_dir, progress=False,
                                layout_batch=a.layout_batch, keep=False)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        metas = [_stored_meta(p) for p in paths]
        mib = sum(os.path.getsize(p) for p in paths) / 2**20
        share = vad_share(scenes[0])
    load1 = os.getloadavg()[0]
    print(f"## build_banks, {len(seeds)} random homes (seeds {seeds[0]}..{seeds[-1]}), "
          f"features {a.features}, layout batch {a.layout_batch}; load average "
          f"{load0:.1f} -> {load1:.1f}")
    print(f"scenes: {t_scenes:.1f} s; build_banks: {wall:.1f} s wall, {cpu:.1f} CPU s "
          f"(this process); banks {mib:.0f} MiB"
          + ("" if not a.from_cache else " (timings read from the cached banks)"))
    print("| seed | walls | samples | RIRs s | mixing s | features s | CPU s RIRs / mixing / "
          "features | first batch of its wall count |")
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for sd, m in zip(seeds, metas, strict=True):
        tm, cp = m["timings"], m["cpu_seconds"]
        n = len(m["sample_index"]) + m["n_dropped"]
        rows.append((n, tm, cp, m.get("batch_first", False)))
        print(f"| {sd} | {m.get('n_walls', '')} | {n} | {tm['rirs']:.1f} | {tm['mixing']:.1f} | "
              f"{tm['features']:.1f} | {cp['rirs']:.1f} / {cp['mixing']:.1f} / "
              f"{cp['features']:.1f} | {m.get('batch_first', '')} |")
    steady = [r for r in rows if not r[3]] or rows
    n_s = sum(r[0] for r in steady)
    per = {k: sum(r[1][k] for r in steady) / n_s for k in ("rirs", "mixing", "features")}
    per_cpu = {k: sum(r[2][k] for r in steady) / n_s for k in ("rirs", "mixing", "features")}
    mean_n = float(np.mean([r[0] for r in rows]))
    print()
    print(f"steady state ({len(steady)} layouts, {n_s} samples), seconds per sample: wall "
          + " / ".join(f"{k} {v * 1e3:.1f} ms" for k, v in per.items())
          + "; CPU " + " / ".join(f"{k} {v * 1e3:.1f} ms" for k, v in per_cpu.items()))
    tot = sum(per.values()) * mean_n
    print(f"per layout ({mean_n:.0f} samples): {tot:.1f} s wall -> 1,000 homes "
          f"{tot * 1000 / 60:.0f} min (+ ~5 compiles); CPU {sum(per_cpu.values()) * mean_n:.1f} s "
          f"-> {sum(per_cpu.values()) * mean_n * 1000 / 60 / (os.cpu_count() or 1):.0f} min "
          f"on {os.cpu_count()} idle cores")
    print(f"mixing split (one chunk of 16, seconds per sample): host NumPy draws "
          f"{share['draws'] * 1e3:.1f} ms, jitted mixing {share['mix'] * 1e3:.1f} ms, "
          f"WebRTC VAD (mic 0) {share['vad'] * 1e3:.2f} ms")


def _sub(args, limit):
    cmd = [sys.executable, __file__, *args]
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=limit, env=env)
    except subprocess.TimeoutExpired:
        return None
    if r.returncode != 0:
        raise RuntimeError(f"{cmd} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--samples", type=int, default=155)
    ap.add_argument("--jobs", default="1,2")
    ap.add_argument("--orders", default="2,3,4,5")
    ap.add_argument("--limit", type=float, default=120.0, help="seconds per source config")
    ap.add_argument("--skip-bank", action="store_true")
    ap.add_argument("--homes", type=int, default=0, help="section 4 only: N random homes")
    ap.add_argument("--seed", type=int, default=0, help="first random-home seed")
    ap.add_argument("--features", default="spectrum,gcc,gccfb,geometry")
    ap.add_argument("--min-samples", type=int, default=0)
    ap.add_argument("--layout-batch", type=int, default=4)
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--from-cache", action="store_true",
                    help="with --homes and --cache-dir: only summarise banks already built")
    ap.add_argument("--_one", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--_src", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--_once", type=int, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._one:
        print(json.dumps(one_bank(int(a._one[0]), int(a._one[1]))))
        return
    if a._src:
        print(json.dumps(one_source(int(a._src[0]), a._src[1] == "1")))
        return
    if a._once:
        print(json.dumps(sources_at_once(a._once)))
        return
    if a.homes:
        homes(a)
        return

    import pyroomacoustics as pra

    print(f"# bench_bank: nproc={os.cpu_count()}, pyroomacoustics {pra.__version__}, "
          f"load average {os.getloadavg()[0]:.1f} at start")
    s = _scene()
    print(f"# thesis_lab: {s.n_samples} samples, {s.array.n_mics} mics, {s.fs} Hz, "
          f"acoustics {s.acoustics}")
    if not a.skip_bank:
        print("\n## build_bank from an empty cache "
              f"({a.samples} samples; RIRs / mixing / features in seconds)")
        print("| jobs | samples | dropped | RIRs | mixing | features | total | CPU s RIRs / mixing "
              "/ features | bank MiB | RIR cache MiB | peak RSS parent / worker MiB |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for j in [int(x) for x in a.jobs.split(",")]:
            r = _sub(["--_one", str(j), str(a.samples)], None)
            c = r["cpu"]
            print(f"| {j} | {r['n']} | {r['dropped']} | {r['rirs']:.1f} | {r['mixing']:.1f} | "
                  f"{r['features']:.1f} | {r['total']:.1f} | {c['rirs']:.0f} / {c['mixing']:.0f} / "
                  f"{c['features']:.0f} | {r['bank_mib']:.1f} | "
                  f"{r['rir_cache_mib']:.1f} | {r['peak_parent_mib']:.0f} / "
                  f"{r['peak_worker_mib']:.0f} |", flush=True)
    print("\n## pyroomacoustics per source, thesis plan, 16 mics, 48 kHz "
          f"(stopped past {a.limit:.0f} s)")
    print("| order | ray tracing | walls | pyroomacoustics s | of which ISM s | "
          "render_polygon s | ratio | visible images | identical |")
    print("|---|---|---|---|---|---|---|---|---|")
    for rt in (False, True):
        for o in [int(x) for x in a.orders.split(",")]:
            r = _sub(["--_src", str(o), "1" if rt else "0"], a.limit * 2 + 30)
            if r is None or r["pra_s"] > a.limit:
                print(f"| {o} | {rt} | | > {a.limit:.0f} (stopped) | | | | | |", flush=True)
                break
            print(f"| {o} | {rt} | {r['n_walls']} | {r['pra_s']:.2f} | {r['ism_s']:.2f} | "
                  f"{r['ours_s']:.2f} | {r['ours_s'] / r['pra_s']:.2f} | "
                  f"{r['visible_images']} | {r['identical']} |", flush=True)
    r = _sub(["--_once", "4"], 600)
    print("\n## 4 sources, scene settings: seconds per source")
    print(f"one room per source {r['one_per_room']:.2f} s, all in one room "
          f"{r['all_at_once']:.2f} s")


if __name__ == "__main__":
    main()
