"""Benchmark of the cocktail-party MUSIC kernels: speed against the peers, and multi-source
DoA accuracy against pyroomacoustics' MUSIC.

Speed (one process, same input, outputs checked to agree):
  * SEVD-MUSIC, batched 16-mic (nfft 512, 100 frames, 112 bins, 360 azimuths, 3 sources),
    one covariance over all frames and ``power=2`` (= 16 x pyroomacoustics' spectrum)
    against ``pyroomacoustics.doa.MUSIC.locate_sources`` in a loop;
  * the paper's form (``T_r = 16``-frame windows every 8 frames, ``p = 1``), per frame;
  * GSVD-MUSIC against a NumPy/SciPy loop (``scipy.linalg.eigh(R, K)`` per bin; there is no
    GSVD-MUSIC in pyroomacoustics).

Accuracy: talkers at 2 m from a 16-mic UCA in a 7 x 6 x 3 m pyroomacoustics shoebox, at
least 30 degrees apart, a TV-like pink noise at 2.5 m, per (number of talkers, RT60):
the share of talkers found within 10 degrees by pyroomacoustics MUSIC (``num_src`` = the
number of talkers), and by jaxssl SEVD- and GSVD-MUSIC (noise covariance from a TV-only
lead-in), and how often a talker pyroomacoustics misses is recovered.

Run: ``flock /tmp/jaxssl-heavy.lock nice -n 5 python evals/bench_cocktail_party.py``
(``--trials N``, ``--quick``).
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pyroomacoustics as pra
import scipy.io.wavfile
import scipy.linalg

from jaxssl.experiments.cocktail_party import music
from jaxssl.signal import stft

FS, NFFT = 16000, 512
ROOT = Path(__file__).resolve().parents[1]


def _timeit(f, reps):
    f()
    t = time.perf_counter()
    for _ in range(reps):
        f()
    return (time.perf_counter() - t) / reps


def speed(batch: int, reps: int):
    rng = np.random.default_rng(0)
    M, K, T, A = 16, 112, 100, 360
    mic = pra.circular_2D_array([0, 0], M, 0.0, 0.09)
    mic3 = np.c_[mic.T, np.zeros(M)]
    bins = np.arange(16, 16 + K)
    grid = np.linspace(0, 2 * np.pi, A, endpoint=False)
    X = (rng.standard_normal((batch, M, NFFT // 2 + 1, T))
         + 1j * rng.standard_normal((batch, M, NFFT // 2 + 1, T))).astype(np.complex64)
    a = music.steering_table(mic3, grid, bins, fs=FS, nfft=NFFT)
    Xb = jnp.asarray(X[:, :, bins, :])
    f_one = jax.jit(jax.vmap(lambda x: music.sevd_music(x, a, num_src=3, t_r=T, hop=1,
                                                        power=2)[0]))
    f_win = jax.jit(jax.vmap(lambda x: music.sevd_music(x, a, num_src=3, t_r=16, hop=8)))
    Kn = jnp.asarray(np.broadcast_to(np.eye(M, dtype=np.complex64), (K, M, M)))
    f_g = jax.jit(jax.vmap(lambda x: music.gsvd_music(x, Kn, a, num_src=3, t_r=T, hop=1,
                                                      power=2)[0]))
    doa = pra.doa.algorithms["MUSIC"](mic, FS, NFFT, c=343.0, num_src=3, azimuth=grid)

    def peer():
        out = []
        for b in range(batch):
            doa.locate_sources(X[b], freq_bins=bins)
            out.append(doa.grid.values.copy())
        return np.array(out)

    ours = np.asarray(f_one(Xb)) / M
    ref = peer()
    assert np.allclose(ours, ref, rtol=5e-3), np.abs(ours / ref - 1).max()
    t_j = _timeit(lambda: f_one(Xb).block_until_ready(), reps)
    t_w = _timeit(lambda: f_win(Xb).block_until_ready(), reps)
    t_g = _timeit(lambda: f_g(Xb).block_until_ready(), reps)
    t_p = _timeit(peer, max(1, reps // 3))
    Kr = np.asarray(Kn)
    a_np = np.asarray(a)

    def scipy_gsvd(x):
        z = np.zeros(A)
        for k in range(K):
            R = x[:, k] @ x[:, k].conj().T / T
            _, E = scipy.linalg.eigh(R, Kr[k])
            En = E[:, : M - 3]
            z += M / np.sum(np.abs(a_np[:, k].conj() @ En) ** 2, axis=1)
        return z / K

    g_ref = np.array([scipy_gsvd(np.asarray(X[b][:, bins])) for b in range(batch)])
    assert np.allclose(np.asarray(f_g(Xb)), g_ref, rtol=5e-3)
    t_s = _timeit(lambda: [scipy_gsvd(np.asarray(X[b][:, bins])) for b in range(batch)], 1)
    print(f"speed: batch {batch}, 16 mics, nfft 512, {T} frames, {K} bins, {A} azimuths, "
          f"3 sources, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    print(f"  SEVD-MUSIC (one covariance)   jaxssl {1e3 * t_j / batch:8.2f} ms/ex   "
          f"pyroomacoustics {1e3 * t_p / batch:8.2f} ms/ex   ratio {t_p / t_j:6.1f}x")
    print(f"  SEVD-MUSIC (T_r=16, every 8)  jaxssl {1e3 * t_w / batch:8.2f} ms/ex "
          f"({(T - 16) // 8 + 1} windows)")
    print(f"  GSVD-MUSIC (one covariance)   jaxssl {1e3 * t_g / batch:8.2f} ms/ex   "
          f"scipy loop      {1e3 * t_s / batch:8.2f} ms/ex   ratio {t_s / t_g:6.1f}x")


def _clip(rng, clips, n):
    c = clips[int(rng.integers(len(clips)))]
    o = int(rng.integers(max(1, len(c) - n)))
    x = np.zeros(n)
    m = min(n, len(c) - o)
    x[:m] = c[o:o + m]
    return x / max(np.std(x), 1e-9)


def accuracy(trials: int, rt60s, counts):
    clips = []
    for f in sorted((ROOT / "scenes" / "speech").glob("*.wav")):
        fs, x = scipy.io.wavfile.read(f)
        if fs == FS:
            clips.append(x.astype(np.float64))
    grid = np.deg2rad(np.arange(0, 360, 2.0))
    bins = music.band_bins(FS, NFFT, 300.0, 2800.0)
    size = [7.0, 6.0, 3.0]
    c = np.array([3.5, 3.0, 1.2])
    mic = pra.circular_2D_array(c[:2], 16, 0.0, 0.09)
    mic3 = np.c_[(mic - c[:2, None]).T, np.zeros(16)]
    a = music.steering_table(mic3, grid, bins, fs=FS, nfft=NFFT)
    lead, n = 8000, 24000
    print(f"accuracy: share of talkers within 10 deg ({trials} rooms per cell; 16-mic UCA; "
          f"TV-like noise at 2.5 m, 6 dB below each talker)")
    print(f"  {'talkers':>7} {'RT60':>5} {'pra MUSIC':>10} {'SEVD':>6} {'GSVD':>6} "
          f"{'pra missed':>10} {'SEVD recov':>10} {'GSVD recov':>10}")
    for rt60 in rt60s:
        for n_src in counts:
            hit = np.zeros((3, trials, n_src), bool)
            for t in range(trials):
                rng = np.random.default_rng([int(rt60 * 100), n_src, t])
                while True:
                    az = rng.uniform(0, 2 * np.pi, n_src + 1)  # the last one is the TV
                    d = np.abs(np.angle(np.exp(1j * (az[:, None] - az[None]))))
                    if (d + 9 * np.eye(n_src + 1)).min() >= np.deg2rad(30):
                        break
                e, order = pra.inverse_sabine(rt60, size)
                room = pra.ShoeBox(size, fs=FS, materials=pra.Material(e),
                                   max_order=min(order, 10))
                room.add_microphone_array(np.vstack([mic, np.full(16, c[2])]))
                for k in range(n_src):
                    s = np.r_[np.zeros(lead), _clip(rng, clips, n)]
                    room.add_source(c + 2.0 * np.array([np.cos(az[k]), np.sin(az[k]), 0]),
                                    signal=s)
                tv = np.fft.irfft(np.fft.rfft(rng.standard_normal(lead + n))
                                  / np.sqrt(np.maximum(np.fft.rfftfreq(lead + n), 1e-4)))
                room.add_source(c + 2.5 * np.array([np.cos(az[-1]), np.sin(az[-1]), 0]),
                                signal=0.5 * tv / np.std(tv))
                room.simulate()
                y = room.mic_array.signals[:, : lead + n].astype(np.float32)
                X = np.asarray(stft(y, nperseg=NFFT, noverlap=NFFT // 2))
                nl = lead // (NFFT // 2)
                talk = jnp.asarray(X[:, bins, nl + 1:])
                Kn = music.noise_covariance(jnp.asarray(X[:, bins, 1:nl - 1]))
                est = []
                pd = pra.doa.algorithms["MUSIC"](mic3[:, :2].T, FS, NFFT, c=343.0,
                                                 num_src=n_src, azimuth=grid)
                pd.locate_sources(X[:, :, nl + 1:].astype(np.complex128), freq_bins=bins)
                est.append(np.asarray(pd.azimuth_recon))
                for sp in (music.sevd_music(talk, a, num_src=min(n_src + 1, 15), t_r=16,
                                            hop=8).mean(0),
                           music.gsvd_music(talk, Kn, a, num_src=min(n_src + 1, 15), t_r=16,
                                            hop=8).mean(0)):
                    s = music.active_sources(sp, jnp.asarray(grid), max_src=n_src + 1,
                                             threshold=1.2, min_separation=np.deg2rad(15))
                    est.append(np.asarray(s.azimuth)[np.asarray(s.active)])
                for m, e_ in enumerate(est):
                    err = np.rad2deg(np.abs(np.angle(np.exp(1j * (az[:n_src, None]
                                                                  - e_[None])))))
                    hit[m, t] = err.min(axis=1) <= 10.0
            miss = ~hit[0]
            rec = [f"{(hit[m] & miss).sum()}/{miss.sum()}" for m in (1, 2)]
            print(f"  {n_src:>7} {rt60:>5.1f} {hit[0].mean():>10.2f} {hit[1].mean():>6.2f} "
                  f"{hit[2].mean():>6.2f} {int(miss.sum()):>10} {rec[0]:>10} {rec[1]:>10}")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=10)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--rt60", type=float, nargs="+", default=[0.3, 0.6, 0.9])
    p.add_argument("--talkers", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--quick", action="store_true", help="2 trials, batch 4")
    p.add_argument("--speed-only", action="store_true", help="skip the accuracy table")
    args = p.parse_args()
    if args.quick:
        args.trials, args.batch = 2, 4
    speed(args.batch, reps=3 if args.quick else 5)
    if not args.speed_only:
        accuracy(args.trials, args.rt60, args.talkers)


if __name__ == "__main__":
    main()
