"""Results of a cocktail-party run: ``summary.json``, CSV files and figures.

``summary.json`` has ``arms[name] = {success, distance_m, si_sdr_db, path_m}``, each
``{mean, low, high}`` (95 % percentile bootstrap over episodes), plus the DoA accuracy of
both MUSIC variants, the keyword-speaker identification rate and the paper's Table 4 / 6.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from jaxssl import cache
from jaxssl.eval import bootstrap_ci
from jaxssl.experiments.cocktail_party.episode import ARMS

__all__ = ["PAPER", "summarize", "write_outputs"]

#: The paper's Table 4 (success, distance in m) and Table 6 (WER) rows by arm.
PAPER = {
    "sevd_random": {"success": 0.24, "distance_m": 2.34},
    "sevd_high": {"success": 0.40, "distance_m": 2.02},
    "gsvd_random": {"success": 0.28, "distance_m": 2.28},
    "gsvd_high": {"success": 0.42, "distance_m": 1.96},
    "seldnet": {"success": 0.62, "distance_m": 1.68},
    "id_motion": {"success": 0.82, "distance_m": 1.28, "wer": 0.18},
    "id_straight": {"wer": 0.32},
}
_METRICS = ("success", "distance_m", "si_sdr_db", "path_m")


def _ci(values, n_boot, seed):
    iv = bootstrap_ci(np.asarray(values, float), n_boot=n_boot, seed=seed)
    return {"mean": float(iv.mean), "low": float(iv.low), "high": float(iv.high)}


def summarize(results: dict, *, n_boot: int, seed: int) -> dict:
    """The summary dict of concatenated per-episode ``results`` (see :func:`write_outputs`)."""
    arms = {}
    for arm in ARMS:
        arms[arm] = {m: _ci(results[arm][m], n_boot, seed) for m in _METRICS}
        arms[arm]["locked_target"] = float(np.mean(results[arm]["locked_is_target"]))
    diff = results["id_motion"]["si_sdr_db"] - results["id_straight"]["si_sdr_db"]
    doa = {}
    for meth in ("sevd", "gsvd"):
        e = results["doa"][meth]
        doa[meth] = {"recall_10deg": float(np.mean(e <= 10.0)),
                     "all_talkers_10deg": float(np.mean(np.all(e <= 10.0, axis=1))),
                     "median_error_deg": float(np.median(e)),
                     "tv_peak": float(np.mean(results["doa"][f"{meth}_tv"]))}
    return {"episodes": int(len(results["who_correct"])), "arms": arms,
            "motion_minus_straight_si_sdr_db": _ci(diff, n_boot, seed),
            "doa": doa, "keyword_speaker_id": float(np.mean(results["who_correct"])),
            "paper": PAPER}


def write_outputs(out: Path, results: dict, summary: dict, meta: dict, *,
                  n_examples: int = 2) -> list[Path]:
    """Write ``summary.json``, ``episodes.csv``, ``doa.csv`` and the figures to ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    files = []
    p = out / "summary.json"
    p.write_text(json.dumps({**meta, **summary}, indent=2) + "\n")
    files.append(p)
    p = out / "episodes.csv"
    with p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "arm", "success", "distance_m", "si_sdr_db", "path_m",
                    "locked", "target", "reached", "final_x", "final_y", "final_heading"])
        for arm in ARMS:
            r = results[arm]
            for i, ep in enumerate(results["episode"]):
                w.writerow([int(ep), arm, int(r["success"][i]), f"{r['distance_m'][i]:.3f}",
                            f"{r['si_sdr_db'][i]:.2f}", f"{r['path_m'][i]:.3f}",
                            int(r["locked"][i]), int(results["target"][i]),
                            int(r["reached"][i]),
                            *(f"{v:.3f}" for v in r["final"][i])])
    files.append(p)
    p = out / "doa.csv"
    with p.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "talker", "sevd_error_deg", "gsvd_error_deg"])
        for i, ep in enumerate(results["episode"]):
            for t in range(results["doa"]["sevd"].shape[1]):
                w.writerow([int(ep), t, f"{results['doa']['sevd'][i, t]:.1f}",
                            f"{results['doa']['gsvd'][i, t]:.1f}"])
    files.append(p)
    files += _figures(out, results, summary, meta, n_examples)
    return files


def _figures(out, results, summary, meta, n_examples):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    x = np.arange(len(ARMS))
    for ax, m, lab in ((axes[0], "success", "success rate"),
                       (axes[1], "distance_m", "final distance to target (m)")):
        s = summary["arms"]
        mean = np.array([s[a][m]["mean"] for a in ARMS])
        err = np.array([[mean[i] - s[a][m]["low"], s[a][m]["high"] - mean[i]]
                        for i, a in enumerate(ARMS)]).T
        ax.bar(x, mean, yerr=err, color="tab:blue", alpha=0.8, capsize=3,
               label=f"simulation ({summary['episodes']} episodes, 95 % CI)")
        pap = [PAPER.get(a, {}).get(m, np.nan) for a in ARMS]
        ax.plot(x, pap, "k_", markersize=18, mew=2, label="paper (Table 4)")
        ax.set_xticks(x, [a.replace("_", "\n") for a in ARMS], fontsize=8)
        ax.set_ylabel(lab)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"Locating the talker of interest ({meta.get('name', '')})", fontsize=10)
    fig.tight_layout()
    p = out / "table4.png"
    cache.save_figure(fig, p, dpi=120)
    plt.close(fig)
    files.append(p)

    fig, ax = plt.subplots(figsize=(4.5, 3.6))
    d = [results["id_straight"]["si_sdr_db"], results["id_motion"]["si_sdr_db"]]
    ax.boxplot(d, showfliers=False)
    ax.set_xticks([1, 2], ["straight to target", "motion module"])
    ax.set_ylabel("SI-SDR of the beam on the target (dB)")
    diff = summary["motion_minus_straight_si_sdr_db"]
    ax.set_title(f"motion - straight: {diff['mean']:+.2f} dB "
                 f"[{diff['low']:+.2f}, {diff['high']:+.2f}]", fontsize=9)
    fig.tight_layout()
    p = out / "si_sdr.png"
    cache.save_figure(fig, p, dpi=120)
    plt.close(fig)
    files.append(p)

    ex = results.get("examples", [])[:n_examples]
    if ex:
        fig, axes = plt.subplots(1, len(ex), figsize=(4.2 * len(ex), 4.2), squeeze=False)
        for ax, e in zip(axes[0], ex, strict=False):
            size = meta["room_size"]
            ax.add_patch(plt.Rectangle((0, 0), size[0], size[1], fill=False))
            for j, t in enumerate(e["talkers"]):
                ax.plot(*t, "o", ms=12, color="gold" if j == e["target"] else "tab:red")
            ax.plot(*e["tv"], "s", ms=9, color="gray")
            for arm, sty in (("id_motion", "-"), ("id_straight", "--")):
                tr = np.vstack([e["start"][None, :2], e["trail"][arm]])
                ax.plot(tr[:, 0], tr[:, 1], sty, color="tab:blue", label=arm)
            ax.plot(*e["start"][:2], "k^")
            ax.set_aspect("equal")
            ax.set_xlim(0, size[0])
            ax.set_ylim(0, size[1])
            ax.set_title(f"episode {e['episode']}", fontsize=9)
        axes[0][0].legend(fontsize=7)
        fig.tight_layout()
        p = out / "trajectories.png"
        cache.save_figure(fig, p, dpi=120)
        plt.close(fig)
        files.append(p)
    return files
