"""Drawing scenes with matplotlib (used by ``jaxssl scene show`` and the paper figures)."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_scene"]


def plot_scene(scene, ax=None, *, paths=None, show_acoustic: bool = True,
               show_labels: bool = True, legend: bool = True):
    """Draw a scene: occupancy, segmented rooms in colour, walls and doors, source spots,
    the robot station with its mic array, viewpoints and travel paths.

    Args:
      scene: a ``Scene``.
      ax: matplotlib axes (default: a new figure's).
      paths: ``None`` (no paths), ``"travel"`` (the shortest paths from the station to each
        room's viewpoint), or a sequence of ``[n, 2]`` polylines in metres (e.g. a robot's
        visit paths); a dict ``{label: polyline}`` labels them in the legend.
      show_acoustic: outline the acoustic polygon (dashed).
      show_labels: write room names at the room centroids.
      legend: draw a legend.

    Returns:
      the axes.
    """
    import matplotlib.pyplot as plt

    from jaxssl.scene.grid import shortest_path

    if ax is None:
        _, ax = plt.subplots(figsize=(7, 7))
    plan = scene.plan
    occ = plan.occupancy
    known = occ.known_mask()
    base = np.where(occ.free, 1.0, np.where(known, 0.25, 0.85))
    ax.imshow(base, origin="lower", extent=occ.extent, cmap="gray", vmin=0, vmax=1,
              interpolation="nearest", zorder=0)
    labels = plan.labels
    n_rooms = len(plan.rooms)
    colors = plt.get_cmap("tab10")(np.arange(max(n_rooms, 1)) % 10)
    colors[:, 3] = 0.45
    rgba = np.zeros(labels.shape + (4,))
    for i in range(n_rooms):
        rgba[labels == i + 1] = colors[i]
    ax.imshow(rgba, origin="lower", extent=occ.extent, interpolation="nearest", zorder=1)

    if plan.kind == "polygon":
        lw = max(1.0, 40.0 * plan.wall_thickness)
        for r in plan.rooms:
            p = np.vstack([r.polygon, r.polygon[:1]])
            ax.plot(p[:, 0], p[:, 1], color="0.15", lw=lw, solid_capstyle="butt", zorder=2)
        for d in plan.doors:
            ax.plot([d.p0[0], d.p1[0]], [d.p0[1], d.p1[1]], color="white", lw=lw + 1,
                    solid_capstyle="butt", zorder=3)
            ax.plot([d.p0[0], d.p1[0]], [d.p0[1], d.p1[1]], color="tab:brown", lw=1.0,
                    ls=":", zorder=3)
        for f in plan.furniture:
            x0, y0, x1, y1 = f.box
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fc="0.55", ec="0.2",
                                       zorder=3))
    if show_acoustic:
        try:
            corners, _ = plan.acoustic_polygon(scene.acoustics.max_walls)
            c = np.vstack([corners, corners[:1]])
            ax.plot(c[:, 0], c[:, 1], ls="--", color="tab:red", lw=0.8, zorder=4,
                    label=f"acoustic polygon ({len(corners)} walls)")
        except ValueError:
            pass
    if show_labels:
        ys, xs = np.indices(labels.shape)
        for i, r in enumerate(plan.rooms):
            m = labels == i + 1
            if m.any():
                xy = occ.xy_of(np.array([ys[m].mean(), xs[m].mean()]))
                ax.text(xy[0], xy[1], r.name, ha="center", va="center", fontsize=9,
                        weight="bold", color="0.1", zorder=6,
                        bbox=dict(fc="white", alpha=0.6, lw=0, pad=1))

    # travel paths
    if isinstance(paths, str):
        if paths != "travel":
            raise ValueError(f"paths: expected None, 'travel' or polylines, got {paths!r}")
        lines = [(f"to {n}", shortest_path(occ, scene.station[:2], v[:2]))
                 for n, v in zip(scene.room_names, scene.viewpoints, strict=True)]
    elif isinstance(paths, dict):
        lines = list(paths.items())
    elif paths is None:
        lines = []
    else:
        lines = [(None, p) for p in paths]
    first = True
    for lab, p in lines:
        p = np.asarray(p, dtype=np.float64).reshape(-1, 2)
        if len(p) < 2:
            continue
        ax.plot(p[:, 0], p[:, 1], "-", lw=1.5, zorder=5, alpha=0.9,
                label=lab if lab is not None else ("path" if first else None))
        first = False

    spot_colors = plt.get_cmap("tab10")(np.asarray(scene.candidate_rooms)[scene.spot_room] % 10)
    ax.scatter(scene.spots[:, 0], scene.spots[:, 1], c=spot_colors, marker="*", s=90,
               edgecolors="k", linewidths=0.5, zorder=7, label="source spots")
    for i, (x, y) in enumerate(scene.spots):
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(4, 4), fontsize=6,
                    zorder=7)
    ax.scatter(scene.viewpoints[:, 0], scene.viewpoints[:, 1], marker="s", s=30, fc="none",
               ec="k", zorder=7, label="viewpoints")
    x, y, yaw = scene.station
    mics = scene.mic_xyz()
    ax.scatter(mics[:, 0], mics[:, 1], s=4, c="tab:blue", zorder=8)
    ax.scatter([x], [y], marker="o", s=60, fc="tab:blue", ec="k", zorder=8,
               label="robot station + mics")
    ax.arrow(x, y, 0.5 * np.cos(yaw), 0.5 * np.sin(yaw), width=0.03, color="tab:blue",
             zorder=8, length_includes_head=True)
    ax.set_aspect("equal")
    free_y, free_x = np.nonzero(known)
    if len(free_x):
        lo = occ.xy_of(np.array([free_y.min(), free_x.min()])) - 0.6
        hi = occ.xy_of(np.array([free_y.max(), free_x.max()])) + 0.6
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(scene.name)
    if legend:
        ax.legend(loc="best", fontsize=7, framealpha=0.8)
    return ax
