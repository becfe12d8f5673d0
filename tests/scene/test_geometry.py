"""Geometry kernels: travel distances, shortest paths, the geometry feature, rasterize,
the acoustic polygon."""

import math

import numpy as np
import pytest

from jaxssl.scene import (
    Occupancy,
    geometry_feature,
    rasterize,
    shortest_path,
    travel_distances,
)


def _corridor(length_cells=240, width_cells=20, res=0.05):
    """A straight corridor along x, walls of one cell around it."""
    free = np.zeros((width_cells + 2, length_cells + 2), dtype=bool)
    free[1:-1, 1:-1] = True
    return Occupancy(free=free, resolution=res, origin=(0.0, 0.0),
                     known=np.ones_like(free))


# ----------------------------------------------------------------------------- travel
def test_travel_distances_hand_computed(test_home):
    occ = test_home.plan.occupancy
    a = (1.0, 4.25)           # hallway
    b = (9.0, 4.25)           # hallway, straight line
    c = (2.5, 1.5)            # living room: around the left jamb of the door at x 2.05..2.95
    d = (8.0, 1.5)            # kitchen: around the left jamb of the door at x 7.55..8.45
    dist = travel_distances(occ, [a, b, c, d])
    jamb_l = (2.05, 3.55)     # corner of the living-room door on the hallway side
    jamb_k = (7.55, 3.55)
    expect_ab = 8.0
    expect_ac = math.dist(a, jamb_l) + math.dist(jamb_l, c)
    expect_ad = math.dist(a, jamb_k) + math.dist(jamb_k, d)
    cell = occ.resolution
    assert dist[0, 1] == pytest.approx(expect_ab, abs=cell)
    assert dist[0, 2] == pytest.approx(expect_ac, abs=cell)
    assert dist[0, 3] == pytest.approx(expect_ad, abs=cell)
    # c -> d: up through one door, along the hallway, down through the other
    expect_cd = math.dist(c, (2.95, 3.45)) + math.dist((2.95, 3.45), (2.95, 3.55)) \
        + math.dist((2.95, 3.55), (7.55, 3.55)) + math.dist((7.55, 3.55), (7.55, 3.45)) \
        + math.dist((7.55, 3.45), d)
    assert dist[2, 3] == pytest.approx(expect_cd, abs=cell)
    np.testing.assert_array_equal(dist, dist.T)
    np.testing.assert_array_equal(np.diag(dist), 0.0)


def _grid_graph(occ):
    """Independent reference: the 8-connected free-cell graph as a scipy sparse matrix."""
    from scipy.sparse import coo_matrix

    h, w = occ.shape
    idx = np.arange(h * w).reshape(h, w)
    ys, xs = np.nonzero(occ.free)
    rows, cols, vals = [], [], []
    for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        ny, nx = ys + dy, xs + dx
        ok = (ny >= 0) & (ny < h) & (nx >= 0) & (nx < w)
        ok[ok] = occ.free[ny[ok], nx[ok]]
        rows.append(idx[ys[ok], xs[ok]])
        cols.append(idx[ny[ok], nx[ok]])
        vals.append(np.full(ok.sum(), math.hypot(dy, dx) * occ.resolution))
    g = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(h * w, h * w)).tocsr()
    return g, idx


def test_travel_bounded_by_grid_dijkstra(test_home):
    """Taut lengths lie between the straight-line distance and the 8-connected Dijkstra
    length of an independent scipy.sparse.csgraph graph."""
    from scipy.sparse.csgraph import dijkstra

    occ = test_home.plan.occupancy
    pts = np.concatenate([np.asarray(test_home.station)[None, :2], test_home.viewpoints[:, :2]])
    ours = travel_distances(occ, pts)
    g, idx = _grid_graph(occ)
    cells = occ.cell_of(pts)
    ref = dijkstra(g, directed=False, indices=idx[cells[:, 0], cells[:, 1]])
    ref = ref[:, idx[cells[:, 0], cells[:, 1]]]
    euclid = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    assert np.all(ours <= ref + 2 * occ.resolution)
    assert np.all(ours >= euclid - 1e-9)
    np.testing.assert_allclose(test_home.travel, ours)


def test_geodesic_distance_matches_csgraph(test_home):
    """The geodesic map behind the geometry feature equals scipy's Dijkstra exactly."""
    from scipy.sparse.csgraph import dijkstra

    from jaxssl.scene import geodesic_distance

    occ = test_home.plan.occupancy
    xy = test_home.station[:2]
    ours = geodesic_distance(occ, xy)
    g, idx = _grid_graph(occ)
    c = occ.cell_of(xy)
    ref = dijkstra(g, directed=False, indices=idx[c[0], c[1]]).reshape(occ.shape)
    ref = np.where(occ.free, ref, np.inf)
    np.testing.assert_allclose(ours, ref, rtol=1e-12)
    # and the feature's diffusion map is exp(-d / 1.45) of it, cropped to the map
    _, m = geometry_feature(occ, xy, return_map=True)
    sy, sx = np.nonzero(occ.known_mask())
    crop = ref[sy.min():sy.max() + 1, sx.min():sx.max() + 1]
    np.testing.assert_allclose(m, np.where(np.isfinite(crop), np.exp(-crop / 1.45), 0.0),
                               rtol=1e-12)


def test_unreachable_is_inf_and_bad_waypoint():
    free = np.zeros((10, 21), dtype=bool)
    free[1:9, 1:10] = True
    free[1:9, 11:20] = True  # a separate room, no door
    occ = Occupancy(free=free, resolution=0.1, origin=(0.0, 0.0))
    d = travel_distances(occ, [(0.25, 0.45), (0.85, 0.45), (1.55, 0.45)])
    assert d[0, 1] == pytest.approx(0.6)
    assert np.isinf(d[0, 2]) and np.isinf(d[2, 0]) and np.isinf(d[1, 2])
    assert shortest_path(occ, (0.25, 0.45), (1.55, 0.45)).shape == (0, 2)
    with pytest.raises(ValueError, match=r"waypoints\[1\].*not in free space"):
        travel_distances(occ, [(0.25, 0.45), (1.05, 0.45)])


def test_shortest_path_endpoints_and_length(test_home):
    occ = test_home.plan.occupancy
    p = shortest_path(occ, (1.0, 4.25), (2.5, 1.5))
    np.testing.assert_array_equal(p[0], [1.0, 4.25])
    np.testing.assert_array_equal(p[-1], [2.5, 1.5])
    assert np.all(occ.is_free(p))
    length = np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))
    assert length == pytest.approx(travel_distances(occ, [p[0], p[-1]])[0, 1])


# ------------------------------------------------------------------- geometry feature
def test_geometry_feature_on_a_corridor():
    occ = _corridor()
    robot = (0.3, 0.55)
    g, m = geometry_feature(occ, robot, return_map=True)
    assert g.shape == (132,) and g.dtype == np.float32
    assert g.min() >= 0.0 and g.max() <= 1.0
    grid = g.reshape(12, 11)
    # robot's pooled cell is the maximum
    h, w = occ.shape
    ry = int(occ.cell_of(robot)[0] * 12 / h)
    rx = int(occ.cell_of(robot)[1] * 11 / w)
    assert np.unravel_index(np.argmax(grid), grid.shape) == (ry, rx)
    # along the corridor, column means never increase away from the robot
    col = grid.sum(axis=0)
    assert np.all(np.diff(col) <= 1e-7)
    # known answer: exp(-d / 1.45) along the corridor axis, 1 at the robot
    c = occ.cell_of(robot)
    assert m[c[0], c[1]] == 1.0
    for k in (1, 10, 100):
        assert m[c[0], c[1] + k] == pytest.approx(math.exp(-k * 0.05 / 1.45), rel=1e-12)
    # zero in walls
    assert np.all(m[~occ.free] == 0.0)


def test_geometry_feature_zero_outside_free_space(test_home):
    occ = test_home.plan.occupancy
    g, m = geometry_feature(occ, test_home.station[:2], return_map=True)
    sy, sx = np.nonzero(occ.known_mask())
    crop = occ.free[sy.min():sy.max() + 1, sx.min():sx.max() + 1]
    assert m.shape == crop.shape
    assert np.all(m[~crop] == 0.0) and np.all(m[crop] > 0.0)
    # pooled blocks that hold no free cell are exactly 0
    from jaxssl.scene.grid import _adaptive_mean_pool

    frac = _adaptive_mean_pool(crop.astype(float), (12, 11)).reshape(-1)
    assert np.all(g[frac == 0] == 0.0) and np.all(g[frac > 0] > 0.0)
    np.testing.assert_allclose(_adaptive_mean_pool(m, (12, 11)).reshape(-1), g, rtol=1e-6)
    assert test_home.geometry.shape == (132,)
    np.testing.assert_array_equal(test_home.geometry, g)


def test_geometry_feature_random_ring_factor():
    occ = _corridor(60, 8)
    robot = (0.1, 0.25)
    a, ma = geometry_feature(occ, robot, rng=3, shape=(2, 11), return_map=True)
    b = geometry_feature(occ, robot, rng=3, shape=(2, 11))
    np.testing.assert_array_equal(a, b)
    c = occ.cell_of(robot)
    row = ma[c[0], c[1]:c[1] + 50]
    ratio = row[1:] / row[:-1]
    assert np.all(ratio >= 0.94 - 1e-12) and np.all(ratio <= 0.996 + 1e-12)
    assert not np.array_equal(a, geometry_feature(occ, robot, rng=4, shape=(2, 11)))


def test_geometry_feature_validation():
    occ = _corridor(60, 8)
    with pytest.raises(ValueError, match="robot_xy"):
        geometry_feature(occ, (-1.0, 0.2))
    with pytest.raises(ValueError, match="shape"):
        geometry_feature(occ, (0.1, 0.25), shape=(100, 11))


# -------------------------------------------------------------------- rasterize, polygon
def test_rasterize(test_home):
    plan = test_home.plan
    occ = rasterize(plan, 0.1)
    assert occ.resolution == 0.1
    # cell centres in the hallway free, in walls not, in the door free, in furniture not
    assert occ.is_free((5.0, 4.2)) and not occ.is_free((5.0, 3.5))
    assert occ.is_free((2.5, 3.5)) and not occ.is_free((9.0, 7.0))
    # free area = room interiors + door openings - furniture
    res = plan.occupancy.resolution
    t = plan.wall_thickness
    interiors = (10 - t) * (1.5 - t) + (6 - t) * (3.5 - t) + (4 - t) * (3.5 - t) + \
        (7 - t) * (3 - t)
    doors = (0.9 + 0.9 + 1.0) * t
    furniture = (9.9 - 8.0) * (7.9 - 6.4)
    area = plan.occupancy.free.sum() * res * res
    assert area == pytest.approx(interiors + doors - furniture, rel=0.01)
    assert plan.labels.max() == 4 and plan.labels[~plan.occupancy.free].max() == 0


def test_acoustic_polygon(test_home):
    from shapely.geometry import Point, Polygon

    corners, wall_room = test_home.plan.acoustic_polygon(40)
    assert corners.shape == (28, 2) and wall_room.shape == (28,)
    poly = Polygon(corners)
    assert poly.is_valid and poly.exterior.is_ccw
    t = test_home.plan.wall_thickness
    free_area = test_home.plan.free_space.area
    assert poly.area == pytest.approx(free_area, rel=1e-9)  # no furniture, no holes
    assert all(poly.contains(Point(p)) for p in test_home.spots)
    assert poly.contains(Point(test_home.station[:2]))
    # each edge lies on the interior boundary of its room (or across a door jamb)
    for i, r in enumerate(wall_room):
        mid = (corners[i] + corners[(i + 1) % len(corners)]) / 2
        room = Polygon(test_home.plan.rooms[r].polygon)
        assert room.exterior.distance(Point(mid)) <= t / 2 + 1e-6
    assert set(wall_room) == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="max_walls"):
        test_home.plan.acoustic_polygon(20)


def test_thesis_lab_acoustic_polygon(thesis_lab):
    from shapely.geometry import Point, Polygon

    corners, wall_room = thesis_lab.acoustic_polygon()
    assert 3 <= len(corners) <= 40
    poly = Polygon(corners)
    assert poly.is_valid and poly.exterior.is_simple and poly.exterior.is_ccw
    assert all(poly.contains(Point(p)) for p in thesis_lab.spots)
    free_area = thesis_lab.plan.occupancy.free.sum() * 0.05 ** 2
    assert 0.85 * free_area < poly.area < 1.25 * free_area
    assert set(wall_room) == {0, 1, 2, 3}
    fewer, _ = thesis_lab.plan.acoustic_polygon(25)
    assert len(fewer) <= 25


def test_thesis_lab_geometry_and_travel(thesis_lab):
    occ = thesis_lab.plan.occupancy
    g = thesis_lab.geometry
    assert g.shape == (132,) and g.dtype == np.float32 and 0 <= g.min() and g.max() <= 1
    sy, sx = np.nonzero(occ.known_mask())
    h, w = sy.max() - sy.min() + 1, sx.max() - sx.min() + 1
    assert (h, w) == (311, 285)  # ~15.5 x 14.3 m crop, ~26 x 26 cells per block
    c = occ.cell_of(thesis_lab.station[:2])
    robot_block = ((c[0] - sy.min()) * 12 // h, (c[1] - sx.min()) * 11 // w)
    assert np.unravel_index(np.argmax(g.reshape(12, 11)), (12, 11)) == robot_block
    t = thesis_lab.travel
    assert t.shape == (4, 4) and np.all(np.isfinite(t))
    np.testing.assert_array_equal(t, t.T)
    euclid = np.linalg.norm(thesis_lab.waypoints[:, None] - thesis_lab.waypoints[None], axis=-1)
    assert np.all(t >= euclid - 1e-9)
    p = thesis_lab.travel_path(0, 2)
    assert np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)) == pytest.approx(t[0, 2])


def test_visit_path(test_home):
    p = test_home.visit_path([2, 0])
    np.testing.assert_array_equal(p[0], test_home.station[:2])
    np.testing.assert_array_equal(p[-1], test_home.station[:2])
    length = np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))
    t = test_home.travel
    assert length == pytest.approx(t[0, 3] + t[3, 1] + t[1, 0])
    assert np.all(test_home.plan.occupancy.is_free(p))
