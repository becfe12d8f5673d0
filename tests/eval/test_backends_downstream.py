"""paper_figures/fig_backends_downstream.paired_homes: the paired per-home comparison of two
multi-layout runs (mean of b - a over the common homes, bootstrap over homes)."""

import csv
import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[2] / "paper_figures" / "fig_backends_downstream.py"


def _module():
    spec = importlib.util.spec_from_file_location("fig_backends_downstream", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _write(run, rows):
    run.mkdir()
    with open(run / "layouts.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def test_paired_homes_means_and_intervals(tmp_path):
    rng = np.random.default_rng(0)
    a_vals = rng.uniform(0.3, 0.9, (8, 2))
    b_vals = a_vals + np.array([0.05, -0.1]) + rng.normal(0, 0.02, (8, 2))
    cols = ["first_hit@20", "first_hit_cum@120"]

    def mk(v, seeds):
        return [{"arm": "X", "seed": str(s), "n_rooms": "2",
                 **{c: str(x) for c, x in zip(cols, r, strict=True)}}
                for s, r in zip(seeds, v, strict=True)]

    # run b has one extra home (seed 99) that run a lacks: only common homes are paired
    _write(tmp_path / "a", mk(a_vals, range(8)))
    _write(tmp_path / "b", mk(np.vstack([b_vals, [[0.0, 0.0]]]), [*range(8), 99]))
    lines = _module().paired_homes(tmp_path / "a", tmp_path / "b", "pra", "jax")
    row = next(ln for ln in lines if ln.startswith("| X |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1] == "8"
    d = b_vals - a_vals
    for j, cell in enumerate(cells[2:]):
        mean, lo, hi = (float(x) for x in cell.replace("[", "").replace("]", "").replace(",", "").split())
        assert abs(mean - d[:, j].mean()) < 5e-4, (mean, d[:, j].mean())
        assert lo <= mean <= hi
        # a percentile bootstrap over 8 homes lies inside the range of the differences
        assert d[:, j].min() - 1e-3 <= lo and hi <= d[:, j].max() + 1e-3
    assert "jax - pra" in lines[0]
