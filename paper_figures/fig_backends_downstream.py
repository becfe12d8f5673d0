"""Downstream backend check: first-hit curves of the same experiment with two acoustic backends.

Reads two run folders of twin specs that differ only in the acoustic backend (e.g.
`jaxssl run evals/downstream_pra.toml` and `jaxssl run evals/downstream_jax.toml`) and writes,
per arm in both, the cumulative first-hit curves of each with their 95 % bands
(`fig_backends_downstream.png`) and a markdown table (`backends_downstream.md`): hit rates at
20 / 120 samples, the largest |difference| of the curves, the fraction of steps at which each
run's mean lies inside the other run's band; for multi-layout runs the paired per-home
differences; for acoustic draws (comma-separated run folders per side) Student-t bands over the
draws and Welch's interval of the difference. The computations are
`jaxssl.eval.backends_compare`.

Usage: python paper_figures/fig_backends_downstream.py RUN_A[,RUN_A2...] RUN_B[,RUN_B2...]
       [--out DIR] [--labels A,B] [--format png|pdf|svg] [--dpi N]
       (default DIR = RUN_B/figures)
"""

import argparse
from pathlib import Path

from jaxssl.eval import backends_compare as bc
from jaxssl.eval.plots import DEFAULT_DPI, FORMATS


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_a", help="run folder, or comma-separated folders of acoustic draws")
    p.add_argument("run_b", help="run folder, or comma-separated folders of acoustic draws")
    p.add_argument("--out", default=None)
    p.add_argument("--labels", default=None,
                   help="comma-separated names of the two sides (default: their backends)")
    p.add_argument("--format", default="png", choices=FORMATS)
    p.add_argument("--dpi", type=float, default=DEFAULT_DPI)
    args = p.parse_args(argv)
    runs_a, runs_b = args.run_a.split(","), args.run_b.split(",")
    try:
        ra, rb = bc.over_draws(runs_a), bc.over_draws(runs_b)
    except ValueError as e:
        raise SystemExit(str(e)) from None
    la, lb = bc.backend_of(ra["summary"], runs_a[0]), bc.backend_of(rb["summary"], runs_b[0])
    if args.labels:
        la, lb = args.labels.split(",")
    out = Path(args.out) if args.out else Path(runs_b[0]) / "figures"
    fig, md, lines = bc.write_comparison(ra, rb, la, lb, runs_a, runs_b, out, fmt=args.format,
                                         dpi=args.dpi)
    print(fig)
    print(md)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
