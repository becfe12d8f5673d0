"""Distance-transform room segmentation (Bormann et al. 2016)."""

from __future__ import annotations

import numpy as np

from jaxssl._checks import check_array, check_positive

__all__ = ["segment_rooms", "label_iou"]


def segment_rooms(free_mask, resolution: float, *, min_area: float = 2.0,
                  max_area: float = 200.0, thresholds=(0.1, 3.0, 0.05),
                  obstacle_area: float = 0.25) -> np.ndarray:
    """Segment a free-space mask into rooms by thresholding its distance transform.

    Obstacles (non-free blobs enclosed by free space) smaller than ``obstacle_area`` m^2,
    e.g. pillars, table legs and scan noise, are ignored by the distance transform
    (Bormann et al. likewise clean the map before segmenting). For each threshold ``t`` of the sweep, the cells farther than ``t`` metres from any
    non-free cell split into connected components; a component is a valid room seed when
    its area lies in ``[min_area, max_area]`` m^2. The threshold with the most valid seeds
    wins (ties go to the larger threshold, as the sweep in ipa_room_segmentation runs from
    high to low and keeps strict improvements). The seeds are then grown back over the
    free space along decreasing distance (watershed), so every free cell connected to a
    seed gets that seed's room.

    Rooms are numbered by their centroid: sorted by centroid row, then column, in the
    grid convention (row index grows with y).

    Args:
      free_mask: bool ``[H, W]`` free cells.
      resolution: cell size in metres.
      min_area, max_area: valid seed area range, m^2.
      thresholds: ``(start, stop, step)`` of the distance threshold sweep, metres.
      obstacle_area: enclosed obstacles below this area (m^2) are ignored when seeding.

    Returns:
      int32 ``[H, W]`` labels: 0 = not a room (walls, unknown, free cells no seed
      reaches), ``1..n`` = rooms.

    References: R. Bormann, F. Jordan, W. Li, J. Hampp, M. Haegele, "Room Segmentation:
    Survey, Implementation, and Analysis", ICRA 2016 (distance segmentation of
    ipa_room_segmentation); scipy.ndimage ``distance_transform_edt``, scikit-image
    ``segmentation.watershed``.
    """
    from scipy import ndimage
    from skimage.segmentation import watershed

    free = check_array("free_mask", np.asarray(free_mask), ndim=2).astype(bool)
    res = check_positive("resolution", float(resolution))
    check_positive("min_area", float(min_area))
    check_positive("max_area", float(max_area))
    if max_area < min_area:
        raise ValueError(f"max_area: must be >= min_area ({min_area}), got {max_area}")
    if len(thresholds) != 3:
        raise ValueError(f"thresholds: expected (start, stop, step), got {thresholds!r}")
    t0, t1, dt = (float(v) for v in thresholds)
    check_positive("thresholds step", dt)
    if not free.any():
        return np.zeros(free.shape, dtype=np.int32)
    from skimage.morphology import remove_small_holes

    check_positive("obstacle_area", float(obstacle_area), allow_zero=True)
    n_cells = int(np.floor(float(obstacle_area) / (res * res)))
    if n_cells > 0:
        try:
            clean = remove_small_holes(free, max_size=n_cells)
        except TypeError:  # scikit-image < 0.26
            clean = remove_small_holes(free, area_threshold=n_cells + 1)
    else:
        clean = free
    padded = np.pad(clean, 1, constant_values=False)
    dist = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * res
    cell_area = res * res
    structure = np.ones((3, 3), dtype=bool)
    best = None
    best_count = 0
    levels = np.arange(t0, t1 + 0.5 * dt, dt)
    for t in levels[::-1]:
        lab, n = ndimage.label(dist > t, structure=structure)
        if n == 0:
            continue
        area = np.bincount(lab.ravel(), minlength=n + 1)[1:] * cell_area
        valid = np.nonzero((area >= min_area) & (area <= max_area))[0] + 1
        if len(valid) > best_count:
            best_count = len(valid)
            keep = np.zeros(n + 1, dtype=np.int32)
            keep[valid] = np.arange(1, len(valid) + 1)
            best = keep[lab]
    if best is None:
        return np.zeros(free.shape, dtype=np.int32)
    grown = watershed(-dist, markers=best, mask=free, connectivity=1).astype(np.int32)
    return _renumber_by_centroid(grown)


def _renumber_by_centroid(labels: np.ndarray) -> np.ndarray:
    n = int(labels.max())
    if n == 0:
        return labels.astype(np.int32)
    ys, xs = np.indices(labels.shape)
    cnt = np.bincount(labels.ravel(), minlength=n + 1).astype(np.float64)
    cy = np.bincount(labels.ravel(), weights=ys.ravel(), minlength=n + 1) / np.maximum(cnt, 1)
    cx = np.bincount(labels.ravel(), weights=xs.ravel(), minlength=n + 1) / np.maximum(cnt, 1)
    present = np.nonzero(cnt[1:] > 0)[0] + 1
    order = present[np.lexsort((cx[present], cy[present]))]
    remap = np.zeros(n + 1, dtype=np.int32)
    remap[order] = np.arange(1, len(order) + 1)
    return remap[labels]


def label_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float64 ``[n_a, n_b]`` IoU between the rooms of two label images (0 = background).

    Row ``i`` is room ``i + 1`` of ``a``, column ``j`` room ``j + 1`` of ``b``.
    """
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"b: expected shape {a.shape}, got {b.shape}")
    na, nb = int(a.max()), int(b.max())
    joint = np.bincount((a.astype(np.int64) * (nb + 1) + b).ravel(),
                        minlength=(na + 1) * (nb + 1)).reshape(na + 1, nb + 1)
    inter = joint[1:, 1:].astype(np.float64)
    area_a = joint[1:, :].sum(axis=1)[:, None]
    area_b = joint[:, 1:].sum(axis=0)[None, :]
    return inter / np.maximum(area_a + area_b - inter, 1)
