"""Thesis Fig. 4.7: first-hit rate vs number of samples for 2/4/8/16 mics, 95 % bands.

Reads a run folder written by `jaxssl run` / `jaxssl replicate` (steps.csv, summary.json) and draws
the first-hit rate of the 'mics' arms with 95 % percentile-bootstrap bands over orderings. Hit-rate definition: cumulative (the original CIESSL-py Evaluator: fraction of samples 1..t found at the first visit, averaged over orderings).

Usage: python paper_figures/fig_4_7_mics.py RUN_DIR [--out FILE] [--dpi N]   (default RUN_DIR/figures/fig_4_7_mics.png)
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
    out = Path(a.out) if a.out else Path(a.run_dir) / "figures" / "fig_4_7_mics.png"
    run = plots.load_run(a.run_dir)
    plots.fig_mics(run, out, dpi=a.dpi)
    print(out)


if __name__ == "__main__":
    main()
