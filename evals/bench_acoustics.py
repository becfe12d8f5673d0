"""Benchmark: JAX acoustic backend vs pyroomacoustics hybrid (ISM + ray tracing).

Usage:
  JAX_PLATFORMS=cpu .venv/bin/python evals/bench_acoustics.py [--seed 4] [--layouts 8]
      [--fidelity-layouts 20] [--pra-sources 3]
  # the reference's own noise: pyroomacoustics at 2000 rays, draws 0 and 1, and
  # the JAX tails, all against a converged 20,000-ray reference (and its own second draw)
  ... --no-speed --pra-rays 20000 --reference-noise --pra-extra 20000:1 \
      --variants coupled-directional,coupled-2.5d [--rir-cache /tmp/pra_rirs]

Speed: one random home (``scenes/random_homes.toml``), 13 source spots at head
height x 16 mics, fs 16 kHz, order 3, the scene's settings (0.4 s RIRs,
pyroomacoustics 2000 rays). pyroomacoustics renders ``--pra-sources`` spots
(per-source cost, 16 mics each); the JAX backend renders all 13 jitted, then a
batch of ``--layouts`` homes vmapped (padded to the same wall count).

Fidelity: ``--fidelity-layouts`` homes, up to two spots each (the first in
line of sight of the array, the first occluded), mic 0 of the array: T30 per
octave band 500 Hz - 4 kHz (Schroeder, -5 ... -35 dB), DRR (+-2.5 ms around
the geometric direct delay; line-of-sight pairs only, an occluded pair has
no direct sound in either backend), total and late (direct + 20 ms onwards) energy of both
backends, with the JAX tail variants of ``--variants`` (one volume or coupled rooms
(``jax_rooms``), decay 'directional' (jax-3 default) or 'fitzroy' (jax-2)).
The reference is pyroomacoustics with ``--pra-rays`` rays (default the scene's 2000) and
random draw 0; ``--pra-extra RAYS:DRAW,...`` and ``--reference-noise`` add pyroomacoustics
sets (other ray counts, independent draws) compared the same way (:func:`fidelity`).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxssl.acoustics import jax_backend as jb  # noqa: E402
from jaxssl.acoustics import render_polygon  # noqa: E402
from jaxssl.acoustics.jax_synth import antoni_windows  # noqa: E402
from jaxssl.acoustics.rirs import scene_geometry  # noqa: E402
from jaxssl.scene import load_random_homes, random_home  # noqa: E402

BANDS = (2, 3, 4, 5)  # 500, 1k, 2k, 4k


def _bands(h, fs, n_bands=7):
    n = h.shape[-1]
    n_fft = 2 ** int(np.ceil(np.log2(2 * n)))
    g2 = antoni_windows(float(fs), n_fft, n_bands) ** 2
    return np.fft.irfft(g2 * np.fft.rfft(h, n_fft)[..., None, :], n_fft)[..., :n]


def t30_np(h, fs, fit=(-5.0, -35.0)):
    """Reverberation time (s) of ``h`` ``[n]``: a line fitted to its Schroeder decay curve
    between ``fit`` dB (default -5 ... -35 dB: T30; ``(-5, -25)``: T20), extrapolated to 60 dB.
    NaN when fewer than 10 samples lie in the range. ISO 3382-1; Schroeder, JASA 37, 1965.
    The curve of a truncated RIR bends down at its end (test_bench_metrics.py)."""
    top, bottom = fit
    e = np.cumsum(h[::-1] ** 2)[::-1]
    edc = 10 * np.log10(e / e[0] + 1e-30)
    t = np.arange(len(h)) / fs
    sel = (edc <= top) & (edc >= bottom)
    if sel.sum() < 10 or edc.min() > bottom:
        return np.nan
    return -60.0 / np.polyfit(t[sel], edc[sel], 1)[0]


def drr_db(h, dist, fs, c=343.0):
    n0 = int(round(dist / c * fs)) + 40
    w = int(0.0025 * fs)
    e = h**2
    return 10 * np.log10(e[max(n0 - w, 0) : n0 + w].sum() / (e[n0 + w :].sum() + 1e-30) + 1e-30)


def home(settings, seed, n_spots=None):
    sc = random_home(settings, seed)
    corners, walls, floor, ceil, height, _ = scene_geometry(sc)
    spots = np.asarray(sc.spots, float)
    if n_spots is not None:
        spots = np.resize(spots, (n_spots, 2))
    src = np.concatenate([spots, np.full((len(spots), 1), 1.6)], axis=1)
    return sc, (corners, height, walls, floor, ceil), sc.mic_xyz(), src


def bench_speed(settings, seed, n_layouts, n_pra, reps=5, decays=("directional",)):
    sc, geom, mic, src = home(settings, seed, 13)
    fs = sc.fs
    acs = sc.acoustics
    corners, height, walls, floor, ceil = geom
    print(f"home seed {seed}: {len(corners)} walls, {len(sc.room_names)} rooms, "
          f"{len(src)} spots x {len(mic)} mics, fs {fs}, order {acs.ism_order}, "
          f"{acs.rir_max_len_s} s, pra n_rays {acs.n_rays}")
    t, c = time.perf_counter(), time.process_time()
    ref = render_polygon(corners, height, walls, floor, ceil, mic, src[:n_pra], fs=fs,
                         settings=acs)
    t_pra = (time.perf_counter() - t) / n_pra
    c_pra = (time.process_time() - c) / n_pra
    print(f"pyroomacoustics hybrid: {t_pra:.2f} s wall, {c_pra:.2f} s CPU per source (16 mics)"
          f" -> {len(mic) / t_pra:.1f} RIRs/s (load {os.getloadavg()[0]:.1f})")

    # JAX, one layout, all 13 spots (first call compiles); the coupled-room tail as
    # render_rirs / build_banks use it for these polygon plans
    from jaxssl.acoustics.jax_rooms import rooms_of_scene

    rooms = rooms_of_scene(sc)
    for decay in decays:  # tail models back to back (CPU seconds: robust to the load)
        t = time.perf_counter()
        out = jb.render(corners, height, walls, floor, ceil, mic, src, fs=fs, settings=acs,
                        rooms=rooms, decay=decay)
        t_first = time.perf_counter() - t
        t_one, c_one = [], []
        for _ in range(reps):
            t, c = time.perf_counter(), time.process_time()
            out = jb.render(corners, height, walls, floor, ceil, mic, src, fs=fs,
                            settings=acs, rooms=rooms, decay=decay)
            t_one.append(time.perf_counter() - t)
            c_one.append(time.process_time() - c)
        t_med, c_med, c_min = (float(np.median(t_one)), float(np.median(c_one)),
                               float(np.min(c_one)))
        rate1 = out.shape[0] * out.shape[1] / t_med
        print(f"jax render (1 home, 13 spots, {'coupled' if rooms else 'single'} tail, decay "
              f"{decay!r}, median of {reps}): first call {t_first:.1f} s (compile), then "
              f"{t_med:.3f} s wall, {c_med:.3f} s CPU (best {c_min:.3f}) -> {rate1:.0f} "
              f"RIRs/s; per RIR {rate1 / (len(mic) / t_pra):.0f}x pyroomacoustics by wall, "
              f"{c_pra * len(src) / c_med:.0f}x by CPU seconds (load {os.getloadavg()[0]:.1f})")

    # JAX, a batch of layouts vmapped (pad to the largest wall count)
    homes = [home(settings, seed + i, 13) for i in range(n_layouts)]
    n_w = max(len(h[1][0]) for h in homes)
    lays = [jb.prepare_layout(*h[1][:2], *h[1][2:], fs=fs, air_absorption=acs.air_absorption,
                              n_walls=n_w) for h in homes]
    stacked = jb.stack_layouts(lays)
    arr = jb.as_arrays(stacked)
    mics = jnp.asarray(np.stack([h[2] for h in homes]))
    srcs = jnp.asarray(np.stack([h[3] for h in homes]))
    t = time.perf_counter()
    src_caps, caps = jb.default_caps(n_w, acs.ism_order)
    t_caps = time.perf_counter() - t
    cfg = jb.make_config(fs=fs, order=acs.ism_order, n_walls=n_w,
                         n_bands=lays[0].wall_alpha.shape[1],
                         n_taps=int(round(acs.rir_max_len_s * fs)), caps=caps, tail=True,
                         src_caps=src_caps)
    keys = jax.random.split(jax.random.PRNGKey(0), n_layouts)
    fn = jax.jit(jax.vmap(lambda lay, m, s, k: jb.render_layout(lay, m, s, k, cfg)))
    t = time.perf_counter()
    jax.block_until_ready(fn(arr, mics, srcs, keys))
    t_c = time.perf_counter() - t
    t, c = time.perf_counter(), time.process_time()
    res = jax.block_until_ready(fn(arr, mics, srcs, keys))
    t_b, c_b = time.perf_counter() - t, time.process_time() - c
    n_rirs = n_layouts * 13 * len(mic)
    rate = n_rirs / t_b
    print(f"jax vmapped over {n_layouts} homes (single-volume tail, padded to {n_w} walls, "
          f"beam slots {src_caps}, array slots {caps}, default sizes {t_caps:.1f} s): "
          f"compile+run {t_c:.1f} s, run {t_b:.2f} s wall, {c_b:.2f} s CPU -> {rate:.0f} "
          f"RIRs/s, {rate / (len(mic) / t_pra):.0f}x pyroomacoustics by wall, "
          f"{c_pra * 13 * n_layouts / c_b:.0f}x by CPU; overflow {bool(res[2].any())}")
    print(f"  1,000 homes x 13 spots x 16 mics (RIRs only): {1000 * 13 * 16 / rate / 60:.1f} min "
          f"(pyroomacoustics: {1000 * 13 * t_pra / 3600:.1f} h)")
    return ref, out


#: Fidelity variants: name -> (coupled rooms?, tail decay[, pyroomacoustics' tail level[,
#: pyroomacoustics' hybrid bookkeeping[, door coupling]]]).
#: 'coupled-fitzroy' is what VERSION jax-2 rendered for polygon plans, 'coupled-directional'
#: the jax-3 default, 'coupled-2.5d' the '2.5d' option (exact floor/ceiling images,
#: pyroomacoustics' tail-synthesis gain), '-phys' without that gain; '-pra': ``pra_hybrid``
#: (the tail counts paths from the K-th reflection on and carries pyroomacoustics'
#: synthesis gain at its own rate argument, ``jax_backend.make_config``); '-door': with
#: ``door_coupling`` too (the array hears the rooms it sees through the doors, the
#: source emits into the rooms it sees, ``jax_rooms.door_views``).
VARIANTS = {"coupled-directional": (True, "directional"), "coupled-fitzroy": (True, "fitzroy"),
            "single-directional": (False, "directional"), "single-fitzroy": (False, "fitzroy"),
            "coupled-2.5d": (True, "2.5d"), "single-2.5d": (False, "2.5d"),
            "coupled-2.5d-phys": (True, "2.5d", False),
            "coupled-directional-pra": (True, "directional", True, True),
            "coupled-2.5d-pra": (True, "2.5d", True, True),
            "coupled-directional-door": (True, "directional", True, False, True),
            "coupled-directional-pra-door": (True, "directional", True, True, True),
            "coupled-2.5d-pra-door": (True, "2.5d", True, True, True)}


#: Seed stride between pyroomacoustics draws: draw ``d`` seeds ``render_polygon(seed=d * DRAW_SEED)``
#: (which seeds source ``g`` of a call with ``seed + g``), so draw 0 is the historic seed 0.
DRAW_SEED = 100_003


def pra_label(n_rays, draw):
    """Row label of a pyroomacoustics RIR set, e.g. ``'pra 2000 rays d0'``."""
    return f"pra {n_rays} rays d{draw}"


def parse_pra_sets(text):
    """``'2000:1,20000'`` -> ``[(2000, 1), (20000, 0)]`` (rays, draw); empty text -> ``[]``."""
    out = []
    for item in filter(None, (t.strip() for t in text.split(","))):
        rays, _, draw = item.partition(":")
        try:
            n, d = int(rays), int(draw or 0)
        except ValueError:
            raise ValueError(f"--pra-extra: expected RAYS[:DRAW] items, got {item!r}") from None
        if n < 1 or d < 0:
            raise ValueError(f"--pra-extra: need RAYS >= 1 and DRAW >= 0, got {item!r}")
        out.append((n, d))
    return out


def cached(cache, name, key, fn, *args, **kwargs):
    """``np.asarray(fn(*args, **kwargs))``, stored in folder ``cache`` as
    ``{name}_{hash of key}.npz`` and read back from there next time; no ``cache``: no file."""
    import hashlib

    if not cache:
        return np.asarray(fn(*args, **kwargs))
    path = os.path.join(cache, f"{name}_{hashlib.sha1(repr(key).encode()).hexdigest()[:16]}.npz")
    if os.path.exists(path):
        return np.load(path)["rirs"]
    out = np.asarray(fn(*args, **kwargs))
    os.makedirs(cache, exist_ok=True)
    np.savez(path, rirs=out)
    return out


def _jax_source_hash():
    """sha1 of the acoustics package's source (the JAX RIRs' cache key: any code change)."""
    import glob
    import hashlib

    import jaxssl.acoustics as pkg

    files = sorted(glob.glob(os.path.join(os.path.dirname(pkg.__file__), "*.py")))
    return hashlib.sha1(b"".join(open(f, "rb").read() for f in files)).hexdigest()


def render_pra(geom, mic, src, fs, acs, n_rays, draw, cache=None, tag=""):
    """pyroomacoustics hybrid RIRs ``[S, M, taps]`` with ``n_rays`` rays and random draw ``draw``.

    pyroomacoustics 0.10.1 has two random streams, both set by ``pra.random.seed`` (which
    ``render_polygon(seed=...)`` calls before each source): the C++ Mersenne Twister that picks
    the Lambertian direction of a scattered ray at each wall hit (``libroom_src/wall.cpp``
    ``Wall::sample_lambertian_reflection``, called from ``room.cpp`` ``Room::simul_ray``; the
    ray start directions are a fixed Fibonacci sphere), and the NumPy generator of the tail
    synthesis (``simulation/rt.py`` ``poisson_sequence`` / ``binary_sequence`` /
    ``directional_sequence``). Another seed redraws both. ``cache``: see :func:`cached`
    (keyed by ``tag``, the settings and the pyroomacoustics version).
    """
    import dataclasses

    import pyroomacoustics as pra

    corners, height, walls, floor, ceil = geom
    st = dataclasses.replace(acs, n_rays=int(n_rays))
    key = (tag, st, fs, np.asarray(mic).tolist(), np.asarray(src).tolist(), draw,
           pra.__version__)
    return cached(cache, f"pra_{tag}_{n_rays}_d{draw}", key, render_polygon, corners, height,
                  walls, floor, ceil, mic, src, fs=fs, settings=st, seed=draw * DRAW_SEED)


def compare_rir(ref, est, dist, fs, los, fit=(-5.0, -35.0)):
    """The fidelity metrics of one RIR ``est`` against ``ref`` (both ``[taps]``, mic 0).

    T30 (or the decay time of ``fit``) per band of :data:`BANDS` (:func:`t30_np` of
    :func:`_bands`), DRR (:func:`drr_db`,
    NaN for an occluded pair), total and late (direct + 20 ms on) energy ratios in dB.
    """
    br, be = _bands(ref, fs), _bands(est, fs)
    n_late = int(round(dist / 343.0 * fs)) + 40 + int(0.02 * fs)
    return dict(los=bool(los),
                t30_ref=np.array([t30_np(br[b], fs, fit) for b in BANDS]),
                t30_est=np.array([t30_np(be[b], fs, fit) for b in BANDS]),
                drr_ref=drr_db(ref, dist, fs) if los else np.nan,
                drr_est=drr_db(est, dist, fs) if los else np.nan,
                level_db=10 * np.log10(np.sum(est**2) / np.sum(ref**2)),
                late_db=10 * np.log10(np.sum(est[n_late:] ** 2) / np.sum(ref[n_late:] ** 2)))


def fidelity(settings, n_layouts, first_seed=100, variants=("coupled-directional",
                                                             "coupled-fitzroy"),
             pra_rays=None, pra_extra=(), reference_noise=False, cache=None, rir_len=None,
             fit=(-5.0, -35.0)):
    """T30 / DRR / level against a pyroomacoustics reference on ``n_layouts`` homes (mic 0, up
    to 2 spots each: the first in line of sight, the first occluded).

    The reference is pyroomacoustics with ``pra_rays`` rays (default: the scene's) and draw 0.
    Rows: each JAX tail of ``variants`` (:data:`VARIANTS`) and each pyroomacoustics set
    ``(rays, draw)`` of ``pra_extra`` against the reference. ``reference_noise`` adds the
    scene-ray sets of draws 0 and 1 and the row draw 1 vs draw 0 (the reference's own noise
    at its default ray count); a second draw at ``pra_rays`` is ``pra_extra=[(pra_rays, 1)]``,
    and its row vs the reference is the converged reference's own noise floor. ``rir_len``:
    RIR length in seconds for both backends (default the scene's ``rir_max_len_s``; Schroeder
    T30 needs the decay to pass -35 dB well inside the RIR, see tests/acoustics_jax/
    test_bench_metrics.py). ``fit``: the decay range of the "T30" columns (dB; (-5, -25) for
    T20). ``cache``: a folder for the RIRs (:func:`cached`).
    Returns ``{row label: [metric dict per RIR]}``.
    """
    import dataclasses

    import shapely

    from jaxssl.acoustics.jax_rooms import rooms_of_scene

    ref_set = None
    code = _jax_source_hash() if cache else None
    extra = list(pra_extra)
    pairs = []  # (estimate label, reference label)
    rows = {}
    for seed in range(first_seed, first_seed + n_layouts):
        sc, geom, mic, src = home(settings, seed)
        acs = sc.acoustics
        if rir_len is not None:
            acs = dataclasses.replace(acs, rir_max_len_s=float(rir_len))
        if ref_set is None:
            scene_rays = int(acs.n_rays)
            ref_set = (int(pra_rays or scene_rays), 0)
            if reference_noise:
                extra += [(scene_rays, 0), (scene_rays, 1)]
            extra = [e for i, e in enumerate(extra) if e != ref_set and e not in extra[:i]]
            ref = pra_label(*ref_set)
            pairs = [(v, ref) for v in variants] + [(pra_label(*e), ref) for e in extra]
            if reference_noise and ref_set != (scene_rays, 0):
                pairs.append((pra_label(scene_rays, 1), pra_label(scene_rays, 0)))
            rows = {p: [] for p in pairs}
        poly = shapely.Polygon(geom[0])
        m0 = mic[:1]
        los = np.array([poly.buffer(1e-6).contains(shapely.LineString([m0[0, :2], p[:2]]))
                        for p in src])
        pick = [i for i in (np.flatnonzero(los)[:1].tolist() + np.flatnonzero(~los)[:1].tolist())]
        rirs = {pra_label(*s): render_pra(geom, m0, src[pick], sc.fs, acs, *s, cache=cache,
                                          tag=f"home{seed}")
                for s in [ref_set] + extra}
        corners, height, walls, floor, ceil = geom
        for name in variants:
            coupled, decay, *level = VARIANTS[name]
            key = (f"home{seed}", name, acs, sc.fs, m0.tolist(), src[pick].tolist(), code)
            rirs[name] = cached(cache, f"jax_home{seed}_{name}", key, jb.render, corners,
                                height, walls, floor, ceil, m0, src[pick], fs=sc.fs,
                                settings=acs, rooms=rooms_of_scene(sc) if coupled else None,
                                decay=decay, pra_level=level[0] if level else True,
                                **({"pra_hybrid": True} if level[1:] and level[1] else {}),
                                **({"door_coupling": True} if level[2:] and level[2] else {}))
        for j, i in enumerate(pick):
            d = float(np.linalg.norm(src[i] - m0[0]))
            for est, refl in pairs:
                rows[(est, refl)].append(dict(seed=seed, spot=i, **compare_rir(
                    rirs[refl][j, 0], rirs[est][j, 0], d, sc.fs, los[i], fit)))
        print(f"  home {seed}: done ({len(rows[pairs[0]]) if pairs else 0} RIRs, load "
              f"{os.getloadavg()[0]:.1f})", flush=True)
    summary = [_report(f"{est} vs {refl}", rr, n_layouts, acs, fit)
               for (est, refl), rr in rows.items()]
    print("\nsummary (T30: within 15 % / median error / p90 |err| per band 500, 1k, 2k, 4k Hz; "
          "DRR line of sight: within 2 dB / median / p90 |err|):")
    print("| row | T30 500 | T30 1k | T30 2k | T30 4k | DRR (LOS) |\n|---|---|---|---|---|---|")
    for line in summary:
        print(line)
    return rows


def _report(name, rows, n_layouts, acs, fit=(-5.0, -35.0)):
    """Print the metrics of ``rows`` (from :func:`compare_rir`); returns a markdown table row."""
    t30_err = np.array([(r["t30_est"] - r["t30_ref"]) / r["t30_ref"] for r in rows])
    los_rows = [r for r in rows if r["los"]]
    drr_err = np.array([r["drr_est"] - r["drr_ref"] for r in los_rows])
    n_occ = len(rows) - len(los_rows)
    print(f"fidelity (decay times fitted over {fit[0]:g} ... {fit[1]:g} dB), {name}, over "
          f"{n_layouts} homes ({len(rows)} RIRs: {len(los_rows)} "
          f"line-of-sight, {n_occ} occluded), mic 0, order {acs.ism_order}, "
          f"{acs.rir_max_len_s} s:")
    cells = []
    for i, b in enumerate(("500", "1k", "2k", "4k")):
        e = t30_err[:, i][np.isfinite(t30_err[:, i])]
        t_ref = np.array([r["t30_ref"][i] for r in rows])
        print(f"  T30 {b:>3} Hz: rel. error median {np.median(e):+.1%}, |err| median "
              f"{np.median(np.abs(e)):.1%}, p90 {np.quantile(np.abs(e), 0.9):.1%}, "
              f"within 15%: {np.mean(np.abs(e) <= 0.15):.0%} (n={e.size}); reference T30 "
              f"median {np.nanmedian(t_ref):.2f} s, max {np.nanmax(t_ref):.2f} s")
        cells.append(f"{np.mean(np.abs(e) <= 0.15):.0%} / {np.median(e):+.1%} / "
                     f"{np.quantile(np.abs(e), 0.9):.0%}")
    for label, sel in (("line of sight", [r for r in rows if r["los"]]),
                       ("occluded", [r for r in rows if not r["los"]])):
        if sel:
            e = np.array([(r["t30_est"] - r["t30_ref"]) / r["t30_ref"] for r in sel]).ravel()
            e = e[np.isfinite(e)]
            print(f"  T30 all bands, {label}: median {np.median(e):+.1%}, within 15%: "
                  f"{np.mean(np.abs(e) <= 0.15):.0%} (n={e.size})")
    if len(drr_err):
        print(f"  DRR (line of sight): error median {np.median(drr_err):+.1f} dB, |err| median "
              f"{np.median(np.abs(drr_err)):.1f} dB, p90 {np.quantile(np.abs(drr_err), 0.9):.1f}"
              f" dB, within 2 dB: {np.mean(np.abs(drr_err) <= 2):.0%} (n={drr_err.size})")
        cells.append(f"{np.mean(np.abs(drr_err) <= 2):.0%} / {np.median(drr_err):+.1f} dB / "
                     f"{np.quantile(np.abs(drr_err), 0.9):.1f} dB")
    for label, sel in (("line of sight", [r for r in rows if r["los"]]),
                       ("occluded", [r for r in rows if not r["los"]])):
        if sel:
            lv = np.array([r["level_db"] for r in sel])
            print(f"  total energy est/ref ({label}): median {np.median(lv):+.1f} dB, "
                  f"|.| p90 {np.quantile(np.abs(lv), 0.9):.1f} dB")
            lt = np.array([r["late_db"] for r in sel])
            print(f"  late energy (direct + 20 ms ..) est/ref ({label}): median "
                  f"{np.median(lt):+.1f} dB, |.| median {np.median(np.abs(lt)):.1f} dB, "
                  f"p90 {np.quantile(np.abs(lt), 0.9):.1f} dB")
    return f"| {name} | " + " | ".join(cells) + " |"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--layouts", type=int, default=8)
    ap.add_argument("--fidelity-layouts", type=int, default=20)
    ap.add_argument("--pra-sources", type=int, default=3)
    ap.add_argument("--no-speed", action="store_true", help="fidelity part only")
    ap.add_argument("--decays", default="directional",
                    help=f"tail models timed in the speed part (from {list(jb.DECAYS)})")
    ap.add_argument("--variants", default="coupled-directional,coupled-fitzroy",
                    help=f"fidelity variants, from {list(VARIANTS)}")
    ap.add_argument("--pra-rays", type=int, default=None,
                    help="rays of the pyroomacoustics reference (default: the scene's n_rays)")
    ap.add_argument("--pra-extra", default="",
                    help="more pyroomacoustics sets compared to the reference, RAYS[:DRAW],... "
                         "(DRAW: independent random draw, 0 = the reference's seed)")
    ap.add_argument("--reference-noise", action="store_true",
                    help="add pyroomacoustics at the scene's rays, draws 0 and 1, and the row "
                         "draw 1 vs draw 0 (the reference's own noise)")
    ap.add_argument("--rir-cache", default=None,
                    help="folder for .npz copies of the fidelity RIRs (pyroomacoustics keyed by "
                         "its version, JAX by the acoustics package's source)")
    ap.add_argument("--decay-range", default="5,35",
                    help="dB range of the decay-time fit, TOP,BOTTOM below the start (5,35: T30; "
                         "5,25: T20)")
    ap.add_argument("--rir-len", type=float, default=None,
                    help="fidelity RIR length in s, both backends (default the scene's 0.4 s)")
    args = ap.parse_args(argv)
    variants = tuple(v for v in args.variants.split(",") if v)
    if args.pra_rays is not None and args.pra_rays < 1:
        raise ValueError(f"--pra-rays: expected a positive ray count, got {args.pra_rays}")
    pra_extra = parse_pra_sets(args.pra_extra)
    try:
        top, bottom = (float(x) for x in args.decay_range.split(","))
    except ValueError:
        raise ValueError(f"--decay-range: expected TOP,BOTTOM in dB, got {args.decay_range!r}"
                         ) from None
    if not 0 <= top < bottom:
        raise ValueError(f"--decay-range: need 0 <= TOP < BOTTOM, got {args.decay_range!r}")
    for v in variants:
        if v not in VARIANTS:
            raise ValueError(f"--variants: expected names from {list(VARIANTS)}, got {v!r}")
    print(f"nproc {os.cpu_count()}, load average {os.getloadavg()[0]:.1f}")
    settings = load_random_homes("scenes/random_homes.toml")
    if not args.no_speed:
        bench_speed(settings, args.seed, args.layouts, args.pra_sources,
                    decays=tuple(args.decays.split(",")))
    if args.fidelity_layouts:
        fidelity(settings, args.fidelity_layouts, variants=variants, pra_rays=args.pra_rays,
                 pra_extra=pra_extra, reference_noise=args.reference_noise,
                 cache=args.rir_cache, rir_len=args.rir_len, fit=(-top, -bottom))
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
