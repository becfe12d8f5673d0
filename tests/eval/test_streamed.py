"""Streamed multi-home runs: exact tallies against a plain loop, kill -9 resume, home ranges
merged, a Dask LocalCluster, failed homes -- each compared byte for byte with one run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxssl.cli import main
from jaxssl.eval.metrics import STEP_METRICS
from jaxssl.eval.multi import parse_range
from jaxssl.eval.stats import z_value
from jaxssl.eval.tally import HomeResult, Tally, _hist_quantiles, home_weights

SPEC = Path(__file__).with_name("data") / "tiny_stream.toml"
FILES = ("steps.csv", "blocks.csv", "layouts.csv")


# ----------------------------------------------------------------------------- tallies

def _random_home(rng, o, t, k, r):
    hv = np.zeros((o, t), np.int8)
    hv[:, :k] = rng.integers(0, r + 1, (o, k))
    wv = np.zeros((o, t), np.uint8)
    wv[:, :k] = rng.integers(0, r, (o, k))
    tr = np.zeros((o, t), np.float32)
    tr[:, :k] = rng.uniform(0, 30, (o, k)).astype(np.float32)
    fd = np.zeros((o, t), bool)
    fd[:, :k] = rng.uniform(size=(o, k)) < 0.9
    return HomeResult(hv, wv, tr, fd, k)


def _loop_values(r, t):
    """Per (ordering, step) metric values of one home, written out step by step (NaN past k)."""
    o = r.hit_visit.shape[0]
    out = {m: np.full((o, t), np.nan) for m in STEP_METRICS}
    for i in range(o):
        c1 = c2 = 0
        for s in range(r.k):
            h = int(r.hit_visit[i, s])
            f, g = float(h == 1), float(1 <= h <= 2)
            c1, c2 = c1 + f, c2 + g
            out["first_hit"][i, s], out["second_hit"][i, s] = f, g
            out["first_hit_cum"][i, s], out["second_hit_cum"][i, s] = c1 / (s + 1), c2 / (s + 1)
            out["wrong_visits"][i, s] = float(r.wrong_visits[i, s])
            out["travel"][i, s] = round(float(r.travel[i, s]) * 1000) / 1000
            out["found"][i, s] = float(r.found[i, s])
    return out


def test_tally_matches_a_plain_loop():
    """Means, normal intervals, Poisson two-stage bootstrap and block quartiles of a Tally
    equal a direct computation over every (home, ordering) value with the same weights."""
    rng = np.random.default_rng(3)
    o, t, n_boot, block = 5, 12, 64, 4
    homes = [(100 + i, 2 + i % 2, _random_home(rng, o, t, k, 2 + i % 2))
             for i, k in enumerate([12, 12, 9, 12, 5])]
    tally = Tally(["a"], n_orderings=o, n_steps=t, block=block, n_boot=n_boot, seed=7)
    for seed, r_, res in homes[::-1]:  # order does not matter
        tally.add_home(seed, r_, {"a": res})
    rows = tally.step_rows(tally.pooled("a"), {"arm": "a"})
    vals = [_loop_values(res, t) for _, _, res in homes]
    w = [home_weights(7, seed, n_boot, o) for seed, _, _ in homes]
    z = z_value(0.95)
    for row in rows[:: 7]:
        m, s = row["metric"], row["step"] - 1
        col = np.concatenate([v[m][:, s] for v in vals])
        col = col[np.isfinite(col)]
        assert row["n"] == col.size
        assert row["mean"] == pytest.approx(col.mean(), abs=1e-12)
        half = z * col.std(ddof=1) / np.sqrt(col.size)
        assert row["ci_high"] - row["mean"] == pytest.approx(half, abs=1e-9)
        boot = []
        for b in range(n_boot):
            num = sum(float(wi[b] @ np.nan_to_num(v[m][:, s])) for wi, v in zip(w, vals, strict=True))
            den = sum(float(wi[b].sum()) * np.isfinite(v[m][0, s]) for wi, v in zip(w, vals, strict=True))
            boot.append(num / den if den else np.nan)
        lo, hi = np.nanquantile(boot, [0.025, 0.975])
        assert row["boot_low"] == pytest.approx(lo, abs=1e-12)
        assert row["boot_high"] == pytest.approx(hi, abs=1e-12)
    blocks = tally.block_rows(tally.pooled("a"), {})
    for b, row in enumerate(blocks):
        sums = np.concatenate([res.wrong_visits[:, b * block:(b + 1) * block].sum(1)
                               for _, _, res in homes if (b + 1) * block <= res.k])
        assert row["n"] == sums.size
        assert [row["q25"], row["median"], row["q75"]] == pytest.approx(
            np.quantile(sums, [0.25, 0.5, 0.75]))
        assert row["mean"] == pytest.approx(sums.mean())


def test_home_weights_and_histogram_quantiles():
    w = home_weights(0, 5, 4000, 10)
    np.testing.assert_array_equal(w, home_weights(0, 5, 4000, 10))  # seeded per home
    assert not np.array_equal(w, home_weights(0, 6, 4000, 10))
    c = w.sum(1) / 10  # draws of the home: Poisson(1)
    assert np.all(c == np.round(c)) and abs(c.mean() - 1) < 0.05 and abs(c.var() - 1) < 0.1
    x = np.random.default_rng(1).integers(0, 30, 101)
    hist = np.bincount(x, minlength=256)
    qs = (0.1, 0.25, 0.5, 0.9)
    assert _hist_quantiles(hist, qs) == pytest.approx(np.quantile(x, qs))


def test_parse_range_refuses_unaligned_and_huge():
    assert parse_range(None, 10, 4) == (0, 10) and parse_range("6", 10, 4) == (0, 6)
    assert parse_range("4:8", 10, 4) == (4, 8) and parse_range("8:10", 10, 4) == (8, 10)
    for bad, msg in [("3:8", "START must be a multiple"), ("4:7", "STOP must be a multiple"),
                     ("5:2", "0 <= START < STOP"), ("x", "expected N or START:STOP"),
                     ("0:99999999999", "more than")]:
        with pytest.raises(ValueError, match=msg):
            parse_range(bad, 10, 4)


# ----------------------------------------------------------------------------- runs

def _run(out, *extra):
    assert main(["run", str(SPEC), "--out", str(out), "--quiet", "--no-figures", *extra]) == 0
    return json.loads((out / "summary.json").read_text())


def _same(a: Path, b: Path):
    for f in FILES:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert sa["headline"] == sb["headline"]

    def homes(s):  # a bank read from the cache instead of built: the same home
        return [{k: v for k, v in h.items() if k != "bank_cache_hit"} for h in s["layouts"]]

    assert homes(sa) == homes(sb)


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    cache = tmp_path_factory.mktemp("cache")
    mp.setenv("JAXSSL_CACHE", str(cache))
    yield cache
    mp.undo()


@pytest.fixture(scope="module")
def reference(cache_env, tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    s = _run(out)
    return out, s


def test_reference_run(reference):
    out, s = reference
    assert s["n_layouts"] + s["n_failed"] == 4 and s["homes_resumed"] == 0
    assert sorted(p.name for p in (out / "homes").glob("batch_*.npz")) == [
        "batch_0000000.npz", "batch_0000002.npz"]
    # a rerun finds every batch done and computes nothing, with the same bytes
    again = out.parent / (out.name + "_again")
    import shutil

    shutil.copytree(out / "homes", again / "homes")
    s2 = _run(again)
    assert s2["homes_resumed"] == 4
    _same(out, again)


def test_ranges_merge_to_one_run(reference, tmp_path):
    ref, _ = reference
    a, b, m = tmp_path / "a", tmp_path / "b", tmp_path / "m"
    assert _run(a, "--layouts", "0:2")["range"] == [0, 2]
    assert _run(b, "--layouts", "2:4")["range"] == [2, 4]
    assert main(["merge", str(m), str(b), str(a), "--quiet", "--no-figures"]) == 0
    _same(ref, m)
    import shutil

    from jaxssl.eval.multi import merge_ranges

    shutil.copytree(a, tmp_path / "a2")
    with pytest.raises(ValueError, match="overlapping"):
        merge_ranges(tmp_path / "m2", [a, tmp_path / "a2"], figures=False, progress=False)


def test_kill_9_resumes_and_loses_nothing(reference, cache_env, tmp_path, monkeypatch):
    ref, _ = reference
    out = tmp_path / "killed"
    fresh = tmp_path / "cache"  # banks not cached: batches take a while; compiled programs shared
    fresh.mkdir()
    (cache_env / "xla").mkdir(exist_ok=True)
    (fresh / "xla").symlink_to(cache_env / "xla", target_is_directory=True)
    cmd = [sys.executable, "-c", "import sys; from jaxssl.cli import main; "
           "sys.exit(main(sys.argv[1:]))", "run", str(SPEC), "--out", str(out), "--quiet",
           "--no-figures"]
    env = dict(os.environ, JAXSSL_CACHE=str(fresh))
    log = tmp_path / "killed.log"
    with open(log, "wb") as f:
        proc = subprocess.Popen(cmd, env=env, stdout=f, stderr=subprocess.STDOUT)
    first = out / "homes" / "batch_0000000.npz"
    t0 = time.time()
    while not first.exists() and proc.poll() is None and time.time() - t0 < 600:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert first.exists() and not (out / "summary.json").exists(), log.read_text()[-3000:]
    monkeypatch.setenv("JAXSSL_CACHE", str(fresh))
    s = _run(out)
    assert s["homes_resumed"] >= 2
    _same(ref, out)


def test_dask_local_cluster_gives_the_same_bytes(reference, tmp_path):
    pytest.importorskip("distributed")
    ref, _ = reference
    out = tmp_path / "dask"
    s = _run(out, "--scheduler", "local:2")
    assert s["scheduler"] == "local:2"
    _same(ref, out)


def test_bad_scheduler_and_single_scene_flags(capsys):
    assert main(["run", str(SPEC), "--scheduler", "local:0", "--quiet"]) == 2
    assert "--scheduler local:0: expected local:N" in capsys.readouterr().err
    thesis = Path(__file__).resolve().parents[2] / "evals" / "thesis.toml"
    assert main(["run", str(thesis), "--layouts", "0:2"]) == 2
    assert "has a single scene" in capsys.readouterr().err


def test_a_failed_home_is_reported_and_the_run_goes_on(cache_env, tmp_path, monkeypatch):
    from jaxssl.eval import homes

    real = homes.layout_scene

    def layout_scene(settings, seed, **kw):
        if seed == 21:
            raise ValueError("no room fits the hallway")
        return real(settings, seed, **kw)

    monkeypatch.setattr(homes, "layout_scene", layout_scene)
    s = _run(tmp_path / "failed", "--layouts", "0:2")
    assert [h["seed"] for h in s["layouts"]] == [20] and s["n_failed"] == 1
    assert s["failed"][0]["seed"] == 21
    assert s["failed"][0]["reason"].startswith("ValueError: no room fits the hallway")


def test_run_help_of_an_experiment_spec_shows_its_own_options(capsys):
    spec = Path(__file__).resolve().parents[2] / "evals" / "cocktail_party.toml"
    with pytest.raises(SystemExit) as e:
        main(["run", str(spec), "--help"])
    assert e.value.code == 0 and "--episodes" in capsys.readouterr().out


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux CPU affinity")
def test_local_workers_are_pinned_one_per_cpu():
    from dask.distributed import Client, LocalCluster

    from jaxssl.eval.cluster import pin_workers

    cores = sorted(os.sched_getaffinity(0))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=40) as cluster, \
            Client(cluster) as client:
        assert pin_workers(client)
        got = list(client.run(os.sched_getaffinity, 0).values())
        assert got == [{cores[0]}]
        # a thread the worker starts later inherits the pinning
        def thread_affinity():
            import threading
            out = []
            t = threading.Thread(target=lambda: out.append(os.sched_getaffinity(0)))
            t.start()
            t.join()
            return out[0]
        assert list(client.run(thread_affinity).values()) == [{cores[0]}]
