"""Benchmark: every stage of a random home's per-sample path against that stage's own limit.

First it measures this machine: GEMM GFLOP/s (a 1024 x 1024 float32 matmul, NumPy and
JAX), FFT GFLOP/s (real FFTs of 16,384 points, counted as ``2.5 N log2 N``) and memory
bandwidth (a 256 MiB float32 copy, bytes read + written). Then each stage of the bank a
random home builds (``scenes/random_homes.toml``: 16 mics, 16 kHz, 0.5 s cuts, 0.4 s
RIRs) in CPU ms per sample (process CPU time, all threads, best of ``--reps`` warm
calls of the library's own per-batch function on a chunk of samples), beside its limit:
the stage's FFT FLOPs at the FFT rate plus its other FLOPs at the GEMM rate, or the bytes
it must write (and read) at the bandwidth, whichever is longer (a roofline). The FLOP
counts are the work of the algorithm (an FFT is ``2.5 N log2 N``), not of the kernel that
runs, so ``ratio = measured / limit`` says how far a stage is from what the machine could
do. The stages:

* ``rirs``: :func:`jaxssl.acoustics.jax_driver.render_layouts` of 2 homes, one per call (image
  sources + diffuse tail; limit: writing the RIRs only, a loose bound);
* ``speech``: ``draw_speech`` (clip excerpt, level) per sample on the host;
* ``noise draws``, ``convolution``, ``diffuse noise``: the parts of the mixing with
  ``draws='numpy'`` (host NumPy normals, STFT-domain Habets mixing); ``mixing``:
  :func:`jaxssl.data.mixing.mix_chunk` (all of them, input gain; the host draws not
  included); ``counter noise`` and ``mixing (counter)``: the same with
  ``draws='counter'`` (noise generated on the device in one pass, nothing on the host);
* ``vad``: WebRTC VAD on mic 0 (host);
* ``stft``: :func:`jaxssl.signal.stft` with the thesis spectrum's parameters;
* ``gcc``, ``gccfb``, ``spectrum``: :func:`jaxssl.data.features.feature_fns` (the bank's
  stored values);
* ``ae encode``: :func:`jaxssl.nn.autoencoder.encode` (``compact-std``) of the spectra;
* ``episodes``: HARAM (the HARAM+GCC arm's settings) over 100 orderings of 120 samples,
  per streamed sample of one home (limit: one activation per node and step with a node
  per sample, ``2 x 2D`` operations each, an upper estimate of the work).

Usage: ``python evals/bench_stages.py [--reps 3] [--skip rirs,ae,episodes] [--write]``
(``--write`` also writes ``docs/sections/bench_stages.md``). Run it on an idle machine:
the load average is printed (not written) with the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _best(f, *args, reps=3):
    """(CPU s, wall s) of the fastest of ``reps`` warm calls (one warm-up call first)."""
    jax.block_until_ready(f(*args))
    cpu = wall = math.inf
    for _ in range(reps):
        c, w = time.process_time(), time.perf_counter()
        jax.block_until_ready(f(*args))
        cpu, wall = min(cpu, time.process_time() - c), min(wall, time.perf_counter() - w)
    return cpu, wall


def fft_flops(n, count=1):
    """FLOPs of ``count`` real FFTs of ``n`` points (``2.5 n log2 n``, half a complex FFT)."""
    return count * 2.5 * n * math.log2(n)


def machine(reps):
    """GEMM / FFT GFLOP/s and bandwidth (GB/s) of this process, JAX and NumPy, CPU time."""
    rng = np.random.default_rng(0)
    a = rng.standard_normal((1024, 1024)).astype(np.float32)
    ja = jnp.asarray(a)
    mm = jax.jit(lambda x: x @ x)
    g_np = 2 * 1024**3 / _best(lambda x: x @ x, a, reps=reps)[0] / 1e9
    g_jax = 2 * 1024**3 / _best(mm, ja, reps=reps)[0] / 1e9
    x = rng.standard_normal((128, 16384)).astype(np.float32)
    f = fft_flops(16384, 128)
    f_np = f / _best(lambda v: np.fft.rfft(v), x, reps=reps)[0] / 1e9
    f_jax = f / _best(jax.jit(lambda v: jnp.fft.rfft(v)), jnp.asarray(x), reps=reps)[0] / 1e9
    b = np.ones(2**26, np.float32)
    bw_np = 2 * b.nbytes / _best(lambda v: v.copy(), b, reps=reps)[0] / 1e9
    bw_jax = 2 * b.nbytes / _best(jax.jit(lambda v: v * 2), jnp.asarray(b), reps=reps)[0] / 1e9
    return {"gemm": max(g_np, g_jax), "fft": max(f_np, f_jax), "bw": max(bw_np, bw_jax),
            "detail": dict(gemm_np=g_np, gemm_jax=g_jax, fft_np=f_np, fft_jax=f_jax,
                           bw_np=bw_np, bw_jax=bw_jax)}


@dataclasses.dataclass
class Stage:
    name: str
    cpu_ms: float
    wall_ms: float
    fft: float = 0.0  # FFT FLOPs per sample
    other: float = 0.0  # other FLOPs per sample
    bytes: float = 0.0  # bytes per sample
    note: str = ""

    def limit_ms(self, m):
        compute = self.fft / (m["fft"] * 1e9) + self.other / (m["gemm"] * 1e9)
        return 1e3 * max(compute, self.bytes / (m["bw"] * 1e9))


def _scenes(n=2):
    """``n`` random homes (JAX backend) of one wall count (seeds 0, 5, 10, ...: 2 rooms)."""
    from jaxssl.scene.random_homes import load_random_homes, random_home

    settings = load_random_homes(ROOT / "scenes" / "random_homes.toml")
    out = []
    for s in range(0, 5 * n, 5):
        sc = random_home(settings, s)
        a = dataclasses.replace(sc.acoustics, backend="jax")
        out.append(dataclasses.replace(sc, acoustics=a, samples_per_spot=2,
                                       n_samples=2 * len(sc.spots)))
    return out


def stage_rirs(scenes, reps):
    """One home per call (as the bank builds them, ``LAYOUT_BATCH = 1``)."""
    from jaxssl.acoustics.jax_driver import render_layouts
    from jaxssl.acoustics.rirs import rir_plan

    plans = [rir_plan(s) for s in scenes]
    states = [{} for _ in plans]
    n = sum(len(p["positions"]) for p in plans)

    def run():
        return [render_layouts([p], caps_state=st) for p, st in zip(plans, states, strict=True)]

    cpu, wall = _best(run, reps=reps)
    h = run()[0][0]
    walls = sorted({len(p["geom"][0]) for p in plans})
    return Stage("rirs", cpu / n * 1e3, wall / n * 1e3, bytes=h[0].nbytes,
                 note=f"{'/'.join(map(str, walls))} walls, {h.shape[1]} mics x "
                      f"{h.shape[2]} taps"), plans


def mixing_stages(scene, plan, reps, chunk=16):
    """Stages of :func:`jaxssl.data.mixing.mix_chunk` on ``chunk`` samples of ``scene``."""
    from jaxssl.acoustics.rirs import TAG_SPEECH, sample_rng
    from jaxssl.data import mixing
    from jaxssl.scene import noise as noise_mod
    from jaxssl.scene.sources import LEAD_S, draw_speech
    from jaxssl.signal import fast_len

    fs = int(scene.fs)
    keys = np.resize(np.asarray(plan["keys"]), (chunk, 2))
    m = len(plan["mic_xyz"])
    taps = int(round(scene.acoustics.rir_max_len_s * fs))
    rng = np.random.default_rng(0)
    rirs = (rng.standard_normal((chunk, m, taps)) *
            np.exp(-np.arange(taps) / (0.05 * fs))).astype(np.float32)
    rirs[:, :, 40] += 1.0
    out = []

    def speech():
        return [draw_speech(sample_rng(k, TAG_SPEECH), scene.speech, fs,
                            scene_path=scene.path)[0] for k in keys]

    c, w = _best(speech, reps=reps)
    src = np.stack(speech())
    t_s = src.shape[1]
    out.append(Stage("speech", c / chunk * 1e3, w / chunk * 1e3, bytes=t_s * 8,
                     note="host: clip excerpt + level"))
    n_rev = t_s + taps - 1
    mix = noise_mod.diffuse_mixing(plan["mic_xyz"], fs, 1024)
    c, w = _best(lambda: mixing.host_draws(keys, scene, m, n_rev), reps=reps)
    whites, sensors = mixing.host_draws(keys, scene, m, n_rev)
    out.append(Stage("noise draws", c / chunk * 1e3, w / chunk * 1e3,
                     bytes=(whites[0].nbytes + sensors[0].nbytes),
                     note="host NumPy normals, float64 -> float32"))
    n_conv = t_s - int(round(LEAD_S * fs)) + taps - 1  # the excerpt, without the leading part
    n_fft = fast_len(n_conv)
    conv = jax.jit(lambda s, h: jnp.fft.irfft(jnp.fft.rfft(s, n=n_fft)[:, None] * jnp.fft.rfft(
        h, n=n_fft), n=n_fft)[..., :n_conv])  # the kernel of mix_chunk's convolution
    js = jnp.asarray(src[:, int(round(LEAD_S * fs)):], jnp.float32)
    c, w = _best(conv, js, jnp.asarray(rirs), reps=reps)
    out.append(Stage("convolution", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(n_fft, 2 * m + 1), other=6 * (n_fft // 2 + 1) * m,
                     bytes=4 * m * (taps + 2 * n_conv), note=f"FFT {n_fft}, all mics"))
    dn = jax.jit(lambda x, a: mixing.diffuse_noise_jax(x, a, n_rev))
    jw, ja = jnp.asarray(whites), jnp.asarray(mix, jnp.float32)
    c, w = _best(dn, jw, ja, reps=reps)
    n_frames = -(-(n_rev + 1024) // 512) + 1
    out.append(Stage("diffuse noise", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(1024, 2 * m * n_frames), other=4 * m * m * 513 * n_frames,
                     bytes=4 * m * 3 * n_rev, note="STFT -> per-bin mixing -> ISTFT"))
    lead = int(round(LEAD_S * fs))
    kw = {"lead": lead, "whites": whites, "sensors": sensors}
    c, w = _best(lambda: mixing.mix_chunk(src, rirs, scene, mix, **kw)[0], reps=reps)
    last = out[-2:]
    out.append(Stage("mixing", c / chunk * 1e3, w / chunk * 1e3,
                     fft=sum(s.fft for s in last), other=sum(s.other for s in last),
                     bytes=4 * m * 4 * n_rev, note="mix_chunk, draws='numpy'"))
    n_noise = fast_len(n_rev)
    levels = (10 ** (-scene.noise.snr_db / 10), 10 ** (scene.noise.sensor_noise_db / 10))
    bmix = noise_mod.noise_mixing(plan["mic_xyz"], fs, n_noise, *levels)
    jb, nk = jnp.asarray(bmix, jnp.float32), mixing.noise_keys(keys)
    cn = jax.jit(jax.vmap(lambda k: mixing.counter_noise(k, jb, n_rev)))
    c, w = _best(cn, nk, reps=reps)
    n_f = n_noise // 2 + 1
    out.append(Stage("counter noise", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(n_noise, m), other=4 * m * m * n_f + 40 * m * n_f,
                     bytes=4 * m * (2 * n_f + n_rev), note=f"{m} x {n_f} complex normals, "
                                                         "per-bin mixing, irfft"))
    conv_st = next(st for st in out if st.name == "convolution")
    c, w = _best(lambda: mixing.mix_chunk(src, rirs, scene, bmix, lead=lead, draws="counter",
                                          keys=keys)[0], reps=reps)
    out.append(Stage("mixing (counter)", c / chunk * 1e3, w / chunk * 1e3,
                     fft=conv_st.fft + out[-1].fft, other=conv_st.other + out[-1].other,
                     bytes=4 * m * 3 * n_rev, note="mix_chunk, draws='counter'"))
    rec = np.asarray(mixing.mix_chunk(src, rirs, scene, mix, **kw)[0])
    c, w = _best(lambda: mixing.vad_starts(rec[:, 0], scene), reps=reps)
    out.append(Stage("vad", c / chunk * 1e3, w / chunk * 1e3, bytes=8 * n_rev,
                     note="WebRTC, mic 0, host"))
    seg = int(round(float(scene.speech.segment_s) * fs))
    cuts = rec[:, :, 4800 : 4800 + seg].astype(np.float32)
    return out, cuts


def feature_stages(scene, plan, cuts, reps, chunk=8):
    from jaxssl.data.bank import feature_params
    from jaxssl.data.features import feature_fns
    from jaxssl.signal import fast_len, stft
    from jaxssl.signal.spectral import SPECTRUM_PRESETS

    fs = int(scene.fs)
    x = jnp.asarray(cuts[:chunk])
    m, t = x.shape[1:]
    p = feature_params(plan["mic_xyz"], fs)
    fns = feature_fns(("spectrum", "gcc", "gccfb"), fs, m, p["max_lag"],
                      tuple(sorted(p["gccfb"].items())))
    out = []
    sp = SPECTRUM_PRESETS["thesis"]
    st = jax.jit(lambda v: stft(v[..., : sp.samples_used], nperseg=sp.nperseg,
                                noverlap=sp.nperseg - sp.hop, nfft=sp.nfft, window=sp.window))
    c, w = _best(st, x, reps=reps)
    n_fr = sp.n_frames
    out.append(Stage("stft", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(sp.nfft, m * n_fr), bytes=8 * m * n_fr * (sp.nfft // 2 + 1),
                     note=f"nperseg {sp.nperseg}, hop {sp.hop}, nfft {sp.nfft}"))
    n_pairs, n_lag = m * (m - 1) // 2, 2 * p["max_lag"] + 1
    n = 2 * t - 1
    c, w = _best(fns["gcc"], x, reps=reps)
    out.append(Stage("gcc", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(fast_len(n), m),
                     other=n_pairs * (n // 2 + 1) * (6 + 4 * n_lag), bytes=4 * m * t,
                     note=f"{n_pairs} pairs x {n_lag} lags, {n}-point spectra"))
    g = p["gccfb"]
    n_fr = (t + g["nperseg"]) // g["hop"] + 1
    f_b = g["nperseg"] // 2 + 1
    c, w = _best(fns["gccfb"], x, reps=reps)
    out.append(Stage("gccfb", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(g["nperseg"], m * n_fr),
                     other=n_pairs * f_b * (8 * n_fr + 2 * 2 * n_lag * 3),
                     bytes=2 * n_pairs * g["n_mels"] * n_lag,
                     note=f"{n_fr} frames of {g['nperseg']}, {g['n_mels']} bands"))
    c, w = _best(fns["spectrum"], x, reps=reps)
    out.append(Stage("spectrum", c / chunk * 1e3, w / chunk * 1e3,
                     fft=fft_flops(sp.nfft, m * sp.n_frames) * 255 / 513,
                     other=4 * m * sp.n_frames * 255, bytes=m * 255 * 255,
                     note="255 x 255 log spectrum, uint8"))
    spectra = np.asarray(fns["spectrum"](x))
    return out, spectra


def stage_ae(spectra, reps):
    from jaxssl.nn import autoencoder as ae

    enc = ae.init(jax.random.key(0), "compact-std")
    c, w = _best(lambda s: ae.encode(enc, s), spectra, reps=reps)
    n, m = spectra.shape[:2]
    return Stage("ae encode", c / n * 1e3, w / n * 1e3,
                 other=2 * ae.macs("compact-std")["encoder"] * m, bytes=spectra[0].nbytes,
                 note=f"compact-std, {m} spectra per sample")


def stage_episodes(reps, n=125, d=120 * 17 + 132, n_orders=100, n_steps=120):
    from jaxssl.explore import run_episodes
    from jaxssl.learn import haram

    rng = np.random.default_rng(0)
    rooms = np.arange(n) % 3
    x = np.clip(rng.random((n, d)) * 0.2 + rooms[:, None] * 0.3, 0, 1).astype(np.float32)
    orders = np.stack([rng.permutation(n)[:n_steps] for _ in range(n_orders)])
    travel = np.ones((4, 4), np.float32) - np.eye(4, dtype=np.float32)
    lrn = haram(vigilance=0.965, threshold=0.02, quantized=True, capacity=128)
    c, w = _best(lambda: run_episodes(jax.random.key(0), lrn, x, rooms, orders, travel,
                                      sequential=True).hit_visit, reps=reps)
    work = n_orders * (n_steps * (n_steps + 1) / 2) * 2 * 2 * d  # one node per sample
    return Stage("episodes", c / n_steps * 1e3, w / n_steps * 1e3, other=work / n_steps,
                 note=f"HARAM, {n_orders} orderings, D = {d}")


def table(stages, m):
    lines = [f"Machine: {os.cpu_count()} cores; GEMM {m['gemm']:.1f} GFLOP/s, FFT "
             f"{m['fft']:.1f} GFLOP/s, copy {m['bw']:.1f} GB/s (CPU time).", "",
             "| stage | CPU ms/sample | wall ms/sample | limit ms/sample | ratio | what |",
             "|---|---|---|---|---|---|"]
    for s in stages:
        lim = s.limit_ms(m)
        ratio = f"{s.cpu_ms / lim:.0f}" if lim > 0 else "-"
        lines.append(f"| {s.name} | {s.cpu_ms:.2f} | {s.wall_ms:.2f} | {lim:.3f} | {ratio} | "
                     f"{s.note} |")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--skip", default="", help="comma list of stages to skip (rirs, ae, "
                                               "episodes)")
    ap.add_argument("--write", action="store_true", help="write docs/sections/bench_stages.md")
    a = ap.parse_args()
    skip = {s.strip() for s in a.skip.split(",") if s.strip()}
    load0 = os.getloadavg()[0]
    m = machine(a.reps)
    print(f"# bench_stages: {m['detail']}")
    scenes = _scenes()
    from jaxssl.acoustics.rirs import rir_plan

    stages = []
    if "rirs" not in skip:
        st, plans = stage_rirs(scenes, a.reps)
        stages.append(st)
    else:
        plans = [rir_plan(scenes[0])]
    mx, cuts = mixing_stages(scenes[0], plans[0], a.reps)
    stages += mx
    ft, spectra = feature_stages(scenes[0], plans[0], cuts, a.reps)
    stages += ft
    if "ae" not in skip:
        stages.append(stage_ae(spectra, a.reps))
    if "episodes" not in skip:
        stages.append(stage_episodes(a.reps))
    lines = table(stages, m)
    print("\n".join(lines))
    print(f"load average {load0:.1f} -> {os.getloadavg()[0]:.1f} (not written)")
    if a.write:
        path = ROOT / "docs" / "sections" / "bench_stages.md"
        path.parent.mkdir(parents=True, exist_ok=True)
        head = ["## Per-sample stages (evals/bench_stages.py)", "",
                "CPU ms per sample of each stage of a random home's bank (16 mics, 16 kHz, "
                "0.5 s cuts, 0.4 s RIRs) beside its limit (FFT FLOPs at the FFT rate + other "
                "FLOPs at the GEMM rate, or bytes at the copy bandwidth; ratio = measured / "
                "limit). Rerun: `python evals/bench_stages.py --write`.", ""]
        path.write_text("\n".join(head + lines) + "\n")


if __name__ == "__main__":
    main()
