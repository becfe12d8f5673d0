"""Fixtures of the DOA tests: the NumPy references and the ARCTIC test clips."""

from pathlib import Path

import numpy as np
import pytest
import scipy.io.wavfile

ROOT = Path(__file__).resolve().parents[1]

SPEECH = ROOT / "data" / "speech"


@pytest.fixture(scope="session")
def speech_clip():
    """A CMU ARCTIC utterance (16 kHz) as float64 in [-1, 1]."""
    fs, x = scipy.io.wavfile.read(SPEECH / "cmu_arctic_us_aew_a0001.wav")
    assert fs == 16000
    return fs, x.astype(np.float64) / 32768.0
