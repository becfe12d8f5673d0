"""The same experiment with two acoustic backends: curves, bands and paired differences.

Reads two run folders of twin specs that differ only in the acoustic backend (e.g.
``jaxssl run evals/downstream_pra.toml`` and ``jaxssl run evals/downstream_jax.toml``) and, per
arm in both, compares the cumulative first-hit rate (CIESSL-py definition) of each with its
95 % band: the hit rates at 20 / 120 samples, the largest |difference| of the curves, and the
fraction of steps at which each run's mean lies inside the other run's band.

* Multi-layout runs: the bands are the hierarchical bootstrap (homes, then orderings), and a
  paired table over the common homes (per-home differences of ``layouts.csv``'s headline
  columns, bootstrap over homes) is added (:func:`paired_homes`).
* Acoustic draws: each side may be several run folders of the same spec rendered with
  independent acoustic realisations (``jaxssl run --draw D``: same samples, streams, orderings
  and episode keys). With D >= 2 draws per side the curve is the mean over draws of the
  per-draw mean curves and the band the Student-t interval over draws (:func:`over_draws`),
  and the difference of means gets Welch's interval (:func:`welch_lines`).

``paper_figures/fig_backends_downstream.py`` is the command line.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
from scipy import stats

from jaxssl.eval.plots import (
    CUM_LABEL,
    DEFAULT_DPI,
    band,
    load_run,
    percent_axis,
    pyplot,
    save,
)
from jaxssl.eval.stats import bootstrap_ci

__all__ = ["compare", "check_same_experiment", "over_draws", "welch_lines", "at_step",
           "backend_of", "paired_homes", "write_comparison"]


def compare(run_a, run_b, metric="first_hit_cum"):
    """Per common arm: ``{'a': cols, 'b': cols, 'max_abs_diff', 'a_in_b', 'b_in_a'}``."""
    out = {}
    for arm in run_a["steps"]:
        if arm not in run_b["steps"]:
            continue
        a, b = run_a["steps"][arm][metric], run_b["steps"][arm][metric]
        n = min(len(a["step"]), len(b["step"]))
        am, bm = a["mean"][:n], b["mean"][:n]
        a_in_b = (am >= b["boot_low"][:n] - 1e-9) & (am <= b["boot_high"][:n] + 1e-9)
        b_in_a = (bm >= a["boot_low"][:n] - 1e-9) & (bm <= a["boot_high"][:n] + 1e-9)
        out[arm] = {"a": a, "b": b, "n": n, "max_abs_diff": float(np.max(np.abs(am - bm))),
                    "a_in_b": float(a_in_b.mean()), "b_in_a": float(b_in_a.mean())}
    return out


def check_same_experiment(summaries, runs):
    """Refuse acoustic draws that are not the same experiment: ``ValueError`` naming the run
    and the field (orderings, samples, streams or arm dimensions) that differs."""
    def ident(sm):
        return {"orderings": sm.get("orderings"), "n_samples": sm.get("n_samples"),
                "stream_idx": sm.get("stream_idx"),
                "arms": {a: v.get("dim") for a, v in (sm.get("arms") or {}).items()}}

    ref = ident(summaries[0])
    for run, sm in zip(runs[1:], summaries[1:], strict=True):
        for f, v in ident(sm).items():
            if json.dumps(v, sort_keys=True) != json.dumps(ref[f], sort_keys=True):
                raise ValueError(f"{run}: '{f}' differs from {runs[0]}'s; draws must be the "
                                 "same spec rendered with other acoustic seeds")


def over_draws(runs, level=0.95):
    """Pool acoustic draws: ``{'summary', 'steps': {arm: {metric: cols}}, 'per_draw'}``;
    ``cols['mean']`` is the mean over draws of each draw's mean curve and
    ``boot_low``/``boot_high`` the Student-t ``level`` interval over draws (``D - 1``
    degrees of freedom; hit rates clipped to [0, 1]; a single draw keeps its own
    ordering-bootstrap band)."""
    loaded = [load_run(r) for r in runs]
    if len(loaded) == 1:
        return {**loaded[0], "per_draw": None}
    check_same_experiment([x["summary"] for x in loaded], runs)
    steps, per_draw = {}, {}
    for arm in loaded[0]["steps"]:
        steps[arm], per_draw[arm] = {}, {}
        for metric in loaded[0]["steps"][arm]:
            n = min(len(x["steps"][arm][metric]["step"]) for x in loaded)
            v = np.stack([x["steps"][arm][metric]["mean"][:n] for x in loaded])  # [D, n]
            m, se = v.mean(0), v.std(0, ddof=1) / np.sqrt(len(v))
            h = stats.t.ppf(0.5 + level / 2, len(v) - 1) * se
            lo, hi = m - h, m + h
            if "hit" in metric:  # rates: the band stays in [0, 1]
                lo, hi = np.clip(lo, 0.0, 1.0), np.clip(hi, 0.0, 1.0)
            steps[arm][metric] = {"step": loaded[0]["steps"][arm][metric]["step"][:n],
                                  "mean": m, "boot_low": lo, "boot_high": hi}
            per_draw[arm][metric] = v
    return {"summary": loaded[0]["summary"], "steps": steps, "per_draw": per_draw}


def welch_lines(ra, rb, la, lb, steps=(20, 60, 120), level=0.95,
                metrics=("first_hit_cum", "second_hit_cum", "first_hit")):
    """Markdown lines: per arm and metric, ``b - a`` at ``steps`` (means over draws) with
    Welch's ``level`` interval over the draws of each side (both sides need >= 2 draws)."""
    out = [f"Difference over acoustic draws ({lb} - {la}, percentage points; {level:.0%} Welch "
           "interval; draws "
           f"{len(next(iter(next(iter(ra['per_draw'].values())).values())))} / "
           f"{len(next(iter(next(iter(rb['per_draw'].values())).values())))}):", "",
           "| arm | metric | " + " | ".join(f"@{t}" for t in steps) +
           f" | per-draw {la} @120 | per-draw {lb} @120 |", "|---|---|" + "---|" * (len(steps) + 2)]
    for arm in ra["per_draw"]:
        if arm not in rb["per_draw"]:
            continue
        for metric in metrics:
            if metric not in ra["per_draw"][arm] or metric not in rb["per_draw"][arm]:
                continue
            va, vb = ra["per_draw"][arm][metric], rb["per_draw"][arm][metric]
            n = min(va.shape[1], vb.shape[1])
            cells = []
            for t in steps:
                k = min(t, n) - 1
                if np.ptp(va[:, k]) == 0 and np.ptp(vb[:, k]) == 0:
                    cells.append(f"{100 * (vb[0, k] - va[0, k]):+.1f} (no spread)")
                    continue
                ci = stats.ttest_ind(vb[:, k], va[:, k], equal_var=False).confidence_interval(
                    level)
                cells.append(f"{100 * (vb[:, k].mean() - va[:, k].mean()):+.1f} "
                             f"[{100 * ci.low:+.1f}, {100 * ci.high:+.1f}]")
            k = min(120, n) - 1
            cells += [", ".join(f"{x:.1%}" for x in va[:, k]),
                      ", ".join(f"{x:.1%}" for x in vb[:, k])]
            out.append(f"| {arm} | {metric} | " + " | ".join(cells) + " |")
    return out


def at_step(c, t, n):
    """``"mean [low, high]"`` of curve ``c`` at step ``t`` (clipped to its ``n`` steps), in %."""
    k = min(t, n) - 1
    return f"{c['mean'][k]:.1%} [{c['boot_low'][k]:.0%}, {c['boot_high'][k]:.0%}]"


def backend_of(summary, default):
    """The run's acoustic backend: the scene spec's (single scene) or the overrides'
    (multi-layout; the random-homes scene file's own default is pyroomacoustics)."""
    if "scene_spec" in summary:
        return summary["scene_spec"].get("acoustics", {}).get("backend", default)
    over = (summary.get("config", {}).get("scene_overrides") or {}).get("acoustics", {})
    return over.get("backend", "pyroomacoustics")


def paired_homes(run_a, run_b, la, lb, level=0.95, n_boot=2000):
    """Markdown lines: per arm and headline column of layouts.csv, the mean over the
    homes of both runs of ``b - a`` (the same homes, streams, orders and keys: a paired
    comparison) with a percentile-bootstrap interval over homes."""
    def rows(run):
        with open(run / "layouts.csv", newline="") as f:
            return {(r["arm"], r["seed"]): r for r in csv.DictReader(f)}

    ra, rb = rows(run_a), rows(run_b)
    cols = [c for c in next(iter(ra.values())) if "@" in c]
    out = [f"Paired over homes ({lb} - {la}, mean over each home's orderings; "
           f"{level:.0%} bootstrap over homes):", "",
           "| arm | homes | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for arm in sorted({a for a, _ in ra}):
        seeds = sorted({s for a, s in ra if a == arm} & {s for a, s in rb if a == arm}, key=int)
        if not seeds:
            continue
        d = np.asarray([[float(rb[arm, s][c]) - float(ra[arm, s][c]) for c in cols]
                        for s in seeds])
        ci = bootstrap_ci(d, level=level, n_boot=n_boot)
        out.append(f"| {arm} | {len(seeds)} | " + " | ".join(
            f"{m:+.3f} [{lo:+.3f}, {hi:+.3f}]" for m, lo, hi in
            zip(ci.mean, ci.low, ci.high, strict=True)) + " |")
    return out


def write_comparison(ra, rb, la, lb, runs_a, runs_b, out, *, fmt="png",
                     dpi=DEFAULT_DPI):
    """Draw the two sides' first-hit curves per common arm and write the markdown table.

    Args:
      ra, rb: the two sides, from :func:`over_draws`.
      la, lb: their labels (e.g. the backends, :func:`backend_of`).
      runs_a, runs_b: the run folders of each side (for the paired-homes table and notes).
      out: output folder: ``fig_backends_downstream.{fmt}`` and ``backends_downstream.md``.
      fmt, dpi: figure format and resolution.

    Returns:
      ``(figure path, table path, table lines)``.
    """
    drawn = ra["per_draw"] is not None and rb["per_draw"] is not None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| arm | metric | " + f"{la} @ 20 | {lb} @ 20 | {la} @ 120 | {lb} @ 120 | "
             "max abs diff | steps with " + f"{la} mean in {lb} band | steps with {lb} mean "
             f"in {la} band |", "|---|---|---|---|---|---|---|---|---|"]
    plt = pyplot()
    for metric in ("first_hit_cum", "first_hit"):
        res = compare(ra, rb, metric)
        if metric == "first_hit_cum":
            fig, axes = plt.subplots(1, len(res), figsize=(4.4 * len(res), 3.6), squeeze=False)
            for ax, (arm, r) in zip(axes[0], res.items(), strict=True):
                band(ax, r["a"], la)
                band(ax, r["b"], lb)
                ax.set_title(arm, fontsize=10)
                percent_axis(ax)
                ax.set_xlabel("number of samples")
            axes[0][0].set_ylabel(f"first-hit rate\n({CUM_LABEL})", fontsize=9)
            axes[0][-1].legend(fontsize=8, loc="lower right")
            what = ("95 % t bands over acoustic draws" if drawn else
                    "95 % bootstrap bands over orderings")
            fig.suptitle(f"Same experiment, acoustics {la} vs {lb} ({what})", fontsize=10)
            fig_path = save(fig, out / f"fig_backends_downstream.{fmt}", dpi)
        for arm, r in res.items():
            n = r["n"]
            lines.append(f"| {arm} | {metric} | {at_step(r['a'], 20, n)} | "
                         f"{at_step(r['b'], 20, n)} | "
                         f"{at_step(r['a'], 120, n)} | {at_step(r['b'], 120, n)} | "
                         f"{r['max_abs_diff']:.3f} | "
                         f"{r['a_in_b']:.0%} | {r['b_in_a']:.0%} |")
    sa, sb = ra["summary"], rb["summary"]
    if sa.get("kind") == "layouts":
        lines.append(f"\n{sa['orderings']} / {sb['orderings']} orderings; homes: "
                     f"{sa['n_layouts']} / {sb['n_layouts']} (bands: hierarchical bootstrap, "
                     "homes then orderings). first_hit_cum = cumulative (CIESSL-py), "
                     "first_hit = per step.\n")
        lines += paired_homes(Path(runs_a[0]), Path(runs_b[0]), la, lb)
    else:
        lines.append(f"\n{sa['orderings']} / {sb['orderings']} orderings; samples in the banks: "
                     f"{sa['n_samples']} / {sb['n_samples']}; streams identical: "
                     f"{sa['stream_idx'] == sb['stream_idx']}. first_hit_cum = cumulative "
                     "(CIESSL-py), first_hit = per step.\n")
    if ra["per_draw"] is not None or rb["per_draw"] is not None:
        lines.append(f"Acoustic draws: {len(runs_a)} / {len(runs_b)} ({', '.join(runs_a)} / "
                     f"{', '.join(runs_b)}); a side with >= 2 draws has Student-t bands over "
                     "its draws.\n")
    if drawn:
        lines += welch_lines(ra, rb, la, lb)
    md = out / "backends_downstream.md"
    md.write_text("\n".join(lines) + "\n")
    return fig_path, str(md), lines
