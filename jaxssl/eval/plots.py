"""The paper's figures and table, drawn from a run folder's CSV/JSON files.

Every function reads only what :func:`jaxssl.eval.runner.run_experiment` wrote
(``steps.csv``, ``wrong_visits_blocks.csv``, ``visits.csv``, ``summary.json``),
so figures can be redrawn without rerunning anything (``jaxssl figures RUN``
or the scripts in ``paper_figures/``).

Hit-rate curves use the **cumulative** definition of the original code
(CIESSL-py ``Evaluator``: per ordering, the fraction of samples 1..t found
within 1 / 2 visits, averaged over orderings), which is what the thesis's
Figs. 4.7 / 4.8 plot; bands are 95 % percentile-bootstrap intervals over
orderings (the thesis used seaborn's default, also a bootstrap). Each figure
says so in its axis label. Multi-layout runs (``summary['kind'] == 'layouts'``,
:mod:`jaxssl.eval.multi`) get the model curves pooled over homes with
hierarchical-bootstrap bands, :func:`fig_rooms` (per-step first-hit rate after
20 / 60 / 120 samples against the number of rooms) and :func:`rooms_table`.

References: thesis seeds/000 Figs. 4.4, 4.5, 4.7, 4.8 and chapter 5's headline.
"""

from __future__ import annotations

import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

__all__ = ["load_run", "fig_wrong_visits", "fig_mics", "fig_models", "fig_keyframes",
           "fig_rooms", "hit_table", "rooms_table", "rooms_table_text", "draw_all", "FIGURES",
           "LAYOUT_FIGURES"]

CUM_LABEL = "cumulative, CIESSL-py definition"
VISIT_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def load_run(run_dir) -> dict:
    """Parse a run folder: ``summary`` (dict), ``steps[arm][metric]`` -> column arrays,
    ``blocks[arm]`` -> ``[O, n_blocks]`` wrong visits, ``visits`` rows.

    Multi-layout runs: ``steps`` holds the rows pooled over homes (``n_rooms = all``),
    ``steps_by_rooms[n_rooms][arm][metric]`` the per-room-count ones; ``blocks`` and
    ``visits`` are empty (not written for them).
    """
    run_dir = Path(run_dir)
    if not (run_dir / "summary.json").is_file():
        raise FileNotFoundError(f"{run_dir}: not a run folder (no summary.json)")
    summary = json.loads((run_dir / "summary.json").read_text())
    acc: dict = defaultdict(lambda: defaultdict(list))
    for r in _read_csv(run_dir / "steps.csv"):
        g = r.get("n_rooms", "all")
        acc[(g, r["arm"], r["metric"])]["step"].append(int(r["step"]))
        for k in ("mean", "ci_low", "ci_high", "boot_low", "boot_high"):
            acc[(g, r["arm"], r["metric"])][k].append(float(r[k]))
    by_rooms: dict = defaultdict(lambda: defaultdict(dict))
    for (g, arm, metric), cols in acc.items():
        by_rooms[g][arm][metric] = {k: np.asarray(v) for k, v in cols.items()}
    steps = dict(by_rooms.pop("all", {}))
    blocks: dict = defaultdict(dict)
    if (run_dir / "wrong_visits_blocks.csv").is_file():
        for r in _read_csv(run_dir / "wrong_visits_blocks.csv"):
            blocks[r["arm"]][(int(r["ordering"]), int(r["block"]))] = float(r["wrong_visits"])
    bl = {}
    for arm, d in blocks.items():
        n_o = 1 + max(o for o, _ in d)
        n_b = max(b for _, b in d)
        a = np.full((n_o, n_b), np.nan)
        for (o, b), v in d.items():
            a[o, b - 1] = v
        bl[arm] = a
    visits = _read_csv(run_dir / "visits.csv") if (run_dir / "visits.csv").is_file() else []
    return {"dir": run_dir, "summary": summary, "steps": steps, "blocks": bl,
            "visits": visits,
            "steps_by_rooms": {int(g): dict(v) for g, v in sorted(by_rooms.items(),
                                                                  key=lambda kv: int(kv[0]))}}


#: What two multi-layout runs must share to be merged by :func:`merge_runs`.
_SAME = ("orderings", "n_stream", "headline_steps")


def merge_runs(runs) -> dict:
    """One multi-layout run of the arms of several (:func:`load_run` dicts), for a figure and
    a table of arms run separately (e.g. the AE arms, whose banks differ, and HARAM+GCC).

    The runs must be of the same homes (seeds), orderings, stream length and spec seed, so the
    arms are paired; an arm in several runs (e.g. ``random``) must have the same numbers in
    each (a check that they are the same experiment) and is kept once.
    """
    runs = list(runs)
    if not runs:
        raise ValueError("runs: need at least one run")
    base = runs[0]["summary"]
    for run in runs:
        s = run["summary"]
        if s.get("kind") != "layouts":
            raise ValueError(f"{run['dir']}: not a multi-layout run (kind {s.get('kind')!r})")
        seeds = [h["seed"] for h in s["layouts"]]
        if seeds != [h["seed"] for h in base["layouts"]]:
            raise ValueError(f"{run['dir']}: other homes than {runs[0]['dir']} (layout seeds "
                             f"differ)")
        for k in _SAME:
            if s[k] != base[k]:
                raise ValueError(f"{run['dir']}: {k} = {s[k]!r}, {runs[0]['dir']} has {base[k]!r}")
        if s["config"].get("seed") != base["config"].get("seed"):
            raise ValueError(f"{run['dir']}: spec seed {s['config'].get('seed')!r} differs from "
                             f"{runs[0]['dir']}'s {base['config'].get('seed')!r}")
    arms, headline, steps, by_rooms = [], {}, {}, defaultdict(dict)
    for run in runs:
        s = run["summary"]
        for a in s["config"]["arms"]:
            name = a["name"]
            if name in headline:
                if s["headline"][name] != headline[name]:
                    raise ValueError(f"{run['dir']}: arm {name!r} has other numbers than in an "
                                     "earlier run (not the same experiment)")
                continue
            arms.append(a)
            headline[name] = s["headline"][name]
            steps[name] = run["steps"][name]
            for g, per in run["steps_by_rooms"].items():
                if name in per:
                    by_rooms[g][name] = per[name]
    summary = dict(base) | {"headline": headline, "config": dict(base["config"]) | {"arms": arms},
                            "merged_from": [str(r["dir"]) for r in runs]}
    return {"dir": runs[0]["dir"], "summary": summary, "steps": steps, "blocks": {},
            "visits": [], "steps_by_rooms": dict(sorted(by_rooms.items()))}


def _arms_in(run, group):
    arms = run["summary"]["config"]["arms"]
    sel = [a["name"] for a in arms if group in a.get("groups", [])]
    return sel or [a["name"] for a in arms]


def _band(ax, d, label, color=None):
    (line,) = ax.plot(d["step"], d["mean"], label=label, color=color, lw=1.6)
    ax.fill_between(d["step"], d["boot_low"], d["boot_high"], color=line.get_color(),
                    alpha=0.2, lw=0)


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    _plt().close(fig)
    return str(path)


def fig_wrong_visits(run, out) -> str:
    """Fig. 4.5: boxplot over orderings of wrong visits per block of 10 samples, random line."""
    plt = _plt()
    arm = _arms_in(run, "boxplot")[0]
    a = run["blocks"][arm]
    block = run["summary"]["config"]["stats"]["block"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.boxplot([col[np.isfinite(col)] for col in a.T], whis=1.5,
               flierprops={"marker": "+", "markeredgecolor": "tab:red"},
               medianprops={"color": "tab:red"})
    exp = run["summary"]["random_expectation"]["wrong_visits_per_sample"] * block
    ax.axhline(exp, color="k", ls="--", lw=1,
               label=f"random guess ({exp:g} per {block}, R = {run['summary']['n_rooms']})")
    ax.set_xticks(np.arange(1, a.shape[1] + 1))
    ax.set_xticklabels([f"{b * block + 1}-{(b + 1) * block}" for b in range(a.shape[1])],
                       rotation=45, fontsize=8)
    ax.set_xlabel("samples")
    ax.set_ylabel(f"wrong visits per {block} samples")
    ax.set_title(f"{arm}: wrong visits before finding the user ({a.shape[0]} orderings)",
                 fontsize=10)
    ax.legend(fontsize=8)
    return _save(fig, out)


def fig_mics(run, out) -> str:
    """Fig. 4.7: first-hit rate (cumulative) vs samples for each mic count, 95 % bands."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for arm in _arms_in(run, "mics"):
        _band(ax, run["steps"][arm]["first_hit_cum"], arm)
    r = run["summary"]["random_expectation"]["first_hit"]
    ax.axhline(r, color="k", ls=":", lw=1, label="random guess")
    ax.set_xlabel("number of samples")
    ax.set_ylabel(f"first-hit rate\n({CUM_LABEL})", fontsize=9)
    ax.set_ylim(0, 1)
    ax.set_title("Mic-count comparison (95 % bootstrap bands over orderings)", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, out)


def fig_models(run, out) -> str:
    """Fig. 4.8: first and second hit rates (cumulative) of the compared models, 95 % bands."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    exp = run["summary"]["random_expectation"]
    for ax, m, title in ((axes[0], "first_hit_cum", "first hit"),
                         (axes[1], "second_hit_cum", "second hit")):
        for arm in _arms_in(run, "models"):
            _band(ax, run["steps"][arm][m], arm)
        ax.axhline(exp[m.replace("_cum", "")], color="k", ls=":", lw=1, label="random guess")
        ax.set_ylim(0, 1)
        ax.set_ylabel(f"{title} rate\n({CUM_LABEL})", fontsize=9)
    axes[1].set_xlabel("number of samples")
    if run["summary"].get("kind") == "layouts":
        s = run["summary"]
        axes[0].set_title(f"Model comparison, {s['n_layouts']} random homes x {s['orderings']} "
                          "orderings\n(95 % hierarchical bootstrap bands: homes, then "
                          "orderings; random guess = mean 1/R, 2/R)", fontsize=9)
    else:
        axes[0].set_title("Model comparison (95 % bootstrap bands over orderings)", fontsize=10)
    axes[1].legend(fontsize=8, loc="lower right")
    return _save(fig, out)


def fig_keyframes(run, out, scene=None) -> str:
    """Fig. 4.4-like keyframes: the plan with the robot's visit paths for chosen steps.

    First / second / third visit in red / blue / green; the user's spot is a star.
    Uses ``jaxssl.scene.plot_scene`` for the plan and ``shortest_path`` for paths.
    """
    from jaxssl.scene import plot_scene, shortest_path

    plt = _plt()
    s = run["summary"]
    kf = s["config"]["keyframes"]
    if scene is None:
        from jaxssl.eval.steps import load_experiment_scene

        scene = load_experiment_scene(s["config"]["scene"], s["config"]["scene_overrides"])
    rows = [r for r in run["visits"] if r["arm"] == kf["arm"]]
    by_step = {int(r["step"]): r for r in rows}
    steps = [t for t in kf["steps"] if t in by_step] or sorted(by_step)[:1]
    n = len(steps)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.8 * nrow), squeeze=False)
    occ = scene.plan.occupancy
    station = np.asarray(scene.station[:2], float)
    views = np.asarray(scene.viewpoints)[:, :2]
    spots = np.asarray(scene.spots)
    for ax, t in zip(axes.ravel(), steps, strict=False):
        r = by_step[t]
        try:
            plot_scene(scene, ax=ax, legend=False)
        except TypeError:  # a plot_scene without the legend switch
            plot_scene(scene, ax=ax)
        here = station
        visits = [int(r[f"visit_{v + 1}"]) for v in range(s["n_rooms"])]
        visits = [v for v in visits if v >= 0]
        for j, room in enumerate(visits):
            p = shortest_path(occ, here, views[room])
            ax.plot(p[:, 0], p[:, 1], color=VISIT_COLORS[j % len(VISIT_COLORS)], lw=2.2,
                    label=f"visit {j + 1}: {s['room_names'][room]}")
            here = views[room]
        sp = spots[int(r["spot"])]
        ax.plot(sp[0], sp[1], marker="*", ms=14, color="gold", mec="k", zorder=5)
        found = "found" if int(r["hit_visit"]) > 0 else "not found"
        ax.set_title(f"sample {t}: {len(visits)} visit(s), {found}", fontsize=9)
        hs = [h for h in ax.get_lines() if str(h.get_label()).startswith("visit")]
        ax.legend(handles=hs, fontsize=6, loc="upper right")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.suptitle(f"{kf['arm']}, ordering {kf['ordering']}: robot visit paths "
                 "(red/blue/green = 1st/2nd/3rd visit)", fontsize=10)
    return _save(fig, out)


def hit_table(run) -> str:
    """Markdown table: first/second hit at 20 and at the last step vs the thesis's 67/84, 90/96."""
    s = run["summary"]
    n = s["n_stream"]
    steps = sorted({min(20, n), n})
    th = s["thesis_headline"]

    def cell(d, key):
        c = d.get(key)
        if not c:
            return "-"
        return f"{c['mean']:.1%} [{c['boot_low']:.0%}, {c['boot_high']:.0%}]"

    head = ["arm"] + [f"{m} hit @ {t} ({kind})" for t in steps for m in ("first", "second")
                      for kind in ("cum", "step")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for arm, d in s["headline"].items():
        cells = [arm]
        for t in steps:
            for m in ("first_hit", "second_hit"):
                cells += [cell(d, f"{m}_cum@{t}"), cell(d, f"{m}@{t}")]
        lines.append("| " + " | ".join(cells) + " |")
    cells = ["thesis (HARAM+AE, 16 mics)"]
    for t in steps:
        for m in ("first_hit", "second_hit"):
            v = th[m].get(str(t))
            cells += [f"{v:.0%}" if v is not None else "-", ""]
    lines.append("| " + " | ".join(cells) + " |")
    r = s["random_expectation"]
    lines.append("| random guess (expected) | " + " | ".join(
        [f"{r['first_hit']:.1%}", f"{r['first_hit']:.1%}", f"{r['second_hit']:.1%}",
         f"{r['second_hit']:.1%}"] * len(steps)) + " |")
    note = (f"\n{s['orderings']} orderings; brackets: 95 % percentile bootstrap over orderings. "
            "cum = cumulative hit rate over samples 1..t (the original CIESSL-py definition, "
            "which the thesis's curves use); step = hit rate of the t-th sample alone. The "
            "thesis does not state which definition its headline numbers use.\n")
    return "\n".join(lines) + "\n" + note


def fig_rooms(run, out) -> str:
    """First-hit rate (per step) after 20 / 60 / 120 samples vs the number of rooms, 95 % bars.

    One panel per step; per arm the pooled mean over homes x orderings of the
    given room count with its hierarchical-bootstrap interval (homes, then
    orderings); the random guess 1/R as a dashed line.
    """
    plt = _plt()
    s = run["summary"]
    steps = s["headline_steps"]
    by = run["steps_by_rooms"]
    rooms = sorted(by)
    arms = [a["name"] for a in s["config"]["arms"]]
    fig, axes = plt.subplots(1, len(steps), figsize=(3.6 * len(steps) + 0.8, 3.6),
                             sharey=True, squeeze=False)
    width = 0.6 / max(len(arms), 1)
    for ax, t in zip(axes[0], steps, strict=True):
        for j, arm in enumerate(arms):
            xs, ys, lo, hi = [], [], [], []
            for r in rooms:
                d = by[r].get(arm, {}).get("first_hit")
                if d is None or t not in d["step"]:
                    continue
                k = int(np.nonzero(d["step"] == t)[0][0])
                if not np.isfinite(d["mean"][k]):
                    continue
                xs.append(r + (j - (len(arms) - 1) / 2) * width)
                ys.append(d["mean"][k])
                lo.append(d["mean"][k] - d["boot_low"][k])
                hi.append(d["boot_high"][k] - d["mean"][k])
            ax.errorbar(xs, ys, yerr=[lo, hi], fmt="o-", ms=4, lw=1.2, capsize=3, label=arm)
        rr = np.linspace(rooms[0] - 0.4, rooms[-1] + 0.4, 50)
        ax.plot(rr, 1 / rr, "k--", lw=1, label="random guess 1/R")
        ax.set_xticks(rooms)
        ax.set_xlabel("number of rooms")
        ax.set_title(f"sample {t}", fontsize=10)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("first-hit rate (per step)")
    counts = ", ".join(f"{r}: {s['n_layouts_by_rooms'][str(r)]}" for r in rooms)
    fig.suptitle(f"First hit vs number of rooms: {s['n_layouts']} random homes ({counts}) x "
                 f"{s['orderings']} orderings; 95 % hierarchical bootstrap", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="upper right")  # first panel: its right side is lowest
    return _save(fig, out)


def _cell(c):
    if not c or not np.isfinite(c["mean"]):
        return "-"
    return f"{c['mean']:.1%} [{c['boot_low']:.1%}, {c['boot_high']:.1%}]"


def rooms_table(summary) -> str:
    """Markdown table of a multi-layout run: first/second hit after 20/60/120 samples,
    per arm and room count (per-step rate, hierarchical 95 % bootstrap in brackets)."""
    steps = summary["headline_steps"]
    head = ["arm", "rooms", "homes"] + [f"1st hit @ {t}" for t in steps] + \
        [f"2nd hit @ {t}" for t in steps] + [f"1st hit cum @ {steps[-1]}"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    rand = summary["random_expectation_by_rooms"]
    for arm, per in summary["headline"].items():
        for g, d in per.items():
            cells = [arm, g, str(d["n_layouts"])]
            cells += [_cell(d.get(f"first_hit@{t}")) for t in steps]
            cells += [_cell(d.get(f"second_hit@{t}")) for t in steps]
            cells.append(_cell(d.get(f"first_hit_cum@{steps[-1]}")))
            lines.append("| " + " | ".join(cells) + " |")
    for g, r in rand.items():
        lines.append(f"| random guess (expected) | {g} | | " + " | ".join(
            [f"{r['first_hit']:.1%}"] * len(steps) + [f"{r['second_hit']:.1%}"] * len(steps)
            + [f"{r['first_hit']:.1%}"]) + " |")
    note = (f"\n{summary['n_layouts']} random homes x {summary['orderings']} orderings, "
            f"{summary['n_stream']} streamed samples per home. Per-step hit rate of the t-th "
            "sample (cum = cumulative over samples 1..t, the CIESSL-py definition); brackets: "
            "95 % hierarchical percentile bootstrap (homes, then orderings within each home).\n")
    return "\n".join(lines) + "\n" + note


def rooms_table_text(summary) -> str:
    """Terminal version of :func:`rooms_table` (means only)."""
    steps = summary["headline_steps"]
    w = max(len(a) for a in summary["headline"]) + 2
    cols = [f"1st@{t}" for t in steps] + [f"2nd@{t}" for t in steps]
    lines = [f"{'arm':<{w}}{'rooms':>6}{'homes':>6}" + "".join(f"{c:>9}" for c in cols)]
    for arm, per in summary["headline"].items():
        for g, d in per.items():
            vals = [d.get(f"{m}@{t}") for m in ("first_hit", "second_hit") for t in steps]
            lines.append(f"{arm:<{w}}{g:>6}{d['n_layouts']:>6}" + "".join(
                f"{v['mean']:>9.1%}" if v and np.isfinite(v["mean"]) else f"{'-':>9}"
                for v in vals))
    return "\n".join(lines) + "\n(per-step hit rates, mean over homes x orderings)"


FIGURES = {
    "fig_4_5_wrong_visits.png": fig_wrong_visits,
    "fig_4_7_mics.png": fig_mics,
    "fig_4_8_models.png": fig_models,
    "fig_4_4_keyframes.png": fig_keyframes,
}

#: Figures of a multi-layout run (``jaxssl.eval.multi``).
LAYOUT_FIGURES = {
    "fig_rooms_first_hit.png": fig_rooms,
    "fig_4_8_models.png": fig_models,
}


def draw_all(run_dir, *, scene=None, out_dir=None) -> dict:
    """Draw every figure and the table of a run into ``out_dir`` (default ``RUN/figures``).

    Returns:
      ``{file name: path}``.
    """
    run = load_run(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    done = {}
    if run["summary"].get("kind") == "layouts":
        for name, fn in LAYOUT_FIGURES.items():
            done[name] = fn(run, out_dir / name)
        table = out_dir / "table.md"
        table.write_text(rooms_table(run["summary"]))
        done["table.md"] = str(table)
        return done
    for name, fn in FIGURES.items():
        if fn is fig_keyframes:
            done[name] = fn(run, out_dir / name, scene=scene)
        else:
            done[name] = fn(run, out_dir / name)
    table = out_dir / "table.md"
    table.write_text(hit_table(run))
    done["table.md"] = str(table)
    return done
