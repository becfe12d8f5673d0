"""End to end: a CMU ARCTIC clip in a pyroomacoustics ShoeBox, the thesis 16-mic UCA
(r = 9 cm) at 16 kHz; MUSIC / SRP azimuths and a pair's angle within 5° of the truth."""

import math
from pathlib import Path

import numpy as np
import pyroomacoustics as pra
import pytest

from jaxssl import doa
from jaxssl.cli import main
from jaxssl.doa.demo import simulate
from jaxssl.signal import stft

SPEECH = Path(__file__).resolve().parents[1] / "data" / "speech"

FS, NFFT = 16000, 512
GRID = np.linspace(0.0, 2 * np.pi, 360, endpoint=False)
BINS = np.arange(16, 128)  # 500-4000 Hz


def _err_deg(a, b):
    return abs(math.degrees(math.remainder(a - b, 2 * math.pi)))


@pytest.fixture(scope="module", params=[35.0, 250.0])
def room(request):
    sim = simulate(request.param, seed=1, clip=SPEECH / "cmu_arctic_us_aew_a0001.wav",
                   duration=1.5)
    X = stft(sim.signals.astype(np.float32), nperseg=NFFT, noverlap=NFFT // 2, nfft=NFFT)
    return sim, np.asarray(X)


def test_simulation_geometry(room):
    sim, X = room
    assert sim.signals.shape == (16, 24000) and sim.fs == FS
    np.testing.assert_allclose(np.linalg.norm(sim.mic_xyz - sim.mic_xyz.mean(0), axis=1), 0.09)
    d = sim.source_xyz - sim.mic_xyz.mean(0)
    assert math.atan2(d[1], d[0]) == pytest.approx(math.remainder(sim.azimuth, 2 * math.pi))
    assert X.shape[:2] == (16, NFFT // 2 + 1)


@pytest.mark.parametrize("name", ["music", "norm_music", "srp_phat"])
def test_azimuth_within_5_degrees(room, name):
    sim, X = room
    mic = sim.mic_xyz - sim.mic_xyz.mean(0)
    P = getattr(doa, name)(X, mic, fs=FS, nfft=NFFT, azimuths=GRID, freq_bins=BINS)
    est = float(doa.find_peaks(P, GRID, num_src=1).azimuth[0])
    assert _err_deg(est, sim.azimuth) < 5.0


def test_matches_pyroomacoustics_on_speech(room):
    sim, X = room
    mic = sim.mic_xyz - sim.mic_xyz.mean(0)
    for name, f in (("MUSIC", doa.music), ("SRP", doa.srp_phat)):
        d = pra.doa.algorithms[name](mic[:, :2].T, FS, NFFT, c=343.0)
        d.locate_sources(X.astype(np.complex128), freq_bins=BINS)
        est = float(doa.find_peaks(f(X, mic, fs=FS, nfft=NFFT, azimuths=GRID, freq_bins=BINS),
                                   GRID, num_src=1).azimuth[0])
        assert _err_deg(est, float(d.azimuth_recon[0])) <= 1.0


def test_pair_azimuth_within_5_degrees(room):
    sim, _ = room
    i, j = 0, 8  # opposite mics, 18 cm apart
    d = float(np.linalg.norm(sim.mic_xyz[j] - sim.mic_xyz[i]))
    max_lag = math.ceil(d / 343.0 * FS) + 2  # as in the demo (shared jit cache)
    tau = doa.tdoa(sim.signals[i], sim.signals[j], fs=FS, max_lag=max_lag, interp=16)
    est = float(doa.pair_azimuth(tau, d))
    e = (sim.mic_xyz[j] - sim.mic_xyz[i]) / d
    truth = math.asin(math.cos(sim.azimuth) * e[0] + math.sin(sim.azimuth) * e[1])
    assert abs(math.degrees(est - truth)) < 5.0


def test_doa_demo_cli_prints_estimates(capsys):
    # same duration as the fixture: the jitted kernels are reused from the cache
    assert main(["doa-demo", "--azimuth", "120", "--seed", "2", "--duration", "1.5"]) == 0
    out = capsys.readouterr().out
    assert "azimuth 120.0 deg" in out
    rows = {ln.split()[0]: ln for ln in out.splitlines() if ln.endswith("°")}
    for name in ("MUSIC", "NormMUSIC", "SRP-PHAT"):
        est, truth, err = (float(t.rstrip("°")) for t in rows[name].split()[1:4])
        assert truth == 120.0 and err < 5.0 and abs(est - 120.0) < 5.0


def test_doa_demo_cli_bad_input(capsys):
    assert main(["doa-demo", "--wav", "/nonexistent.wav"]) == 2
    assert "nonexistent.wav" in capsys.readouterr().err
