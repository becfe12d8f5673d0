"""Benchmark: jaxssl DOA kernels and thesis log spectra vs pyroomacoustics and scipy.

DOA: 16-mic UCA (r = 9 cm), fs 16 kHz, nfft 512, 100 STFT frames, 360-point
grid, bins covering 500-4000 Hz (16..127). pyroomacoustics ``locate_sources``
(MUSIC, NormMUSIC, SRP) runs one example at a time (the object is built once);
jaxssl runs the same pseudo-spectrum + peak search jitted and vmapped over a
batch of 64 examples. Each example is a white-noise source at a random azimuth
through fractional-delay filters, plus sensor noise at 20 dB SNR.

Log spectra: the thesis recipe (tukey(0.25), nperseg 256, noverlap 224, nfft
1024, first 24000 samples at 48 kHz, crop 255 x 255, log10, min-max) for 16
channels x 64 samples: ``jaxssl.signal.log_spectrum`` (jitted, lax.map over
samples, vmapped channels) vs ``scipy.signal.stft`` per sample (16 channels at
once) as the thesis code does it, and vs scipy on only the samples the crop
uses (the same shortcut jaxssl takes).

GCC-PHAT features (the HARAM+GCC bank feature): 16 mics x 8000 samples (0.5 s at 16 kHz),
all 120 pairs, lags -8..8, min-max scaled per pair: ``jaxssl.data.features.gcc_all_pairs``
(jitted, chunks of 8 samples; its ``2T - 1 = 15999``-point spectra by Bluestein) vs
``pyroomacoustics.correlate(x_i, x_j, phat=True)`` per pair (the lags cut out, the same
scaling), and vs ``jaxssl.doa.gcc_features`` (one sample per call).

Prints per-example times, ratios and agreement. Run:
``JAX_PLATFORMS=cpu .venv/bin/python evals/bench_doa.py`` (``--quick`` for a smoke run).
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pyroomacoustics as pra  # noqa: E402
import scipy.signal  # noqa: E402
from scipy.signal import fftconvolve  # noqa: E402

from jaxssl import doa  # noqa: E402
from jaxssl.arrays import uca  # noqa: E402
from jaxssl.signal import log_spectrum  # noqa: E402

FS, NFFT, HOP, N_FRAMES, C = 16000, 512, 256, 100, 343.0
GRID = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
BINS = np.arange(int(round(500 * NFFT / FS)), int(round(4000 * NFFT / FS)))  # as pyroomacoustics
MIC = uca(16, 0.09)


def make_examples(n, seed=0):
    rng = np.random.default_rng(seed)
    az = rng.uniform(0, 2 * np.pi, n)
    n_samples = N_FRAMES * HOP  # pyroomacoustics analysis: len//hop frames (zero-padded)
    X = np.empty((n, 16, NFFT // 2 + 1, N_FRAMES), np.complex128)
    for i in range(n):
        delays = MIC[:, :2] @ -np.array([np.cos(az[i]), np.sin(az[i])]) / C * FS
        bank = pra.fractional_delay_filter_bank(delays)
        s = rng.standard_normal(n_samples)
        y = np.array([fftconvolve(s, f, mode="same") for f in bank])
        y += 0.1 * rng.standard_normal(y.shape) * y.std()
        Xi = pra.transform.stft.analysis(y.T, NFFT, HOP, win=np.hanning(NFFT))
        X[i] = np.transpose(Xi, (2, 1, 0))
    return X, az


def timeit(f, repeat):
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def bench_doa(n_batch, n_pra, repeat):
    X, az = make_examples(n_batch)
    X32 = jnp.asarray(X.astype(np.complex64))
    rows = []
    for name, kern in (("MUSIC", doa.music), ("NormMUSIC", doa.norm_music),
                       ("SRP", doa.srp_phat)):
        d = pra.doa.algorithms[name](MIC[:, :2].T, FS, NFFT, c=C, num_src=1)
        pra_az = np.empty(n_pra)

        def run_pra(n, d=d, pra_az=pra_az):
            t = time.perf_counter()
            for i in range(n):
                d.locate_sources(X[i], freq_range=[500.0, 4000.0])
                pra_az[i] = d.azimuth_recon[0]
            return (time.perf_counter() - t) / n

        # all examples once (agreement), then the best of extra passes over 16
        # (the machine is shared: the minimum is the least disturbed estimate)
        t_pra = min([run_pra(n_pra)] + [run_pra(min(16, n_pra)) for _ in range(repeat - 1)])

        def one(Xi, kern=kern):
            P = kern(Xi, MIC, fs=FS, nfft=NFFT, azimuths=GRID, freq_bins=BINS)
            return doa.find_peaks(P, GRID, num_src=1).azimuth[0]

        f = jax.jit(jax.vmap(one))
        t = time.perf_counter()
        jx_az = np.asarray(f(X32).block_until_ready())
        t_compile = time.perf_counter() - t
        t_jx = timeit(lambda f=f: f(X32).block_until_ready(), 2 * repeat) / n_batch
        diff = np.degrees(np.abs(np.angle(np.exp(1j * (jx_az[:n_pra] - pra_az)))))
        truth = np.degrees(np.abs(np.angle(np.exp(1j * (jx_az - az)))))
        rows.append((name, t_pra, t_jx, t_compile, int(np.sum(diff < 1e-3)),
                     int(np.sum(diff <= 1.0 + 1e-9)), n_pra, float(np.max(truth))))
    print(f"\nDOA: 16 mics, fs {FS}, nfft {NFFT}, {N_FRAMES} frames, {len(GRID)}-point grid, "
          f"{len(BINS)} bins (500-4000 Hz); jaxssl float32 jit+vmap over {n_batch}, "
          f"pyroomacoustics float64 one at a time ({n_pra} examples)")
    print(f"{'method':<10}{'pra ms/ex':>11}{'jaxssl ms/ex':>14}{'ratio':>8}{'compile s':>11}"
          f"{'same az':>9}{'<=1 deg':>9}{'max err vs truth':>18}")
    for name, tp, tj, tc, same, close, n, err in rows:
        print(f"{name:<10}{tp * 1e3:>11.2f}{tj * 1e3:>14.2f}{tp / tj:>7.1f}x{tc:>11.1f}"
              f"{same:>5}/{n:<3}{close:>5}/{n:<3}{err:>15.1f} deg")
    return rows


def _scipy_log_spectrum(x):
    """The thesis recipe in scipy: x [channels, samples] at 48 kHz -> [channels, 255, 255]."""
    _, _, Z = scipy.signal.stft(x, fs=48000, window=("tukey", 0.25), nperseg=256, noverlap=224,
                                nfft=1024)
    m = np.log10(np.abs(Z[..., :255, :255]))
    lo = m.min(axis=(-2, -1), keepdims=True)
    hi = m.max(axis=(-2, -1), keepdims=True)
    return (m - lo) / (hi - lo)


def bench_spectra(n_samples, repeat):
    rng = np.random.default_rng(1)
    x = rng.standard_normal((n_samples, 16, 24000)).astype(np.float32)
    used = 254 * 32 + 256  # samples the 255 x 255 crop depends on (scipy padding: +128)

    def run_scipy(full=True):
        return [_scipy_log_spectrum(x[i] if full else x[i, :, :used]) for i in range(n_samples)]

    f = jax.jit(lambda xs: jax.lax.map(lambda s: log_spectrum(s, fs=48000), xs))
    xj = jnp.asarray(x)
    t = time.perf_counter()
    out = np.asarray(f(xj).block_until_ready())
    t_compile = time.perf_counter() - t
    t_jx = timeit(lambda: f(xj).block_until_ready(), repeat)
    res = {}

    def keep(full):
        res[full] = run_scipy(full)

    t_sp = timeit(lambda: keep(True), max(1, repeat - 1))
    t_sp_crop = timeit(lambda: keep(False), max(1, repeat - 1))
    ref, ref_crop = np.stack(res[True]), np.stack(res[False])
    err = float(np.max(np.abs(out - ref)))
    n = n_samples * 16
    print(f"\nlog spectra (thesis recipe, 48 kHz): {n_samples} samples x 16 channels = {n} "
          f"spectra of 255 x 255; jaxssl float32 jit (lax.map over samples), scipy float64")
    print(f"{'method':<34}{'ms/sample':>10}{'ms/spectrum':>13}{'jaxssl speed-up':>17}")
    for name, tt in (("scipy.signal.stft, 24000 samples", t_sp),
                     ("scipy.signal.stft, first 8384", t_sp_crop), ("jaxssl.signal.log_spectrum",
                                                                    t_jx)):
        print(f"{name:<34}{tt / n_samples * 1e3:>10.2f}{tt / n * 1e3:>13.3f}{tt / t_jx:>16.1f}x")
    print(f"jaxssl compile {t_compile:.1f} s; max |jaxssl - scipy| = {err:.2e} "
          f"(scipy crop shortcut vs full: {np.max(np.abs(ref_crop - ref)):.1e})")
    return t_sp / t_jx, t_sp_crop / t_jx, err


def bench_gcc(n_samples, repeat, max_lag=8):
    from jaxssl.arrays import mic_pairs
    from jaxssl.data.features import gcc_all_pairs

    rng = np.random.default_rng(0)
    src = rng.standard_normal((n_samples, 8000 + 64))
    x = np.stack([[np.roll(s, int(d))[:8000] for d in rng.integers(-max_lag, max_lag + 1, 16)]
                  for s in src]) + 0.3 * rng.standard_normal((n_samples, 16, 8000))
    x = x.astype(np.float32)
    pairs = mic_pairs(16)

    def run_pra():
        out = np.empty((n_samples, len(pairs), 2 * max_lag + 1))
        for n in range(n_samples):
            for p, (i, j) in enumerate(pairs):
                full = pra.correlate(x[n, i].astype(np.float64), x[n, j].astype(np.float64),
                                     phat=True)
                r = full[7999 - max_lag : 7999 + max_lag + 1]
                out[n, p] = (r - r.min()) / (r.max() - r.min())
        return out

    chunk = jax.jit(lambda v: gcc_all_pairs(v, max_lag=max_lag))
    t = time.perf_counter()
    jax.block_until_ready(chunk(x[:8]))
    t_compile = time.perf_counter() - t

    def run_jax():
        return np.concatenate([np.asarray(chunk(x[s : s + 8])) for s in range(0, n_samples, 8)])

    one = jax.jit(lambda v: doa.gcc_features(v, pairs, max_lag=max_lag))
    jax.block_until_ready(one(x[0]))
    tp = timeit(run_pra, 1)
    tj = timeit(run_jax, 2 * repeat)
    t1 = timeit(lambda: [jax.block_until_ready(one(v)) for v in x], 2 * repeat)
    err = float(np.abs(run_jax() - run_pra()).max())
    print(f"\nGCC-PHAT features: {n_samples} samples x 120 pairs x {2 * max_lag + 1} lags, "
          "16 mics x 8000 samples")
    print(f"{'method':<34}{'ms/sample':>10}{'speed-up vs pra':>17}")
    for name, tt in (("pyroomacoustics.correlate per pair", tp), ("jaxssl gcc_features", t1),
                     ("jaxssl gcc_all_pairs (chunks of 8)", tj)):
        print(f"{name:<34}{tt / n_samples * 1e3:>10.2f}{tp / tt:>16.1f}x")
    print(f"jaxssl compile {t_compile:.1f} s; max |jaxssl - pyroomacoustics| = {err:.2e} "
          "(float32 vs float64)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="small smoke run")
    args = ap.parse_args(argv)
    n_batch, n_pra, n_spec, repeat = (8, 4, 4, 1) if args.quick else (64, 64, 64, 3)
    # jaxssl repeats are cheap: best of 2*repeat
    print(f"nproc = {os.cpu_count()}, jax {jax.__version__} ({jax.default_backend()}), "
          f"pyroomacoustics {pra.__version__}")
    bench_doa(n_batch, n_pra, repeat)
    bench_spectra(n_spec, repeat)
    bench_gcc(8 if args.quick else 32, repeat)


if __name__ == "__main__":
    main()
