"""Thesis Fig. 4.5: wrong visits per block of 10 samples over orderings (boxplot).

Reads a run folder written by `jaxssl run` / `jaxssl replicate` (wrong_visits_blocks.csv, summary.json) and draws
a boxplot over orderings of the wrong visits per block of 10 samples for the 'boxplot' arm (HARAM+AE 16 mics), with the random-guess line (R = 3: 10 per 10). Hit-rate definition: none (wrong visits = rooms visited that did not find the user).

Usage: python paper_figures/fig_4_5_wrong_visits.py RUN_DIR [--out FILE] [--dpi N]   (default RUN_DIR/figures/fig_4_5_wrong_visits.png)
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
    out = Path(a.out) if a.out else Path(a.run_dir) / "figures" / "fig_4_5_wrong_visits.png"
    run = plots.load_run(a.run_dir)
    plots.fig_wrong_visits(run, out, dpi=a.dpi)
    print(out)


if __name__ == "__main__":
    main()
