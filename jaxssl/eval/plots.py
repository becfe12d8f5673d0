"""The paper's figures and tables, drawn from a run folder's CSV/JSON files.

Every function reads only what ``jaxssl run`` / ``jaxssl replicate`` wrote (``steps.csv``,
``wrong_visits_blocks.csv``, ``visits.csv``, ``summary.json``), so figures are redrawn without
rerunning anything (``jaxssl figures RUN`` or the scripts in ``paper_figures/``). A figure
whose input file is not in the folder is skipped with the reason (:func:`skipped`).

Hit rates are shown in % on every axis, as in the tables. Curves use the **cumulative**
definition of the original code (CIESSL-py ``Evaluator``: per ordering, the fraction of samples
1..t found within 1 / 2 visits, averaged over orderings), which is what the thesis's Figs. 4.7 /
4.8 plot. Shaded bands are 95 % percentile-bootstrap intervals over the orderings (the thesis
used seaborn's default, also a bootstrap); each figure's caption says what they cover, and that
the spread between auto-encoder trainings is not in them unless the run resampled the
auto-encoder. Multi-layout runs (``summary['kind'] == 'layouts'``) get curves pooled over homes
with hierarchical-bootstrap bands (homes, then orderings), :func:`fig_rooms` (per-step first-hit
rate after 20 / 60 / 120 samples against the number of rooms) and :func:`rooms_table`.

References:
  Z. Zhang, "Sound Source Localization in Complex Indoor Environment: A Self-Supervised
  Incremental Learning Approach", M.S. thesis, UCLA, 2019 (Figs. 4.4, 4.5, 4.7, 4.8).
"""

from __future__ import annotations

import csv
import json
import textwrap
from collections import defaultdict
from pathlib import Path

import numpy as np

from jaxssl import cache
from jaxssl.scene import load_scene, plot_scene, scene_from_spec, shortest_path

__all__ = ["load_run", "merge_runs", "fig_wrong_visits", "fig_mics", "fig_models",
           "fig_keyframes", "fig_rooms", "hit_table", "rooms_table", "rooms_table_text",
           "draw_all", "skipped", "run_scene", "bands_caption", "pyplot", "band", "save",
           "percent_axis", "FIGURES", "LAYOUT_FIGURES", "FORMATS", "DEFAULT_DPI", "CUM_LABEL"]

CUM_LABEL = "cumulative, CIESSL-py definition"
VISIT_COLORS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown")
#: File formats ``save`` / ``draw_all`` write (matplotlib's, chosen by the file suffix).
FORMATS = ("png", "pdf", "svg")
DEFAULT_DPI = 150
#: The scenes shipped with the repository: where a run's scene is looked up when the path it
#: recorded (another machine's) does not exist here.
BUNDLED_SCENES = Path(__file__).resolve().parents[2] / "scenes"


def pyplot():
    """``matplotlib.pyplot`` with the non-interactive Agg backend (unless one is chosen)."""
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


def band(ax, d, label, color=None):
    """Plot a curve ``d['mean']`` over ``d['step']`` with its band ``[boot_low, boot_high]``."""
    (line,) = ax.plot(d["step"], d["mean"], label=label, color=color, lw=1.6)
    ax.fill_between(d["step"], d["boot_low"], d["boot_high"], color=line.get_color(),
                    alpha=0.2, lw=0)


def percent_axis(ax):
    """A rate axis: 0-100 %, ticks in % (the values stay fractions in [0, 1])."""
    from matplotlib.ticker import PercentFormatter

    ax.set_ylim(0, 1)
    ax.yaxis.set_major_formatter(PercentFormatter(xmax=1.0, decimals=0))


def save(fig, path, dpi=DEFAULT_DPI) -> str:
    """Write ``fig`` to ``path`` (format from the suffix: png, pdf or svg) and close it.

    Args:
      fig: a matplotlib figure.
      path: the output file; its folder is created.
      dpi: raster resolution (dots per inch) of png output and of raster parts of pdf/svg.

    Returns:
      the path, as a string.
    """
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FORMATS:
        raise ValueError(f"{path}: unknown figure format {fmt!r}; expected one of {FORMATS}")
    if not dpi or dpi <= 0:
        raise ValueError(f"dpi: expected a positive number, got {dpi!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    cache.save_figure(fig, path, dpi=dpi, bbox_inches="tight", format=fmt)
    pyplot().close(fig)
    return str(path)


def _uses_ae(summary, arms) -> bool:
    return any("ae" in a.get("features", []) for a in summary["config"]["arms"]
               if a["name"] in arms)


def bands_caption(summary, arms) -> str:
    """What the shaded bands of a run's curves cover, for a figure caption.

    Args:
      summary: a run's ``summary.json`` (dict).
      arms: the names of the arms the figure shows.

    Returns:
      one sentence: the interval and what it resamples (the orderings; homes, then orderings
      for a multi-layout run; auto-encoders, then orderings, for the auto-encoder arms of a
      run that trained several, ``summary['autoencoders']['n'] > 1``), and, when the arms use
      one auto-encoder, that the spread between auto-encoder trainings is not in it.
    """
    n_ae = int((summary.get("autoencoders") or {}).get("n") or 1)
    if summary.get("kind") == "layouts":
        text = (f"Bands: 95 % hierarchical percentile bootstrap over the "
                f"{summary['n_layouts']} homes, then the {summary['orderings']} orderings of "
                "each home")
    else:
        text = (f"Bands: 95 % percentile bootstrap over the {summary['orderings']} sample "
                "orderings")
    if _uses_ae(summary, arms):
        text += (f"; for the auto-encoder arms over the {n_ae} auto-encoders, then the "
                 "orderings of each" if n_ae > 1 else
                 "; the spread between auto-encoder trainings is not in them")
    return text + "."


def _caption(fig, text, width_in):
    text = textwrap.fill(text, int(width_in * 15), break_on_hyphens=False)
    fig.text(0.0, -0.3 / fig.get_figheight(), text, ha="left", va="top",
             fontsize=8, color="0.25", transform=fig.transFigure)


def _arm_list(arms) -> str:
    arms = list(arms)
    if len(arms) <= 3:
        return " and ".join([", ".join(arms[:-1]), arms[-1]] if len(arms) > 1 else arms)
    return f"{len(arms)} arms"


def fig_wrong_visits(run, out, dpi=DEFAULT_DPI) -> str:
    """Fig. 4.5: boxplot over orderings of wrong visits per block of samples, random line.

    Needs the run's ``wrong_visits_blocks.csv``. Returns the written file's path.
    """
    plt = pyplot()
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
    ax.set_title(f"{arm}: wrong visits before finding the user", fontsize=10)
    ax.legend(fontsize=8)
    _caption(fig, f"Boxes: the {a.shape[0]} sample orderings (median, quartiles, whiskers at "
             "1.5 IQR, + outliers).", 7)
    return save(fig, out, dpi)


def fig_mics(run, out, dpi=DEFAULT_DPI) -> str:
    """Fig. 4.7: first-hit rate (cumulative, %) vs samples for each mic count, 95 % bands.

    Returns the written file's path.
    """
    plt = pyplot()
    arms = _arms_in(run, "mics")
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for arm in arms:
        band(ax, run["steps"][arm]["first_hit_cum"], arm)
    r = run["summary"]["random_expectation"]["first_hit"]
    ax.axhline(r, color="k", ls=":", lw=1, label="random guess")
    ax.set_xlabel("number of samples")
    ax.set_ylabel(f"first-hit rate\n({CUM_LABEL})", fontsize=9)
    percent_axis(ax)
    ax.set_title("First-hit rate by number of microphones", fontsize=10)
    ax.legend(fontsize=8, loc="lower right")
    _caption(fig, bands_caption(run["summary"], arms), 6)
    return save(fig, out, dpi)


def fig_models(run, out, dpi=DEFAULT_DPI) -> str:
    """Fig. 4.8: first and second hit rates (cumulative, %) of the compared arms, 95 % bands.

    Returns the written file's path.
    """
    plt = pyplot()
    arms = _arms_in(run, "models")
    fig, axes = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    exp = run["summary"]["random_expectation"]
    for ax, m, title in ((axes[0], "first_hit_cum", "first hit"),
                         (axes[1], "second_hit_cum", "second hit")):
        for arm in arms:
            band(ax, run["steps"][arm][m], arm)
        ax.axhline(exp[m.replace("_cum", "")], color="k", ls=":", lw=1,
                   label="random guess" + (" (mean of 1/R, 2/R over homes)"
                                           if run["summary"].get("kind") == "layouts" else ""))
        percent_axis(ax)
        ax.set_ylabel(f"{title} rate\n({CUM_LABEL})", fontsize=9)
    axes[1].set_xlabel("number of samples")
    s = run["summary"]
    where = (f", {s['n_layouts']} random homes" if s.get("kind") == "layouts" else "")
    axes[0].set_title(f"First and second hit: {_arm_list(arms)}{where}", fontsize=10)
    axes[1].legend(fontsize=8, loc="lower right")
    _caption(fig, bands_caption(s, arms), 6)
    return save(fig, out, dpi)


def run_scene(run):
    """The scene a single-scene run ran on, rebuilt from its ``summary.json``.

    Uses the resolved scene spec the run recorded (``scene_spec``), so later edits of the
    scene file do not change the figure. Relative files in it (maps, clips) are read next to
    the recorded scene path, or in the repository's ``scenes/`` when that path does not exist
    on this machine (a run recorded elsewhere).
    """
    s = run["summary"]
    path = Path(s["config"]["scene"])
    base = path.parent if path.is_file() else BUNDLED_SCENES
    if s.get("scene_spec"):
        return scene_from_spec(s["scene_spec"], path=path, base_dir=base)
    here = path if path.is_file() else BUNDLED_SCENES / path.name
    if not here.is_file():
        raise FileNotFoundError(f"{run['dir']}: the run's scene {path} is not on this machine "
                                f"and not in {BUNDLED_SCENES}")
    return load_scene(here)


def _visit_path(ax, p, color):
    import matplotlib.patheffects as pe

    ax.plot(p[:, 0], p[:, 1], color=color, lw=3.2, solid_capstyle="round", zorder=9,
            path_effects=[pe.Stroke(linewidth=5.2, foreground="white"), pe.Normal()])


def fig_keyframes(run, out, scene=None, dpi=DEFAULT_DPI) -> str:
    """Fig. 4.4-like keyframes: the plan with the robot's visit paths at chosen steps.

    One panel per keyframe step of one ordering (``config.keyframes``): the 1st / 2nd / 3rd
    ... visit's path in red / blue / green ..., the user's spot as a large gold star, the panel
    title the visited rooms in order. Needs the run's ``visits.csv``; ``scene`` defaults to
    :func:`run_scene`. Returns the written file's path.
    """
    plt = pyplot()
    s = run["summary"]
    kf = s["config"]["keyframes"]
    scene = run_scene(run) if scene is None else scene
    rows = [r for r in run["visits"] if r["arm"] == kf["arm"]]
    by_step = {int(r["step"]): r for r in rows}
    steps = [t for t in kf["steps"] if t in by_step] or sorted(by_step)[:1]
    n = len(steps)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 4.8 * nrow), squeeze=False,
                             sharex=True, sharey=True)
    occ = scene.plan.occupancy
    station = np.asarray(scene.station[:2], float)
    views = np.asarray(scene.viewpoints)[:, :2]
    spots = np.asarray(scene.spots)
    names = s["room_names"]
    for ax, t in zip(axes.ravel(), steps, strict=False):
        r = by_step[t]
        plot_scene(scene, ax=ax, legend=False, show_acoustic=False)
        for txt in list(ax.texts):  # spot numbers: noise at this size
            if txt.get_text().isdigit():
                txt.remove()
        here = station
        visits = [int(r[f"visit_{v + 1}"]) for v in range(s["n_rooms"])]
        visits = [v for v in visits if v >= 0]
        for j, room in enumerate(visits):
            p = shortest_path(occ, here, views[room])
            _visit_path(ax, p, VISIT_COLORS[j % len(VISIT_COLORS)])
            here = views[room]
        sp = spots[int(r["spot"])]
        ax.plot(sp[0], sp[1], marker="*", ms=22, color="gold", mec="k", mew=1.2, zorder=10)
        found = int(r["hit_visit"]) > 0
        route = " → ".join(names[v] for v in visits)
        ax.set_title(f"sample {t}: {route}" + ("" if found else " (not found)"), fontsize=11)
        ax.set_xlabel("x (m)", fontsize=10)
        ax.set_ylabel("y (m)", fontsize=10)
        ax.tick_params(labelsize=9)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles = [plt.Line2D([], [], color=VISIT_COLORS[j], lw=3.2, label=f"visit {j + 1}")
               for j in range(min(s["n_rooms"], len(VISIT_COLORS)))]
    handles.append(plt.Line2D([], [], marker="*", ms=16, color="gold", mec="k", ls="",
                              label="the user"))
    handles.append(plt.Line2D([], [], marker="o", ms=9, color="tab:blue", mec="k", ls="",
                              label="robot station"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles), fontsize=11,
               frameon=False, bbox_to_anchor=(0.5, -0.02))
    fig.suptitle(f"{kf['arm']}, ordering {kf['ordering']}: the robot's visits at samples "
                 f"{', '.join(map(str, steps))}", fontsize=12)
    fig.tight_layout(rect=(0, 0.04, 1, 0.97))
    return save(fig, out, dpi)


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


def fig_rooms(run, out, dpi=DEFAULT_DPI) -> str:
    """First-hit rate (per step, %) after 20 / 60 / 120 samples vs the number of rooms.

    One panel per step; per arm the pooled mean over homes x orderings of the given room
    count with its 95 % hierarchical-bootstrap interval (homes, then orderings); the random
    guess 1/R as a dashed line. Returns the written file's path.
    """
    plt = pyplot()
    s = run["summary"]
    steps = s["headline_steps"]
    by = run["steps_by_rooms"]
    rooms = sorted(by)
    arms = [a["name"] for a in s["config"]["arms"]]
    width_in = 3.6 * len(steps) + 0.8
    fig, axes = plt.subplots(1, len(steps), figsize=(width_in, 3.6), sharey=True,
                             squeeze=False)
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
        percent_axis(ax)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("first-hit rate (per step)")
    counts = ", ".join(f"{r}: {s['n_layouts_by_rooms'][str(r)]}" for r in rooms)
    fig.suptitle(f"First hit vs number of rooms: {s['n_layouts']} random homes ({counts}) x "
                 f"{s['orderings']} orderings", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="upper right")  # first panel: its right side is lowest
    _caption(fig, bands_caption(s, arms).replace("Bands:", "Bars:"), width_in)
    return save(fig, out, dpi)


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


#: Figures of a single-scene run: file stem -> (function, the run's parts it needs).
FIGURES = {
    "fig_4_5_wrong_visits": (fig_wrong_visits, ("blocks",)),
    "fig_4_7_mics": (fig_mics, ()),
    "fig_4_8_models": (fig_models, ()),
    "fig_4_4_keyframes": (fig_keyframes, ("visits",)),
}

#: Figures of a multi-layout run (``jaxssl.eval.multi``).
LAYOUT_FIGURES = {
    "fig_rooms_first_hit": (fig_rooms, ()),
    "fig_4_8_models": (fig_models, ()),
}

_SOURCE = {"blocks": "wrong_visits_blocks.csv", "visits": "visits.csv"}


def _figures_of(run) -> dict:
    return LAYOUT_FIGURES if run["summary"].get("kind") == "layouts" else FIGURES


def skipped(run) -> dict:
    """The figures of a run (a :func:`load_run` dict) that its folder cannot give.

    Returns:
      ``{file stem: reason}``, e.g. ``{'fig_4_5_wrong_visits': 'no wrong_visits_blocks.csv
      in RUN'}``; empty when every figure can be drawn.
    """
    out = {}
    for stem, (_, needs) in _figures_of(run).items():
        for part in needs:
            if not run[part]:
                out[stem] = f"no {_SOURCE[part]} in {run['dir']}"
                break
    return out


def _load(run_dirs):
    if isinstance(run_dirs, (str, Path)):
        return load_run(run_dirs)
    runs = [load_run(d) for d in run_dirs]
    if not runs:
        raise ValueError("run_dirs: need at least one run folder")
    return runs[0] if len(runs) == 1 else merge_runs(runs)


def draw_all(run_dirs, *, scene=None, out_dir=None, fmt: str = "png",
             dpi: float = DEFAULT_DPI) -> dict:
    """Draw every figure and the table of a run into ``out_dir`` (default ``RUN/figures``).

    Args:
      run_dirs: a run folder, or several multi-layout run folders of the same homes and
        orderings (other arms), merged into one figure set (:func:`merge_runs`).
      scene: the run's ``Scene`` for the keyframes (default: :func:`run_scene`).
      out_dir: output folder (default: the first run's ``figures/``).
      fmt: ``'png'``, ``'pdf'`` or ``'svg'``.
      dpi: resolution of raster output.

    Returns:
      ``{file name: path}`` of what was written. Figures whose input is missing from the
      folder are not drawn (:func:`skipped` says which and why).
    """
    if fmt not in FORMATS:
        raise ValueError(f"fmt: expected one of {FORMATS}, got {fmt!r}")
    run = _load(run_dirs)
    out_dir = Path(out_dir) if out_dir is not None else Path(run["dir"]) / "figures"
    out_dir.mkdir(parents=True, exist_ok=True)
    miss = skipped(run)
    done = {}
    for stem, (fn, _) in _figures_of(run).items():
        if stem in miss:
            continue
        name = f"{stem}.{fmt}"
        if fn is fig_keyframes:
            done[name] = fn(run, out_dir / name, scene=scene, dpi=dpi)
        else:
            done[name] = fn(run, out_dir / name, dpi=dpi)
    table = out_dir / "table.md"
    layouts = run["summary"].get("kind") == "layouts"
    table.write_text(rooms_table(run["summary"]) if layouts else hit_table(run))
    done["table.md"] = str(table)
    return done
