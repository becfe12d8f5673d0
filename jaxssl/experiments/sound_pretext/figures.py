"""Figures of the sound-as-pretext run, after Figs. 4-6 of the paper.

``fig6_summary.png``: per arm, MAE_xy and MAE_d bars and R2 of x, y, d with
their seed intervals; ``fig4_scatter.png``: ground truth against predictions
of B, SaP and UB for x, y, d, and a stretch of test time; ``fig5_frames.png``:
ten test frames with the SaP prediction (green cross) and the truth (blue
circle).

References: M. Nava et al., IEEE RA-L 7(2), 2022, Figs. 4-6.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxssl import cache

__all__ = ["draw_all", "fig6_summary", "fig4_scatter", "fig5_frames"]


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def fig6_summary(summary: dict, path: Path) -> Path:
    """Bars of the MAEs and markers of the R2 values (mean, 95 % seed interval) per arm."""
    plt = _plt()
    arms = list(summary["arms"])
    y = np.arange(len(arms))[::-1]
    fig, ax = plt.subplots(1, 3, figsize=(12, 0.35 * len(arms) + 1.5), sharey=True)
    for k, (m, unit) in enumerate((("MAE_xy", "px"), ("MAE_d", "cm"))):
        v = np.array([[summary["arms"][a][m][s] for s in ("mean", "low", "high")] for a in arms])
        ax[k].barh(y, v[:, 0], xerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]], color="0.6")
        ax[k].set_xlabel(f"{m} [{unit}]")
    for m, mk, c in (("R2_x", ">", "C0"), ("R2_y", "^", "C1"), ("R2_d", "o", "C2")):
        v = np.array([[summary["arms"][a][m][s] for s in ("mean", "low", "high")] for a in arms])
        ax[2].errorbar(np.clip(v[:, 0], -100, 100), y, xerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]],
                       fmt=mk, color=c, label=m.replace("R2_", ""), capsize=2)
    ax[2].axvline(0, color="k", lw=0.5)
    ax[2].set_xlim(-100, 100)
    ax[2].set_xlabel("R$^2$ [%]")
    ax[2].legend(loc="lower left", fontsize=8)
    ax[0].set_yticks(y, arms)
    fig.suptitle(f"test set, {summary['seeds']} seeds, 95 % intervals")
    fig.tight_layout()
    cache.save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def fig4_scatter(truth, preds: dict, time, path: Path, arms=("B", "SaP", "UB")) -> Path:
    """Truth vs prediction (seed 0) per arm and variable, and 35 s of the test time line."""
    plt = _plt()
    arms = [a for a in arms if a in preds]
    names = (("x [px]", 1.0), ("y [px]", 1.0), ("d [m]", 1.0))
    fig, ax = plt.subplots(3, len(arms) + 1, figsize=(3 * len(arms) + 6, 8),
                           gridspec_kw={"width_ratios": [1] * len(arms) + [2]}, squeeze=False)
    span = time - time[0] <= 35.0
    for r, (lab, _) in enumerate(names):
        lo, hi = float(truth[:, r].min()), float(truth[:, r].max())
        for c, a in enumerate(arms):
            ax[r, c].plot(truth[:, r], preds[a][0][:, r], ".", ms=2, alpha=0.5)
            ax[r, c].plot([lo, hi], [lo, hi], "k-", lw=0.7)
            ax[r, c].set_title(f"{a}: {lab}", fontsize=9)
        ax[r, -1].plot(time[span] - time[0], truth[span, r], "k-", lw=1.2, label="truth")
        for a in arms:
            ax[r, -1].plot(time[span] - time[0], preds[a][0][span, r], lw=0.8, label=a)
        ax[r, -1].set_ylabel(lab)
    ax[0, -1].legend(fontsize=7, ncol=4)
    ax[-1, -1].set_xlabel("test time [s] (frames with the quadrotor in view)")
    fig.tight_layout()
    cache.save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def fig5_frames(images, truth, pred, path: Path, n: int = 10) -> Path:
    """``n`` evenly spaced test frames with the prediction (green x) and truth (blue o)."""
    plt = _plt()
    idx = np.linspace(0, len(images) - 1, n).astype(int)
    fig, ax = plt.subplots(2, (n + 1) // 2, figsize=(2.6 * ((n + 1) // 2), 4))
    for a, i in zip(ax.flat, idx, strict=False):
        a.imshow(images[i])
        a.plot(truth[i, 0] - 0.5, truth[i, 1] - 0.5, "o", mfc="none", mec="b", ms=9)
        a.plot(pred[i, 0] - 0.5, pred[i, 1] - 0.5, "x", color="lime", ms=8, mew=2)
        a.set_title(f"d {truth[i, 2]:.2f} m, pred {pred[i, 2]:.2f}", fontsize=8)
        a.axis("off")
    fig.tight_layout()
    cache.save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def draw_all(out: Path, data, preds: dict, summary: dict) -> list[Path]:
    """All three figures into ``out``; returns their paths."""
    from jaxssl.experiments.sound_pretext.dataset import SPLITS

    out = Path(out)
    test = np.flatnonzero(data.split == SPLITS["Q"])
    truth = data.pos[test]
    paths = [fig6_summary(summary, out / "fig6_summary.png"),
             fig4_scatter(truth, preds, data.time[test], out / "fig4_scatter.png")]
    best = "SaP" if "SaP" in preds else next(iter(preds))
    paths.append(fig5_frames(data.images[test], truth, preds[best][0], out / "fig5_frames.png"))
    return paths
