"""Table: first/second hit rates at 20 and 120 samples beside the thesis's 67/84 and 90/96 (markdown).

Reads a run folder written by `jaxssl run` / `jaxssl replicate` (summary.json) and draws
a markdown table of every arm's first/second hit rate at 20 and at the last step. Hit-rate definition: both: cumulative (original CIESSL-py definition) and per-step, side by side.

Usage: python paper_figures/table_hit_rates.py RUN_DIR [--out FILE]   (default RUN_DIR/figures/table.md)
"""

import argparse
from pathlib import Path

from jaxssl.eval import plots


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    out = Path(a.out) if a.out else Path(a.run_dir) / "figures" / "table.md"
    run = plots.load_run(a.run_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(plots.hit_table(run))
    print(out)


if __name__ == "__main__":
    main()
