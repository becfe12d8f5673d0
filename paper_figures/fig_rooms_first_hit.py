"""Random homes: first-hit rate after 20/60/120 samples vs the number of rooms (2-6), 95 % bars.

Reads a multi-layout run folder written by `jaxssl run evals/random_homes.toml` (steps.csv,
summary.json) and draws, per arm, the per-step first-hit rate of the 20th / 60th / 120th streamed
sample pooled over the homes with that room count x orderings, with 95 % hierarchical
percentile-bootstrap bars (homes, then orderings) and the random guess 1/R.

Usage: python paper_figures/fig_rooms_first_hit.py RUN_DIR [--out FILE]
       (default RUN_DIR/figures/fig_rooms_first_hit.png)
"""

import argparse
from pathlib import Path

from jaxssl.eval import plots


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    out = Path(a.out) if a.out else Path(a.run_dir) / "figures" / "fig_rooms_first_hit.png"
    run = plots.load_run(a.run_dir)
    if run["summary"].get("kind") != "layouts":
        raise SystemExit(f"{a.run_dir}: not a multi-layout run (summary kind "
                         f"{run['summary'].get('kind')!r}); run a spec with 'layouts'")
    plots.fig_rooms(run, out)
    print(out)


if __name__ == "__main__":
    main()
