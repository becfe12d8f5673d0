"""Experiments beyond the thesis pipeline, each run from one spec by ``jaxssl run SPEC``.

A spec whose top level has ``experiment = "NAME"`` is handed to the module
``jaxssl.experiments.NAME``, which defines ``main(spec_path, argv) -> int``:
it parses its own options from ``argv`` (the arguments after the spec that the
common ``run`` options did not take, e.g. ``--episodes N``), validates the spec
with errors that name the file and key, runs, and writes its results
(``summary.json``, CSV files, figures) to the spec's or ``--out``'s folder.

Registered experiments: :data:`EXPERIMENTS` (name -> one-line description).
"""

from __future__ import annotations

import importlib
import tomllib
from pathlib import Path

__all__ = ["EXPERIMENTS", "experiment_of", "run_experiment_spec"]

#: name -> description; the module ``jaxssl.experiments.<name>`` implements it.
EXPERIMENTS: dict[str, str] = {
    "cocktail_party": "find and approach one talker among several (AV-SSLT, Shi et al. 2023)",
    "speaker_id": "active-speaker identification on real voices (MFCC/GFCC, GMM/SVM/DNN/TDNN)",
    "audio_slam": "speaker following with GCC-PHAT bearings and bearing-only SLAM",
    "sound_pretext": "visual quadrotor localization with its own noise as self-supervision",
}


def experiment_of(spec_path) -> str | None:
    """The ``experiment`` key of a spec TOML, or None for a thesis-pipeline spec.

    Raises:
      ValueError: the file is not TOML, or names an unknown experiment.
    """
    path = Path(spec_path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: invalid TOML ({e})") from None
    name = doc.get("experiment")
    if name is None:
        return None
    if not isinstance(name, str) or name not in EXPERIMENTS:
        raise ValueError(f"{path}: experiment: expected one of {sorted(EXPERIMENTS)}, "
                         f"got {name!r}")
    return name


def run_experiment_spec(name: str, spec_path, argv) -> int:
    """Run experiment ``name`` on ``spec_path`` with its own options ``argv``."""
    mod = importlib.import_module(f"jaxssl.experiments.{name}")
    return int(mod.main(Path(spec_path), list(argv)) or 0)
