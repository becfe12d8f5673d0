"""Random homes: first-hit rate after 20/60/120 samples vs the number of rooms (2-6), 95 % bars.

Reads a multi-layout run folder written by `jaxssl run evals/random_homes.toml` (steps.csv,
summary.json) and draws, per arm, the per-step first-hit rate of the 20th / 60th / 120th streamed
sample pooled over the homes with that room count x orderings, with 95 % hierarchical
percentile-bootstrap bars (homes, then orderings) and the random guess 1/R.

Several RUN_DIRs (runs of other arms on the same homes and orderings, e.g. the auto-encoder
arms and HARAM+GCC, whose banks differ) are merged into one figure (`jaxssl.eval.plots.
merge_runs`); `--table FILE` also writes their markdown table.

Usage: python paper_figures/fig_rooms_first_hit.py RUN_DIR [RUN_DIR ...] [--out FILE]
       [--table FILE]   (default RUN_DIR/figures/fig_rooms_first_hit.png; --out is required
       with several runs)
"""

import argparse
from pathlib import Path

from jaxssl.eval import plots


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", nargs="+")
    p.add_argument("--out", default=None, help="figure file (required with several runs)")
    p.add_argument("--table", default=None, help="also write the markdown table here")
    a = p.parse_args(argv)
    if a.out is None and len(a.run_dir) > 1:
        p.error("--out: required with several RUN_DIRs")
    out = Path(a.out) if a.out else Path(a.run_dir[0]) / "figures" / "fig_rooms_first_hit.png"
    runs = [plots.load_run(d) for d in a.run_dir]
    for d, run in zip(a.run_dir, runs, strict=True):
        if run["summary"].get("kind") != "layouts":
            raise SystemExit(f"{d}: not a multi-layout run (summary kind "
                             f"{run['summary'].get('kind')!r}); run a spec with 'layouts'")
    try:
        run = plots.merge_runs(runs) if len(runs) > 1 else runs[0]
    except ValueError as e:
        raise SystemExit(str(e)) from None
    out.parent.mkdir(parents=True, exist_ok=True)
    plots.fig_rooms(run, out)
    print(out)
    if a.table:
        Path(a.table).write_text(plots.rooms_table(run["summary"]))
        print(a.table)


if __name__ == "__main__":
    main()
