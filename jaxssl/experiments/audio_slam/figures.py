"""Figures of an audio SLAM run: trajectories with bounding ellipses, error against time, bearings."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxssl import cache

__all__ = ["draw_figures"]

_COLORS = {"truth": "k", "dead_reckoning": "tab:red", "ekf": "tab:blue",
           "ellipsoidal": "tab:green"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _ellipse(ax, c, q, color):
    w, v = np.linalg.eigh(0.5 * (q + q.T))
    t = np.linspace(0, 2 * np.pi, 60)
    pts = c[:, None] + v @ (np.sqrt(np.maximum(w, 0))[:, None] * np.stack([np.cos(t),
                                                                           np.sin(t)]))
    ax.plot(pts[0], pts[1], color=color, lw=0.5, alpha=0.5)


def draw_figures(out, runs, pool, cfg, run_index: int = 0) -> None:
    """Write trajectories.png, error_vs_time.png and bearing_errors.png into ``out``."""
    plt = _plt()
    out = Path(out)
    i = run_index
    fig, ax = plt.subplots(figsize=(6.5, 5))
    lx, ly = cfg.room
    ax.plot([0, lx, lx, 0, 0], [0, 0, ly, ly, 0], color="0.6", lw=1)
    ax.plot(runs.speaker[i, :, 0], runs.speaker[i, :, 1], ":", color="tab:purple", lw=1,
            label="speaker")
    for m in ("truth", "dead_reckoning", "ekf", "ellipsoidal"):
        p = getattr(runs, m)[i]
        ax.plot(p[:, 0], p[:, 1], "-o", ms=2, color=_COLORS[m], lw=1, label=m)
    for k in range(runs.truth.shape[1]):
        _ellipse(ax, runs.ellipsoidal[i, k, :2], runs.ell_shape[i, k], _COLORS["ellipsoidal"])
    ax.plot(runs.landmarks[i, :, 0], runs.landmarks[i, :, 1], "k^", ms=4, label="landmarks")
    ax.plot(runs.lm_ekf[i, :, 0], runs.lm_ekf[i, :, 1], "^", mfc="none",
            color=_COLORS["ekf"], ms=5, label="EKF landmarks")
    ax.set_aspect("equal")
    pad = 1.0
    ax.set_xlim(-pad, lx + pad)
    ax.set_ylim(-pad, ly + pad)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("run 0: truth, dead reckoning, EKF, ellipsoidal (with its bounds)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    cache.save_figure(fig, out / "trajectories.png", dpi=130)
    plt.close(fig)

    truth = runs.truth
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    k = np.arange(1, truth.shape[1] + 1)
    for m in ("dead_reckoning", "ekf", "ellipsoidal"):
        est = getattr(runs, m)
        pos = np.linalg.norm(est[..., :2] - truth[..., :2], axis=-1)
        ori = np.abs((est[..., 2] - truth[..., 2] + np.pi) % (2 * np.pi) - np.pi)
        for ax, e in zip(axes, (pos, ori), strict=True):
            mu = e.mean(0)
            half = 1.96 * e.std(0, ddof=1) / np.sqrt(e.shape[0])
            ax.plot(k, mu, color=_COLORS[m], label=m)
            ax.fill_between(k, mu - half, mu + half, color=_COLORS[m], alpha=0.2)
    axes[0].set_ylabel("position error (m)")
    axes[1].set_ylabel("orientation error (rad)")
    for ax in axes:
        ax.set_xlabel("stop")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"mean over {truth.shape[0]} runs, 95 % intervals", fontsize=9)
    fig.tight_layout()
    cache.save_figure(fig, out / "error_vs_time.png", dpi=130)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.2))
    e = np.degrees(pool.error)
    ax.hist(e, bins=np.arange(-30, 31, 1.0), color="0.4")
    ax.axvline(-5, color="tab:red", ls="--", lw=1)
    ax.axvline(5, color="tab:red", ls="--", lw=1, label="paper: ~5 deg")
    ax.set_xlabel("GCC-PHAT bearing error (deg)")
    ax.set_ylabel("poses")
    ax.set_title(f"{e.size} rendered poses: mean |error| {np.abs(e).mean():.1f} deg, "
                 f"{100 * (np.abs(e) <= 5).mean():.0f} % within 5 deg", fontsize=8)
    ax.legend(fontsize=7)
    fig.tight_layout()
    cache.save_figure(fig, out / "bearing_errors.png", dpi=130)
    plt.close(fig)
