"""A speaker corpus on disk: one folder per speaker of mono 16-bit wav files.

The layout is the Free Spoken Digit Dataset's, regrouped
(``<root>/<speaker>/<digit>_<speaker>_<index>.wav``); any folder of speaker
sub-folders holding mono 16-bit PCM wavs of one sample rate works. Utterances
are split into folds by utterance (each file is in exactly one fold), with
every speaker spread evenly over the folds.

References: Z. Jackson et al., Free Spoken Digit Dataset (FSDD), v1.0.10,
https://github.com/Jakobovski/free-spoken-digit-dataset (CC BY-SA 4.0).
"""

from __future__ import annotations

import re
import wave
from pathlib import Path
from typing import NamedTuple

import numpy as np

__all__ = ["Corpus", "read_wav", "load_corpus", "fold_ids", "upstream_test_mask"]

_INDEX = re.compile(r"_(\d+)$")


class Corpus(NamedTuple):
    """Utterances of several speakers, padded to one length.

    Attributes:
      audio: float32 ``[n_utt, max_len]``, in [-1, 1), zero after each end.
      lengths: int ``[n_utt]`` samples per utterance.
      speaker: int ``[n_utt]`` index into ``speakers``.
      index: int ``[n_utt]`` the trailing number of the file name (-1 if none).
      speakers: tuple of speaker names (folder names).
      files: tuple of paths, one per utterance.
      fs: sample rate in Hz.
    """

    audio: np.ndarray
    lengths: np.ndarray
    speaker: np.ndarray
    index: np.ndarray
    speakers: tuple
    files: tuple
    fs: int


def read_wav(path) -> tuple[np.ndarray, int]:
    """Read a mono 16-bit PCM wav as float ``[T]`` in [-1, 1) and its sample rate.

    Raises:
      ValueError: naming the file, when it is not a readable mono 16-bit PCM wav
        or holds no samples.
    """
    path = Path(path)
    try:
        with wave.open(str(path), "rb") as w:
            channels, width, fs, n = (w.getnchannels(), w.getsampwidth(),
                                      w.getframerate(), w.getnframes())
            raw = w.readframes(n)
    except (wave.Error, EOFError) as e:
        raise ValueError(f"{path}: not a readable PCM wav file ({e})") from None
    if channels != 1 or width != 2:
        raise ValueError(f"{path}: expected a mono 16-bit wav, got {channels} channel(s) of "
                         f"{8 * width}-bit samples")
    x = np.frombuffer(raw, dtype="<i2").astype(np.float32) / 32768.0
    if x.size == 0:
        raise ValueError(f"{path}: the wav holds no samples")
    return x, int(fs)


def load_corpus(root, speakers=None, *, max_per_speaker: int | None = None,
                max_seconds: float | None = None) -> Corpus:
    """Read every speaker folder (or the named ones) of ``root``.

    Args:
      root: folder with one sub-folder of wavs per speaker.
      speakers: speaker folder names to read, in this order (None: every
        sub-folder, sorted).
      max_per_speaker: keep the first N files of each speaker in sorted order
        of (index, name) (None: all); the upstream test files (index 0-4) come
        first.
      max_seconds: crop utterances to this duration (None: no crop).

    Raises:
      FileNotFoundError: ``root`` or a named speaker folder does not exist.
      ValueError: a folder holds no wav, a wav is not mono 16-bit, or the
        sample rates differ.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: speaker folder root not found")
    if speakers is None:
        speakers = sorted(p.name for p in root.iterdir() if p.is_dir())
        if not speakers:
            raise ValueError(f"{root}: no speaker sub-folders")
    speakers = tuple(str(s) for s in speakers)
    if len(set(speakers)) != len(speakers):
        raise ValueError(f"speakers: names repeat: {list(speakers)}")
    clips, lab, idx, files, rates = [], [], [], [], set()
    for k, name in enumerate(speakers):
        folder = root / name
        if not folder.is_dir():
            known = sorted(p.name for p in root.iterdir() if p.is_dir())
            raise FileNotFoundError(f"{folder}: unknown speaker {name!r} (folders in {root}: "
                                    f"{known})")
        paths = sorted(folder.glob("*.wav"), key=lambda p: (_file_index(p), p.name))
        if not paths:
            raise ValueError(f"{folder}: no .wav files for speaker {name!r}")
        if max_per_speaker is not None:
            paths = paths[:max_per_speaker]
        for p in paths:
            x, fs = read_wav(p)
            rates.add(fs)
            if len(rates) > 1:
                raise ValueError(f"{p}: sample rate {fs} Hz differs from the other files' "
                                 f"{sorted(rates - {fs})} Hz")
            if max_seconds is not None:
                x = x[: int(round(max_seconds * fs))]
            clips.append(x)
            lab.append(k)
            idx.append(_file_index(p))
            files.append(str(p))
    lengths = np.array([len(c) for c in clips], dtype=np.int64)
    audio = np.zeros((len(clips), int(lengths.max())), dtype=np.float32)
    for i, c in enumerate(clips):
        audio[i, : len(c)] = c
    return Corpus(audio, lengths, np.asarray(lab, np.int64), np.asarray(idx, np.int64),
                  speakers, tuple(files), int(rates.pop()))


def _file_index(path: Path) -> int:
    m = _INDEX.search(path.stem)
    return int(m.group(1)) if m else -1


def fold_ids(seed: int, speaker, n_folds: int) -> np.ndarray:
    """Fold of each utterance: a seeded shuffle within each speaker, dealt round-robin.

    Every utterance lands in exactly one fold and each speaker's utterances are
    spread over the folds as evenly as possible (stratified k-fold).

    Args:
      seed: shuffle seed.
      speaker: int ``[n_utt]`` speaker labels.
      n_folds: number of folds (>= 2, <= utterances of the smallest speaker).

    Returns:
      int ``[n_utt]`` in ``[0, n_folds)``.

    Raises:
      ValueError: naming ``folds`` when a speaker has fewer utterances than folds.
    """
    speaker = np.asarray(speaker)
    counts = np.bincount(speaker)
    if n_folds < 2:
        raise ValueError(f"folds: expected >= 2, got {n_folds}")
    if counts.min() < n_folds:
        raise ValueError(f"folds: {n_folds} folds but speaker {int(counts.argmin())} has only "
                         f"{int(counts.min())} utterances (folds must be <= utterances per "
                         f"speaker)")
    rng = np.random.default_rng(seed)
    out = np.empty(speaker.shape, np.int64)
    for s in range(counts.size):
        members = np.flatnonzero(speaker == s)
        out[rng.permutation(members)] = np.arange(members.size) % n_folds
    return out


def upstream_test_mask(index) -> np.ndarray:
    """FSDD's official split: file indices 0-4 are test, 5-49 train. ``bool [n_utt]``."""
    index = np.asarray(index)
    return (index >= 0) & (index <= 4)
