"""Figs. 4-6 of Nava et al. (IEEE RA-L 2022) from a ``jaxssl run evals/sound_pretext.toml`` folder.

Redraws ``fig6_summary.png`` (MAEs and R2 per arm with seed intervals),
``fig4_scatter.png`` (truth vs prediction of B, SaP, UB and a stretch of test
time) and, when the simulated frames are in the cache (the spec of the run is
re-read), ``fig5_frames.png`` (test frames with the SaP prediction).

Usage:
  .venv/bin/python paper_figures/fig_sound_pretext.py evals/results/sound_pretext/default
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from jaxssl.experiments.sound_pretext import figures  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="folder written by jaxssl run evals/sound_pretext.toml")
    p.add_argument("--out", default=None, help="output folder (default: RUN_DIR)")
    a = p.parse_args(argv)
    run = Path(a.run_dir)
    for f in ("summary.json", "predictions.npz"):
        if not (run / f).is_file():
            raise SystemExit(f"{run}: no {f} (not a sound_pretext run folder)")
    out = Path(a.out) if a.out else run
    out.mkdir(parents=True, exist_ok=True)
    summary = json.loads((run / "summary.json").read_text())
    npz = np.load(run / "predictions.npz")
    preds = {k[5:]: npz[k] for k in npz.files if k.startswith("pred_")}
    figures.fig6_summary(summary, out / "fig6_summary.png")
    figures.fig4_scatter(npz["truth"], preds, npz["time"], out / "fig4_scatter.png")
    spec = Path(summary["spec"])
    if spec.is_file() and "SaP" in preds:
        from jaxssl.experiments.sound_pretext.run import load_data
        from jaxssl.experiments.sound_pretext.spec import load_spec

        data = load_data(load_spec(spec, full=summary["full"]), progress=False)
        rows = npz["test_rows"]
        figures.fig5_frames(data.images[rows], npz["truth"], preds["SaP"][0],
                            out / "fig5_frames.png")
    print(f"figures in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
