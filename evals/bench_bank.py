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
   (``scenes/random_homes.toml``, seeds ``--seed`` ..) in a fresh cache per feature list
   (``--variants``, default the issue's two: all four features, and GCC + geometry), by
   default in the issue's configuration: ``--per-home 13`` samples per home (13 spots x 1
   sample, 16 mics, 16 kHz); ``--procs P`` worker processes. Prints per stage (RIRs /
   mixing / features) CPU and wall ms per sample over all layouts and in the steady state
   (without the first batch of each wall count, which holds the compiles), homes/min, the
   1,000-home time and the disk per home; the host draws / jitted mixing / VAD split of one
   chunk; ``--check``: the batched bank equals the per-sample ``build_bank`` bank on the
   first home (key, kept samples, max feature differences). ``--cache-dir DIR
   --from-cache`` only reads the timings stored in already built banks; ``--min-samples
   M`` builds the random-homes experiment's homes (``jaxssl.eval.layouts.layout_scene``).

Usage: ``python evals/bench_bank.py [--samples N] [--jobs 1,2] [--orders 2,3,4,5]``;
``python evals/bench_bank.py --homes 200 --procs 2 --check [--variants 'gcc,geometry']``.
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

    from jaxssl.acoustics import render_polygon
    from jaxssl.acoustics.pyroom import _apply_guard, get_setting, to_pra_material
    from jaxssl.acoustics.rirs import sample_positions, scene_geometry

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
    from jaxssl.acoustics import render_polygon
    from jaxssl.acoustics.rirs import sample_positions, scene_geometry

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


def _home_scenes(seeds, min_samples, per_home=0):
    """Random homes, JAX backend; ``per_home`` > 0: exactly that many samples per home (one
    per spot, spot-major, spots reused when a home has fewer; the issue's configuration
    is 13), else the settings' samples per spot (or ``min_samples`` as the experiment)."""
    import math

    from jaxssl.scene.random_homes import load_random_homes, random_home

    settings = load_random_homes(ROOT / "scenes" / "random_homes.toml")
    over = {"acoustics": {"backend": "jax"}}
    if min_samples:
        from jaxssl.eval.layouts import layout_scene

        return [layout_scene(settings, s, min_samples=min_samples, overrides=over)
                for s in seeds]
    out = []
    for sc in (random_home(settings, s) for s in seeds):
        sc = dataclasses.replace(sc, acoustics=dataclasses.replace(sc.acoustics, backend="jax"))
        if per_home:
            sc = dataclasses.replace(sc, samples_per_spot=math.ceil(per_home / len(sc.spots)),
                                     n_samples=per_home)
        out.append(sc)
    return out


def _stored_meta(path):
    import numpy as np

    with np.load(path) as z:
        return json.loads(str(z["meta"]))


def vad_share(scene, n=16):
    """Seconds per sample of the host draws, the jitted mixing (both noise generators of
    :func:`jaxssl.data.mixing.mix_chunk`) and the host WebRTC VAD, one chunk of n."""
    import jax
    import numpy as np

    from jaxssl.acoustics.rirs import TAG_SPEECH, rir_plan, sample_rng
    from jaxssl.data import mixing as mixing_mod
    from jaxssl.scene import noise as noise_mod
    from jaxssl.scene.sources import LEAD_S, draw_speech
    from jaxssl.signal import fast_len

    plan = rir_plan(scene)
    keys = np.resize(plan["keys"], (n, 2))
    taps = int(round(scene.acoustics.rir_max_len_s * scene.fs))
    rng = np.random.default_rng(0)
    rirs = (rng.standard_normal((n, len(plan["mic_xyz"]), taps)) *
            np.exp(-np.arange(taps) / (0.05 * scene.fs))).astype(np.float32)
    rirs[:, :, 40] += 1.0
    src = np.stack([draw_speech(sample_rng(k, TAG_SPEECH), scene.speech, scene.fs,
                                scene_path=scene.path)[0] for k in keys])
    n_rev = src.shape[1] + taps - 1
    lead = int(round(LEAD_S * scene.fs))
    mixing = noise_mod.diffuse_mixing(plan["mic_xyz"], scene.fs, 1024)
    c = time.process_time()
    w, s_ = mixing_mod.host_draws(keys, scene, len(plan["mic_xyz"]), n_rev)
    t_draw = time.process_time() - c

    def timed(*args, **kw):
        jax.block_until_ready(mixing_mod.mix_chunk(*args, **kw)[0])  # compile
        c = time.process_time()
        rec = jax.block_until_ready(mixing_mod.mix_chunk(*args, **kw)[0])
        return rec, time.process_time() - c

    rec, t_mix = timed(src, rirs, scene, mixing, lead=lead, whites=w, sensors=s_)
    levels = (10 ** (-scene.noise.snr_db / 10), 10 ** (scene.noise.sensor_noise_db / 10))
    bmix = noise_mod.noise_mixing(plan["mic_xyz"], scene.fs, fast_len(n_rev), *levels)
    _, t_counter = timed(src, rirs, scene, bmix, lead=lead, draws="counter", keys=keys)
    ch0 = np.asarray(rec[:, 0])
    c = time.process_time()
    mixing_mod.vad_starts(ch0, scene)
    t_vad = time.process_time() - c
    return {"draws": t_draw / n, "mix": t_mix / n, "counter": t_counter / n, "vad": t_vad / n}


def check_paths(scene, features):
    """One home: the batched ``build_banks`` bank vs the per-sample ``build_bank`` bank (each
    in a fresh cache): same key and kept samples, feature differences (float32 round-off)."""
    import numpy as np

    from jaxssl.data import build_bank, build_banks

    with tempfile.TemporaryDirectory() as d1, tempfile.TemporaryDirectory() as d2:
        a = build_bank(scene, features, cache_dir=d1, progress=False)
        b = build_banks([scene], features, cache_dir=d2, progress=False)[0]
        out = {"same_key": a.meta["bank_key"] == b.meta["bank_key"],
               "same_kept": a.meta["sample_index"] == b.meta["sample_index"],
               "n": a.n_samples}
        if not out["same_kept"]:
            return out
        for k in a.features:
            x, y = a.feature(k), b.feature(k)
            out[k] = float(np.abs(x - y).max())
            if k == "spectrum":
                d = np.abs(a.features[k].astype(int) - b.features[k].astype(int))
                out["spectrum_frac_gt1"] = float(np.mean(d > 1))
    return out


def _summary(seeds, paths, wall, cpu, n_jobs):
    """Per-stage CPU / wall per sample from the banks' meta, homes/min, 1,000-home time."""
    import numpy as np

    metas = [_stored_meta(p) for p in paths]
    rows = []
    for sd, m in zip(seeds, metas, strict=True):
        n = len(m["sample_index"]) + m["n_dropped"]
        rows.append((sd, m.get("n_walls"), n, m["timings"], m["cpu_seconds"],
                     m.get("batch_first", False)))
    stages = ("rirs", "mixing", "features")

    def per(sel, which):
        n_s = sum(r[2] for r in sel)
        return {k: sum(r[which][k] for r in sel) / n_s for k in stages}, n_s

    all_w, n_all = per(rows, 3)
    all_c, _ = per(rows, 4)
    steady = [r for r in rows if not r[5]]
    label = "" if steady else " (none: every layout was in a first batch; all shown)"
    steady = steady or rows
    st_w, n_st = per(steady, 3)
    st_c, _ = per(steady, 4)
    mib = np.array([os.path.getsize(p) for p in paths]) / 2**20
    n_h = len(paths)
    mean_n = n_all / n_h

    def fmt(d):
        return " / ".join(f"{k} {v * 1e3:.1f}" for k, v in d.items()) + \
            f" (sum {sum(d.values()) * 1e3:.1f}) ms"

    print(f"{n_h} homes, {n_all} samples ({mean_n:.1f} per home); {n_jobs} worker process(es); "
          f"{wall:.1f} s wall, {cpu:.1f} CPU s (all processes) -> {cpu / n_all * 1e3:.1f} ms "
          f"CPU per sample, {n_h / wall * 60:.1f} homes/min")
    print(f"per sample, all layouts (compiles included): CPU {fmt(all_c)}; wall {fmt(all_w)}")
    print(f"per sample, steady state ({len(steady)} layouts, {n_st} samples, without the first "
          f"batch of each wall count and process){label}: CPU {fmt(st_c)}; wall {fmt(st_w)}")
    ncpu = os.cpu_count() or 1
    print(f"1,000 homes: {wall / n_h * 1000 / 60:.1f} min at this run's rate (load as above); "
          f"steady-state CPU {sum(st_c.values()) * mean_n * 1000:.0f} s -> "
          f"{sum(st_c.values()) * mean_n * 1000 / 60 / ncpu:.1f} min on {ncpu} idle cores "
          f"(+ the compiles); all-in CPU {cpu / n_h * 1000 / 60 / ncpu:.1f} min on {ncpu} idle "
          "cores")
    print(f"disk: {mib.mean():.2f} MiB per home ({mib.mean() / mean_n * 1024:.0f} KiB per "
          f"sample), {mib.sum():.0f} MiB in all")
    return rows


def homes(a):
    """Section 4 (see the module docstring)."""
    import resource

    seeds = list(range(a.seed, a.seed + a.homes))
    t = time.perf_counter()
    scenes = _home_scenes(seeds, a.min_samples, a.per_home)
    t_scenes = time.perf_counter() - t
    variants = [v for v in (a.variants or a.features or
                            "spectrum,gcc,gccfb,geometry;gcc,geometry").split(";") if v]
    print(f"# bench_bank --homes {a.homes}: nproc={os.cpu_count()}, "
          f"{f'{a.per_home} samples per home' if a.per_home else 'scene samples'}, "
          f"{scenes[0].array.n_mics} mics, fs {scenes[0].fs}; layout batch {a.layout_batch}; "
          f"scenes {t_scenes:.1f} s; uptime: {os.popen('uptime').read().strip()}")
    for feats in variants:
        load0 = os.getloadavg()[0]
        with tempfile.TemporaryDirectory() as tmp:
            cache_dir = a.cache_dir or tmp
            if a.xla_cache:  # workers inherit it; else each build compiles afresh
                os.environ["JAX_COMPILATION_CACHE_DIR"] = a.xla_cache
            ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t, c = time.perf_counter(), time.process_time()
            if a.from_cache:  # only the layouts already built (timings stored in their meta)
                from jaxssl.data.bank import check_features, plan_bank

                fl = check_features(feats)
                plans = [plan_bank(sc, fl, "jax", cache_dir)[3] for sc in scenes]
                sel = [(sd, str(p)) for sd, p in zip(seeds, plans, strict=True) if p.exists()]
                if not sel:
                    raise SystemExit(f"--from-cache: none of the layouts is in {cache_dir}")
                run_seeds, paths = [x[0] for x in sel], [x[1] for x in sel]
            else:
                from jaxssl.data import build_banks

                run_seeds = seeds
                paths = build_banks(scenes, feats, cache_dir=cache_dir, progress=False,
                                    layout_batch=a.layout_batch, keep=False, jobs=a.procs)
            wall = time.perf_counter() - t
            ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = time.process_time() - c + (ch1.ru_utime + ch1.ru_stime) - \
                (ch0.ru_utime + ch0.ru_stime)
            print(f"\n## features {feats}; load average {load0:.1f} -> "
                  f"{os.getloadavg()[0]:.1f}" + (" (timings read from the cached banks)"
                                                if a.from_cache else ""))
            rows = _summary(run_seeds, paths, wall, cpu, a.procs or 1)
            if a.table:
                print("| seed | walls | samples | CPU s RIRs / mixing / features | wall s | "
                      "first batch |")
                print("|---|---|---|---|---|---|")
                for sd, w, n, tm, cp, first in rows:
                    print(f"| {sd} | {w} | {n} | {cp['rirs']:.2f} / {cp['mixing']:.2f} / "
                          f"{cp['features']:.2f} | {sum(tm.values()):.1f} | {first} |")
    share = vad_share(scenes[0])
    print(f"\nmixing split (one chunk of 16, CPU ms per sample): host NumPy draws "
          f"{share['draws'] * 1e3:.1f}, jitted mixing {share['mix'] * 1e3:.1f} (draws='numpy'; "
          f"draws='counter', nothing on the host: {share['counter'] * 1e3:.1f}), "
          f"WebRTC VAD (mic 0) {share['vad'] * 1e3:.2f}")
    if a.check:
        r = check_paths(scenes[0], variants[0])
        print(f"batched == per-sample on home {seeds[0]} ({variants[0]}): {r}")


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
    ap.add_argument("--features", default=None)
    ap.add_argument("--min-samples", type=int, default=0)
    ap.add_argument("--per-home", type=int, default=13,
                    help="samples per home (the issue's 13 spots x 1 sample; 0: the scene's)")
    ap.add_argument("--variants", default=None,
                    help="';'-separated feature lists, each built in a fresh cache (default: "
                         "--features, else 'spectrum,gcc,gccfb,geometry;gcc,geometry')")
    ap.add_argument("--procs", type=int, default=None,
                    help="with --homes: build_banks' worker processes (its jobs; default 1)")
    ap.add_argument("--check", action="store_true",
                    help="with --homes: batched == per-sample on the first home")
    ap.add_argument("--table", action="store_true", help="with --homes: one row per home")
    ap.add_argument("--xla-cache", default=None,
                    help="with --homes: persistent XLA compile cache dir (default: a fresh one "
                         "per feature list, i.e. cold compiles)")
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
