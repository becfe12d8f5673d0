"""audio_slam: EKF vs a NumPy loop, the ellipsoid's guarantee, GCC-PHAT bearings vs pyroomacoustics, the spec run."""

import json
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl import arrays, cli
from jaxssl.experiments import audio_slam as sl

SPEECH = Path(__file__).resolve().parents[2] / "scenes" / "speech"


def _np_wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _numpy_ekf(ops, n_lm):
    """A plain NumPy EKF-SLAM, written out element by element (the reference)."""
    n = 3 + 2 * n_lm
    x = np.zeros(n)
    p = np.zeros((n, n))
    p[0, 0] = p[1, 1] = p[2, 2] = 1e-6
    for op in ops:
        if op[0] == "turn":
            x[2] = _np_wrap(x[2] + op[1])
            p[2, 2] += op[2]
        elif op[0] == "drive":
            d, var = op[1], op[2]
            th = x[2]
            x[0] += d * np.cos(th)
            x[1] += d * np.sin(th)
            f = np.eye(n)
            f[0, 2] = -d * np.sin(th)
            f[1, 2] = d * np.cos(th)
            p = f @ p @ f.T
            u = np.array([np.cos(th), np.sin(th)])
            p[:2, :2] += var * np.outer(u, u)
        elif op[0] == "place":
            k, off, var = op[1], op[2], op[3]
            th = x[2]
            i = 3 + 2 * k
            x[i] = x[0] + off * np.cos(th)
            x[i + 1] = x[1] + off * np.sin(th)
            g = np.zeros((2, n))
            g[0, 0] = g[1, 1] = 1
            g[0, 2] = -off * np.sin(th)
            g[1, 2] = off * np.cos(th)
            cross = g @ p
            block = _block(g, p, i) + var * np.eye(2)
            p[i:i + 2, :] = cross
            p[:, i:i + 2] = cross.T
            p[i:i + 2, i:i + 2] = block
        else:  # bearing
            j, z, var = op[1], op[2], op[3]
            i = 3 + 2 * j
            dx, dy = x[i] - x[0], x[i + 1] - x[1]
            r2 = dx * dx + dy * dy
            h = _np_wrap(np.arctan2(dy, dx) - x[2])
            jac = np.zeros(n)
            jac[0], jac[1], jac[2] = dy / r2, -dx / r2, -1.0
            jac[i], jac[i + 1] = -dy / r2, dx / r2
            s = jac @ p @ jac + var
            k = p @ jac / s
            x = x + k * _np_wrap(z - h)
            p = p - np.outer(k, jac @ p)
            p = 0.5 * (p + p.T)
    return x, p


def _block(g, p, i):
    """``G P G^T`` with the new slot's own (still empty) rows left out."""
    q = p.copy()
    q[i:i + 2, :] = 0
    q[:, i:i + 2] = 0
    return g @ q @ g.T


def test_ekf_matches_numpy_loop(x64):
    ops = [("turn", 0.4, 1e-3), ("place", 0, 2.0, 4e-4), ("bearing", 0, 0.01, 3e-4),
           ("drive", 0.7, 1e-3), ("turn", -0.9, 1e-3), ("place", 1, 2.0, 4e-4),
           ("bearing", 0, 1.2, 3e-4), ("bearing", 1, -0.02, 3e-4), ("drive", 0.5, 2e-3),
           ("turn", 2.5, 1e-3), ("bearing", 0, 3.05, 3e-4), ("bearing", 1, 2.6, 3e-4)]
    s = sl.ekf_init(jnp.zeros(3), jnp.full(3, 1e-6), 2)
    for op in ops:
        if op[0] == "turn":
            s = sl.ekf_turn(s, op[1], op[2])
        elif op[0] == "drive":
            s = sl.ekf_drive(s, op[1], op[2])
        elif op[0] == "place":
            s = sl.ekf_place(s, op[1], op[2], op[3])
        else:
            s = sl.ekf_bearing(s, op[1], op[2], op[3], True)
    x, p = _numpy_ekf(ops, 2)
    np.testing.assert_allclose(s.mean, x, atol=1e-10)
    np.testing.assert_allclose(s.cov, p, atol=1e-10)
    # an inactive or unplaced landmark leaves the belief as it is
    t = sl.ekf_bearing(s, 1, 0.3, 1e-4, False)
    np.testing.assert_array_equal(t.mean, s.mean)
    u = sl.ekf_bearing(sl.ekf_init(jnp.zeros(3), jnp.ones(3), 2), 1, 0.3, 1e-4, True)
    np.testing.assert_array_equal(u.cov, sl.ekf_init(jnp.zeros(3), jnp.ones(3), 2).cov)


def test_outer_sum_and_strip_contain_their_sets():
    rng = np.random.default_rng(0)
    for _ in range(5):
        a = rng.normal(size=(3, 3))
        q1 = a @ a.T + 0.1 * np.eye(3)
        b = rng.normal(size=(3, 1))
        q2 = b @ b.T  # a segment (degenerate ellipsoid)
        q = np.asarray(sl.outer_sum(jnp.asarray(q1), jnp.asarray(q2)))
        u = rng.normal(size=(400, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pts = u @ np.linalg.cholesky(q1).T + rng.uniform(-1, 1, (400, 1)) * b.T
        assert np.all(np.einsum("nd,de,ne->n", pts, np.linalg.inv(q), pts) <= 1 + 1e-9)
        # strip: every point of E(0, q1) with |y - h.x| <= gamma stays inside the update
        h = rng.normal(size=3)
        gamma, y = 0.3, 0.2
        c2, q3, empty = sl.strip_update(jnp.zeros(3), jnp.asarray(q1), jnp.asarray(h), y, gamma)
        assert not bool(empty)
        inside = rng.normal(size=(4000, 3))
        inside = inside / np.linalg.norm(inside, axis=1, keepdims=True) * rng.random((4000, 1))
        inside = inside @ np.linalg.cholesky(q1).T
        keep = np.abs(y - inside @ h) <= gamma
        d = inside[keep] - np.asarray(c2)
        assert keep.sum() > 50
        assert np.all(np.einsum("nd,de,ne->n", d, np.linalg.inv(np.asarray(q3)), d) <= 1 + 1e-6)
        assert np.trace(q3) <= np.trace(q1) + 1e-9


_CFG = sl.FollowConfig(n_stops=6)


def test_follow_run_bound_contains_truth_and_vmap():
    pool = jnp.deg2rad(jnp.array([-4.0, 1.0, 3.0, 7.0]))
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    runs = jax.jit(jax.vmap(sl.follow_run, in_axes=(0, None, None)), static_argnums=2)(
        keys, pool, _CFG)
    # the noises are bounded (truncated normals), so the set-membership bound always holds
    assert bool(np.all(np.asarray(runs.contained)))
    one = jax.jit(sl.follow_run, static_argnums=2)(keys[2], pool, _CFG)
    np.testing.assert_allclose(runs.ekf[2], one.ekf, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(runs.truth[2], one.truth, rtol=1e-5, atol=1e-5)
    # each landmark sits 2 m ahead of the pose where it was placed (a few cm of placement)
    gap = np.linalg.norm(np.asarray(runs.landmarks) - np.asarray(runs.truth)[..., :2], axis=-1)
    assert np.all(np.abs(gap - 2.0) < 0.1)
    m = sl.run_metrics(jax.tree_util.tree_map(np.asarray, runs))
    assert set(m["position_error_m"]) == {"dead_reckoning", "ekf", "ellipsoidal"}
    assert np.all(m["position_error_m"]["ekf"] >= 0)


def test_bearings_match_pyroomacoustics_geometry():
    import pyroomacoustics as pra

    fs = 16000
    mics = arrays.uca(6, 0.0463, center=(3.0, 2.5, 1.0))
    rng = np.random.default_rng(0)
    sig = rng.normal(size=8000)
    pairs = arrays.mic_pairs(6)
    for az in (0.3, 2.0, -2.6):
        src = np.array([3.0 + 2.0 * np.cos(az), 2.5 + 2.0 * np.sin(az), 1.0])
        room = pra.ShoeBox([6.0, 5.0, 3.0], fs=fs, max_order=0)
        room.add_source(src, signal=sig)
        room.add_microphone_array(mics.T)
        room.simulate()
        x = room.mic_array.signals[:, 1000:7000]
        est, taus = sl.array_bearing(jnp.asarray(x, jnp.float32),
                                     jnp.asarray(mics[:, :2] - mics[:, :2].mean(0), jnp.float32),
                                     jnp.asarray(pairs), fs=fs, max_lag=6, interp=8)
        # pair delays against the geometry of pyroomacoustics' own mic and source positions
        dist = np.linalg.norm(room.mic_array.R.T - src, axis=1)
        geo = (dist[pairs[:, 0]] - dist[pairs[:, 1]]) / room.c
        np.testing.assert_allclose(np.asarray(taus), geo, atol=1.0 / (8 * fs) + 2e-6)
        assert abs(_np_wrap(float(est) - az)) < np.deg2rad(2.0)


_SPEC = """experiment = "audio_slam"
trajectories = 3
render_poses = 2
speech = "{speech}"
[scenario]
n_stops = 6
[array]
ism_order = 1
"""


def _fails(capsys, argv, pattern):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(pattern, err), err


def test_spec_end_to_end_and_bad_specs(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(_SPEC.format(speech=SPEECH))
    out = tmp_path / "out"
    assert cli.main(["run", str(spec), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("position_error_m", "orientation_error_rad", "landmark_error_m"):
        for m in ("dead_reckoning", "ekf", "ellipsoidal"):
            iv = s[key][m]
            assert np.isfinite(iv["mean"]) and iv["low"] <= iv["mean"] <= iv["high"]
    assert s["ellipsoid_contains_truth"] == 1.0
    b = s["bearing_error_deg"]
    assert b["n"] == 2 and b["mean_abs"] < 20.0  # one talker, 20 dB SNR, a low-order room
    for f in ("trajectories.png", "error_vs_time.png", "bearing_errors.png", "errors.csv"):
        assert (out / f).stat().st_size > 0
    spec.write_text("wheels = 2\n" + _SPEC.format(speech=SPEECH))
    _fails(capsys, ["run", str(spec), "--quiet"], r"s.toml: unknown keys \['wheels'\]")
    spec.write_text(_SPEC.format(speech=SPEECH) + "hue = 1\n")
    _fails(capsys, ["run", str(spec), "--quiet"], r"\[array\]: unknown keys \['hue'\]")
    spec.write_text(_SPEC.format(speech=SPEECH).replace("n_stops = 6", "n_stops = 0"))
    _fails(capsys, ["run", str(spec), "--quiet"], "scenario.n_stops: expected a positive integer")
    spec.write_text(_SPEC.format(speech=tmp_path / "none"))
    _fails(capsys, ["run", str(spec), "--quiet"], "speech: .* is not a folder of .wav clips")
    spec.write_text(_SPEC.format(speech=SPEECH).replace("[array]", "[array]\nfs = 8000"))
    _fails(capsys, ["run", str(spec), "--quiet", "--out", str(tmp_path / "o")],
           "sample rate 16000 Hz, the array runs at array.fs = 8000 Hz")
