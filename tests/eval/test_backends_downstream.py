"""jaxssl.eval.backends_compare (paper_figures/fig_backends_downstream.py): the paired per-home
comparison of two multi-layout runs (bootstrap over homes) and the pooling of acoustic draws
(t bands, Welch differences)."""

import csv

import numpy as np

from jaxssl.eval import backends_compare


def _module():
    return backends_compare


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


def _fake_run(path, means, stream=(0, 1, 2)):
    """A run folder with one arm 'X', metric first_hit_cum, per-step means ``means``."""
    import json

    path.mkdir()
    (path / "summary.json").write_text(json.dumps(
        {"orderings": 10, "n_samples": 3, "stream_idx": list(stream),
         "arms": {"X": {"dim": 4, "episodes_s": 1.0}}}))
    with open(path / "steps.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["arm", "metric", "step", "mean", "ci_low", "ci_high", "boot_low",
                    "boot_high", "n"])
        for t, m in enumerate(means, 1):
            w.writerow(["X", "first_hit_cum", t, m, m - 0.01, m + 0.01, m - 0.01, m + 0.01, 10])
    return str(path)


def test_acoustic_draws_t_bands_and_welch_difference(tmp_path):
    from scipy import stats

    mod = _module()
    rng = np.random.default_rng(1)
    va = rng.uniform(0.6, 0.8, (3, 120))
    vb = va.mean(0) + rng.normal(-0.05, 0.02, (4, 120))
    ra = mod.over_draws([_fake_run(tmp_path / f"a{i}", v) for i, v in enumerate(va)])
    rb = mod.over_draws([_fake_run(tmp_path / f"b{i}", v) for i, v in enumerate(vb)])
    c = rb["steps"]["X"]["first_hit_cum"]
    lo, hi = stats.t.interval(0.95, 3, loc=vb.mean(0), scale=stats.sem(vb, axis=0))
    np.testing.assert_allclose(c["mean"], vb.mean(0), atol=1e-12)
    np.testing.assert_allclose(c["boot_low"], lo, atol=1e-12)
    np.testing.assert_allclose(c["boot_high"], hi, atol=1e-12)
    row = next(ln for ln in mod.welch_lines(ra, rb, "A", "B", steps=(120,))
               if ln.startswith("| X | first_hit_cum"))
    cell = row.split("|")[3].replace("[", "").replace("]", "").replace(",", "").split()
    d, d_lo, d_hi = (float(x) for x in cell)
    # Welch by hand: Satterthwaite degrees of freedom
    a, b = va[:, -1], vb[:, -1]
    sa, sb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    df = (sa + sb) ** 2 / (sa**2 / (len(a) - 1) + sb**2 / (len(b) - 1))
    h = stats.t.ppf(0.975, df) * np.sqrt(sa + sb)
    assert abs(d - 100 * (b.mean() - a.mean())) < 0.051
    assert abs(d_lo - 100 * (b.mean() - a.mean() - h)) < 0.051
    assert abs(d_hi - 100 * (b.mean() - a.mean() + h)) < 0.051


def test_acoustic_draws_of_other_streams_are_refused(tmp_path):
    import pytest

    mod = _module()
    runs = [_fake_run(tmp_path / "a", [0.5] * 5), _fake_run(tmp_path / "b", [0.6] * 5, (0, 2, 1))]
    with pytest.raises(ValueError, match="'stream_idx' differs"):
        mod.over_draws(runs)
