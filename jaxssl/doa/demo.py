"""``jaxssl doa-demo``: localize a simulated speaker with MUSIC, NormMUSIC and SRP-PHAT.

A CMU ARCTIC utterance is played at a known azimuth in a pyroomacoustics
ShoeBox room and recorded by the thesis array (16-mic UCA, radius 9 cm) at
16 kHz with a little sensor noise; the jaxssl kernels estimate the azimuth
and the command prints each estimate next to the truth. Runs offline in a
few seconds.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["register", "simulate", "localize", "Simulation", "default_clip", "read_clip",
           "MIN_CLIP_S"]

_REPO = Path(__file__).resolve().parents[2]
_CLIP_NAME = "cmu_arctic_us_aew_a0001.wav"


def default_clip() -> Path:
    """The repository's ARCTIC test clip (tests/data/speech, or scenes/speech), found
    next to the package (editable install) or under the current directory."""
    for root in (_REPO, Path.cwd()):
        for folder in (root / "tests" / "data" / "speech", root / "scenes" / "speech"):
            p = folder / _CLIP_NAME
            if p.is_file():
                return p
    raise FileNotFoundError(
        f"{_CLIP_NAME}: not found under {_REPO}/tests/data/speech or scenes/speech; "
        "pass --wav PATH (a mono 16 kHz wav)")


class Simulation(NamedTuple):
    """A simulated recording: ``signals [n_mics, n_samples]`` float64, ``fs`` Hz,
    ``mic_xyz [n_mics, 3]`` (room frame, m), ``source_xyz [3]``, ``azimuth``
    (radians, the source direction seen from the array centre), ``room_dim``,
    ``rt60`` (s)."""

    signals: np.ndarray
    fs: int
    mic_xyz: np.ndarray
    source_xyz: np.ndarray
    azimuth: float
    room_dim: tuple
    rt60: float


#: The shortest clip (seconds, after resampling) :func:`simulate` accepts: a few STFT
#: frames of :func:`localize` (512 samples, hop 256, at 16 kHz).
MIN_CLIP_S = 0.1


def read_clip(path, fs: int = 16000) -> np.ndarray:
    """A mono WAV file as float64 in [-1, 1] at ``fs``; raises ``FileNotFoundError`` /
    ``ValueError`` naming the file and what was expected (not a WAV, not mono, empty,
    silent, non-finite, shorter than :data:`MIN_CLIP_S`)."""
    import struct

    import scipy.io.wavfile
    import scipy.signal

    path = Path(path)
    want = "expected a mono (1-channel) PCM or float WAV file"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file; {want}")
    if not path.is_file():
        raise ValueError(f"{path}: not a file; {want}")
    try:
        rate, x = scipy.io.wavfile.read(path)
    except (ValueError, EOFError, struct.error, OSError) as e:
        raise ValueError(f"{path}: not a readable WAV file ({type(e).__name__}: {e}); "
                         f"{want}") from None
    x = np.asarray(x)
    if x.ndim == 2 and x.shape[1] != 1:
        raise ValueError(f"{path}: has {x.shape[1]} channels; {want} (mix it down to one "
                         f"channel first)")
    x = x.reshape(-1)
    if int(rate) <= 0:
        raise ValueError(f"{path}: sample rate {rate} Hz in its header; expected > 0")
    if x.size == 0:
        raise ValueError(f"{path}: has no audio frames; {want} with speech in it")
    if x.dtype.kind == "f" and not np.all(np.isfinite(x)):
        raise ValueError(f"{path}: {int(np.sum(~np.isfinite(x)))} non-finite sample(s) (NaN "
                         f"or inf); expected finite audio")
    if x.dtype.kind == "i":
        x = x.astype(np.float64) / float(np.iinfo(x.dtype).max)
    elif x.dtype.kind == "u":  # 8-bit WAV: unsigned, centred on 128
        x = (x.astype(np.float64) - 128.0) / 128.0
    x = x.astype(np.float64)
    if not np.any(x):
        raise ValueError(f"{path}: is silent (every sample is zero); expected a speech clip")
    if len(x) / rate < MIN_CLIP_S:
        raise ValueError(f"{path}: is {len(x) / rate:.3f} s long; expected at least "
                         f"{MIN_CLIP_S} s of audio")
    if rate != fs:
        g = math.gcd(int(rate), int(fs))
        x = scipy.signal.resample_poly(x, fs // g, rate // g)
    return x


def simulate(azimuth_deg, *, seed=0, clip=None, fs=16000, distance=2.0, rt60=0.3,
             room_dim=(6.0, 5.0, 3.0), snr_db=25.0, duration=2.0, max_order=12,
             n_mics=16, radius=0.09) -> Simulation:
    """Simulate one utterance at ``azimuth_deg`` recorded by a UCA in a ShoeBox room.

    The array (``n_mics`` mics, ``radius`` m, 1.2 m high) sits near the room
    centre, shifted by up to 0.3 m (``seed``); the source is ``distance`` m away
    at the same height. Walls get the uniform absorption that gives ``rt60``
    by Sabine's formula (image sources up to ``max_order``); white sensor noise
    at ``snr_db``; the first ``duration`` seconds of the clip are used (all of it if
    shorter). ``clip``: a mono WAV file (default :func:`default_clip`); a file that is
    missing, not a WAV, not mono, empty, silent, non-finite or shorter than
    :data:`MIN_CLIP_S` raises ``FileNotFoundError`` / ``ValueError`` naming it.

    References: pyroomacoustics ``ShoeBox`` / ``inverse_sabine`` (Scheibler et
    al., ICASSP 2018); Allen & Berkley, JASA 1979.
    """
    import pyroomacoustics as pra

    from jaxssl.arrays import uca

    rng = np.random.default_rng(seed)
    x = read_clip(default_clip() if clip is None else clip, fs)[: int(duration * fs)]
    room_dim = tuple(float(d) for d in room_dim)
    center = np.array([room_dim[0] / 2, room_dim[1] / 2, 1.2])
    center[:2] += rng.uniform(-0.3, 0.3, size=2)
    az = math.radians(azimuth_deg)
    src = center + distance * np.array([math.cos(az), math.sin(az), 0.0])
    if not all(0.2 <= s <= d - 0.2 for s, d in zip(src[:2], room_dim[:2], strict=True)):
        raise ValueError(f"distance: a source {distance} m away at {azimuth_deg}° leaves the "
                         f"{room_dim[0]} x {room_dim[1]} m room")
    e_abs, order = pra.inverse_sabine(rt60, list(room_dim))
    room = pra.ShoeBox(list(room_dim), fs=fs, materials=pra.Material(e_abs),
                       max_order=min(order, max_order), air_absorption=False)
    mic_xyz = uca(n_mics, radius, center=center)
    room.add_microphone_array(mic_xyz.T)
    room.add_source(src, signal=x)
    room.simulate()
    y = np.asarray(room.mic_array.signals, np.float64)[:, : len(x)]
    noise = rng.standard_normal(y.shape)
    y = y + noise * np.sqrt(np.mean(y**2) / 10 ** (snr_db / 10))
    return Simulation(y, fs, mic_xyz, src, az, room_dim, rt60)


def localize(sim: Simulation, *, nfft=512, fmin=500.0, fmax=4000.0, n_grid=360):
    """Azimuth estimates (degrees) of MUSIC, NormMUSIC and SRP-PHAT, plus the
    broadside angle of the widest pair (mics 0 and n/2) from GCC-PHAT TDOA.

    Returns ``dict name -> (estimate_deg, truth_deg)``.
    """
    from jaxssl import doa
    from jaxssl.signal import stft

    grid = np.linspace(0.0, 2 * np.pi, n_grid, endpoint=False)
    X = stft(sim.signals.astype(np.float32), nperseg=nfft, noverlap=nfft // 2, nfft=nfft)
    k0, k1 = int(round(fmin * nfft / sim.fs)), int(round(fmax * nfft / sim.fs))
    bins = np.arange(k0, k1)
    # steer relative to the array centre so the estimate is the direction seen from it
    mic = sim.mic_xyz - sim.mic_xyz.mean(axis=0)
    truth = math.degrees(sim.azimuth) % 360.0
    out = {}
    for name, f in (("MUSIC", doa.music), ("NormMUSIC", doa.norm_music),
                    ("SRP-PHAT", doa.srp_phat)):
        P = f(X, mic, fs=sim.fs, nfft=nfft, azimuths=grid, freq_bins=bins)
        est = float(doa.find_peaks(P, grid, num_src=1).azimuth[0])
        out[name] = (math.degrees(est) % 360.0, truth)
    i, j = 0, sim.mic_xyz.shape[0] // 2
    d = float(np.linalg.norm(sim.mic_xyz[j] - sim.mic_xyz[i]))
    max_lag = int(math.ceil(d / 343.0 * sim.fs)) + 2
    tau = doa.tdoa(sim.signals[i].astype(np.float32), sim.signals[j].astype(np.float32),
                   fs=sim.fs, max_lag=max_lag, interp=16)
    e = (sim.mic_xyz[j] - sim.mic_xyz[i]) / d
    u = np.array([math.cos(sim.azimuth), math.sin(sim.azimuth), 0.0])
    out[f"GCC-PHAT pair ({i},{j})"] = (math.degrees(float(doa.pair_azimuth(tau, d))),
                                        math.degrees(math.asin(float(u @ e))))
    return out


def _run(args) -> int:
    t0 = time.perf_counter()
    for name in ("distance", "rt60", "duration"):
        if not getattr(args, name) > 0:
            raise ValueError(f"--{name}: must be > 0, got {getattr(args, name)}")
    if args.duration < MIN_CLIP_S:
        raise ValueError(f"--duration: expected at least {MIN_CLIP_S} s, got {args.duration}")
    if not -180.0 <= args.azimuth <= 360.0:
        raise ValueError(f"--azimuth: expected degrees in [-180, 360], got {args.azimuth}")
    sim = simulate(args.azimuth, seed=args.seed, clip=args.wav, distance=args.distance,
                   rt60=args.rt60, snr_db=args.snr, duration=args.duration)
    res = localize(sim)
    clip = Path(args.wav) if args.wav else default_clip()
    print(f"room {sim.room_dim[0]:g} x {sim.room_dim[1]:g} x {sim.room_dim[2]:g} m, "
          f"RT60 {sim.rt60:g} s, {sim.mic_xyz.shape[0]}-mic UCA r = 9 cm, fs {sim.fs} Hz, "
          f"SNR {args.snr:g} dB, seed {args.seed}")
    print(f"source: {clip.name} at {args.distance:g} m, azimuth {args.azimuth % 360:.1f} deg")
    print(f"{'method':<22}{'estimate':>10}{'truth':>10}{'error':>9}")
    for name, (est, truth) in res.items():
        err = abs((est - truth + 180.0) % 360.0 - 180.0)
        print(f"{name:<22}{est:>9.1f}°{truth:>9.1f}°{err:>8.1f}°")
    print("(the pair angle is from the pair's broadside, in [-90, 90] deg)")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


def register(subparsers) -> None:
    """Add the ``doa-demo`` subcommand (see ``jaxssl.cli``)."""
    p = subparsers.add_parser(
        "doa-demo",
        help="localize a simulated speaker with MUSIC, NormMUSIC and SRP-PHAT",
        description=" ".join(__doc__.split("\n\n")[1].split()),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--azimuth", type=float, default=60.0,
                   help="true source azimuth in degrees (CCW from +x), in [-180, 360]")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed (array position jitter, sensor noise)")
    p.add_argument("--distance", type=float, default=2.0, help="source distance, metres")
    p.add_argument("--rt60", type=float, default=0.3, help="reverberation time, seconds")
    p.add_argument("--snr", type=float, default=25.0, help="sensor SNR, dB")
    p.add_argument("--duration", type=float, default=2.0,
                   help="seconds of the clip played (from its start)")
    p.add_argument("--wav", default=None,
                   help=f"mono WAV speech clip (at least {MIN_CLIP_S} s), resampled to 16 kHz "
                   "(None: the repository's CMU ARCTIC test clip)")
    p.set_defaults(func=_run)
