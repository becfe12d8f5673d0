"""The fidelity metrics of evals/bench_acoustics.py (the T30 / DRR criteria) on known answers."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

_PATH = Path(__file__).resolve().parents[2] / "evals" / "bench_acoustics.py"
_spec = importlib.util.spec_from_file_location("bench_acoustics", _PATH)
ba = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ba)

FS = 16000


def _decay(rt, n=6400, seed=0):
    """White noise whose energy falls 60 dB in ``rt`` seconds (``[n]``, 0.4 s at 16 kHz)."""
    t = np.arange(n) / FS
    return np.random.default_rng(seed).standard_normal(n) * 10.0 ** (-3.0 * t / rt)


@pytest.mark.parametrize("rt", [0.2, 0.35])
def test_t30_of_exponential_decay_is_its_rt_per_band(rt):
    """Schroeder T30 (-5 .. -35 dB) and T20 (-5 .. -25 dB) of a known exponential decay (white
    noise, 0.4 s), median over 20 draws: broadband within 2 %, and T30 within 3 % in each
    octave band 500 Hz - 4 kHz after the bench's band filter. One draw scatters by ~2 %
    broadband and 5-6 % s.d. at 500 Hz: the per-RIR floor of the fidelity rows."""
    draws = [_decay(rt, seed=s) for s in range(20)]
    for fit in ((-5.0, -35.0), (-5.0, -25.0)):
        assert abs(np.median([ba.t30_np(h, FS, fit) for h in draws]) - rt) / rt < 0.02, fit
    per_band = np.array([[ba.t30_np(b, FS) for b in ba._bands(h, FS)[list(ba.BANDS)]]
                         for h in draws])
    np.testing.assert_allclose(np.median(per_band, axis=0), rt, rtol=0.03)


def test_t30_of_a_decay_longer_than_the_rir_is_biased_low():
    """The known limit of the estimator: the Schroeder integral of a 0.4 s RIR is truncated, so
    a 1 s decay reads 20-25 % short (0.7 s: ~7 %); the EDC of a finite RIR always ends at
    -inf dB, so the -35 dB guard does not flag it."""
    t = ba.t30_np(_decay(1.0), FS)
    assert 0.72 < t < 0.82
    assert abs(ba.t30_np(_decay(0.7), FS) - 0.7) / 0.7 < 0.1


def test_drr_of_a_known_direct_and_tail():
    """Direct pulse at the geometric delay (+ the 40-sample filter delay) against a tail after
    the +-2.5 ms window: DRR = 10 log10(a^2 / tail energy) exactly."""
    dist = 2.3
    n0 = int(round(dist / 343.0 * FS)) + 40
    w = int(0.0025 * FS)
    h = np.zeros(6400)
    h[n0 + 3] = 0.7  # within the window
    tail = _decay(0.3, 6400 - (n0 + w), seed=1) * 0.05
    h[n0 + w:] = tail
    want = 10 * np.log10(0.7**2 / np.sum(tail**2))
    assert abs(ba.drr_db(h, dist, FS) - want) < 1e-9


def test_compare_rir_of_a_rir_with_itself_has_no_error():
    h = _decay(0.3)
    h[200] = 1.0
    m = ba.compare_rir(h, h, 1.0, FS, True)
    np.testing.assert_array_equal(m["t30_ref"], m["t30_est"])
    assert m["drr_ref"] == m["drr_est"] and m["level_db"] == 0 and m["late_db"] == 0
    assert np.isnan(ba.compare_rir(h, h, 1.0, FS, False)["drr_est"])


def test_pra_sets_parse_and_reject_bad_items():
    assert ba.parse_pra_sets("2000:1, 20000") == [(2000, 1), (20000, 0)]
    assert ba.parse_pra_sets("") == []
    with pytest.raises(ValueError, match="--pra-extra"):
        ba.parse_pra_sets("many")
    with pytest.raises(ValueError, match="--pra-extra"):
        ba.parse_pra_sets("0:1")
