"""Benchmark: the stereo quadrotor-noise features of N frames, jaxssl vs pyroomacoustics + NumPy.

Both render the same rotor noise (one periodic source spectrum per frame) from
the same positions through a shoebox (image sources to order 3, walls
alpha 0.15/0.10/0.40) to the coincident XY cardioid pair on the camera and
compute the paper's 9 features of the 0.15 s window at 44.1 kHz:

* jaxssl: ``sound_pretext.audio.transfer`` (frequency-domain image sources),
  ``irfft``, ``band_features``; all frames in one ``jit(vmap)``.
* peer: per frame a ``pyroomacoustics.ShoeBox`` with two ``Cardioid`` mics,
  ``compute_rir``, ``np.convolve`` of two periods of the source, the window
  from the second period, ``np.fft`` band means (what a user would write).

Late reverberation and noise are off so the two are the same signal; the
features must agree to 0.02 (natural-log units). Prints both times and the
ratio. Run: ``flock /tmp/jaxssl-heavy.lock nice -n 5 python evals/bench_sound_pretext.py``.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl.experiments.sound_pretext import audio as au
from jaxssl.experiments.sound_pretext import camera as cm
from jaxssl.experiments.sound_pretext import features as ft

FS = 44100.0
N_FFT = 8192
N_WIN = 6615
SIZE = (9.0, 7.0, 3.0)
ALPHA = (0.15, 0.15, 0.15, 0.15, 0.10, 0.40)


def _frames(n, seed=0):
    rng = np.random.default_rng(seed)
    mic = np.stack([rng.uniform(2, 7, n), rng.uniform(2, 5, n), np.full(n, 0.35)], 1)
    yaw = rng.uniform(-np.pi, np.pi, n)
    pitch = rng.uniform(-0.2, 0.5, n)
    d = rng.uniform(0.5, 3.0, n)
    az = yaw + rng.uniform(-0.7, 0.7, n)
    el = pitch + rng.uniform(-0.4, 0.4, n)
    src = mic + d[:, None] * np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                                       np.sin(el)], 1)
    src = np.clip(src, 0.3, np.array(SIZE) - 0.3)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    rpm = rng.uniform(14000, 18000, (n, 4))
    x = np.asarray(jax.vmap(lambda k, r: au.rotor_spectrum(k, r, au.AudioParams(), 16000.0))(
        keys, jnp.asarray(rpm)))
    return mic, yaw, pitch, src, x


def _room():
    return au.RoomAcoustics(jnp.asarray(SIZE), jnp.sqrt(1 - jnp.asarray(ALPHA)))


@jax.jit
def _jax_features(mic, yaw, pitch, src, x):
    freqs = jnp.arange(N_FFT // 2 + 1) * FS / N_FFT
    room = _room()

    def one(m, y, p, s, xx):
        axes = au.capsule_axes(cm.Camera(m, y, p))
        h = au.transfer(s, m, axes, room, freqs, order=3)
        sig = jnp.fft.irfft(h * xx[None, :], n=N_FFT, axis=-1)[:, :N_WIN]
        return ft.band_features(sig, FS)

    return jax.vmap(one)(mic, yaw, pitch, src, x)


def _peer_features(mic, yaw, pitch, src, x):
    import pyroomacoustics as pra
    from pyroomacoustics.directivities import Cardioid, DirectionVector

    mats = {w: pra.Material(a) for w, a in zip(("west", "east", "south", "north", "floor",
                                                "ceiling"), ALPHA, strict=True)}
    out = np.zeros((len(mic), 9))
    freqs = np.arange(N_WIN // 2 + 1) * FS / N_WIN
    masks = [(freqs >= lo) & (freqs < hi) for lo, hi in ft.BANDS_HZ]
    for i in range(len(mic)):
        room = pra.ShoeBox(SIZE, fs=int(FS), materials=mats, max_order=3, air_absorption=False)
        room.add_source(src[i])
        axes = np.asarray(au.capsule_axes(cm.Camera(jnp.asarray(mic[i]), jnp.asarray(yaw[i]),
                                                    jnp.asarray(pitch[i]))))
        for ax in axes:
            room.add_microphone(mic[i], directivity=Cardioid(DirectionVector(
                np.degrees(np.arctan2(ax[1], ax[0])), np.degrees(np.arccos(ax[2])))))
        room.compute_rir()
        sig = np.fft.irfft(x[i], n=N_FFT)
        two = np.concatenate([sig, sig])
        vals = []
        for c in range(2):
            rir = np.asarray(room.rir[c][0]) / (4 * np.pi)  # pra's directional ISM uses 1/r
            y = np.convolve(two, rir)[N_FFT + 40:N_FFT + 40 + N_WIN]  # 40: pra's RIR delay
            mag = np.abs(np.fft.rfft(y))
            vals.append([np.log(mag[m].mean() + ft.EPS) for m in masks])
        lv, rv = np.array(vals[0]), np.array(vals[1])
        out[i] = np.concatenate([lv, rv, lv - rv])
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=64)
    p.add_argument("--repeat", type=int, default=3)
    a = p.parse_args(argv)
    host = _frames(a.frames)
    args = [jnp.asarray(v, jnp.float32) for v in host[:-1]] + [jnp.asarray(host[-1],
                                                                          jnp.complex64)]
    f_jax = np.asarray(_jax_features(*args))  # compile
    t = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        _jax_features(*args).block_until_ready()
        t.append(time.perf_counter() - t0)
    t_jax = min(t)
    t0 = time.perf_counter()
    f_peer = _peer_features(*host)
    t_peer = time.perf_counter() - t0
    err = np.abs(f_jax - f_peer).max()
    print(f"cores {os.cpu_count()}, load {os.getloadavg()[0]:.2f}, frames {a.frames}, order 3")
    print(f"max |feature difference| {err:.4f} (natural log)")
    print(f"jaxssl jit(vmap) transfer+features : {t_jax * 1e3:9.1f} ms "
          f"({t_jax / a.frames * 1e3:.2f} ms/frame)")
    print(f"pyroomacoustics RIR + np.convolve  : {t_peer * 1e3:9.1f} ms "
          f"({t_peer / a.frames * 1e3:.2f} ms/frame)")
    print(f"ratio peer / jaxssl                : {t_peer / t_jax:9.1f} x")
    if err > 0.02:
        raise SystemExit(f"outputs disagree: max feature difference {err:.4f} > 0.02")


if __name__ == "__main__":
    main()
