"""Thesis Fig. 4.4-like keyframes: the plan with the robot's visit paths for chosen samples.

Reads a run folder written by `jaxssl run` / `jaxssl replicate` (visits.csv, summary.json, and the scene it names) and draws
the floor plan (jaxssl.scene.plot_scene) with the shortest paths of the first / second / third visit in red / blue / green for the keyframe steps of one ordering. Hit-rate definition: none (each panel says whether the user was found and after how many visits).

Usage: python paper_figures/fig_4_4_keyframes.py RUN_DIR [--out FILE] [--dpi N]   (default RUN_DIR/figures/fig_4_4_keyframes.png)
"""

import argparse
from pathlib import Path

from jaxssl.eval import plots


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--out", default=None, help="figure file; its suffix (.png, .pdf, .svg) "
                   "sets the format")
    p.add_argument("--dpi", type=float, default=plots.DEFAULT_DPI)
    a = p.parse_args(argv)
    out = Path(a.out) if a.out else Path(a.run_dir) / "figures" / "fig_4_4_keyframes.png"
    run = plots.load_run(a.run_dir)
    plots.fig_keyframes(run, out, dpi=a.dpi)
    print(out)


if __name__ == "__main__":
    main()
