"""Multi-layout runs: `jaxssl run` on a tiny random-homes spec, streams, layout scenes."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from jaxssl.cli import main
from jaxssl.eval.homes import stream_orders
from jaxssl.eval.layouts import layout_scene
from jaxssl.eval.multi import headline_steps
from jaxssl.scene.random_homes import load_random_homes

ROOT = Path(__file__).resolve().parents[2]
TINY = Path(__file__).with_name("data") / "tiny_layouts.toml"


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_layout_scene_raises_samples_per_spot():
    settings = load_random_homes(ROOT / "scenes" / "random_homes.toml")
    for seed in (1, 11):  # 4 rooms (12 spots), 2 rooms (6 spots)
        sc = layout_scene(settings, seed, min_samples=125)
        n_spots = len(sc.spots)
        assert sc.samples_per_spot == math.ceil(125 / n_spots)
        assert sc.n_samples == sc.samples_per_spot * n_spots >= 125
        plain = layout_scene(settings, seed)
        assert plain.samples_per_spot == settings.samples_per_spot
        np.testing.assert_array_equal(plain.spots, sc.spots)  # same home, more recordings
    with pytest.raises(ValueError, match="min_samples"):
        layout_scene(settings, 1, min_samples=-1)


def test_stream_orders_seeded_per_home():
    s1, o1 = stream_orders(30, 20, 5, seed=0, layout_seed=7)
    s2, o2 = stream_orders(30, 20, 5, seed=0, layout_seed=7)
    s3, _ = stream_orders(30, 20, 5, seed=0, layout_seed=8)
    np.testing.assert_array_equal(o1, o2)
    assert len(s1) == 20 and len(set(s1)) == 20 and not np.array_equal(s1, s3)
    for row in o1:  # each ordering is a permutation of the stream
        np.testing.assert_array_equal(np.sort(row), s1)
    s4, o4 = stream_orders(12, 20, 3, seed=0, layout_seed=7)  # fewer samples: stream all
    np.testing.assert_array_equal(s4, np.arange(12))
    assert o4.shape == (3, 12)
    assert headline_steps(120) == [20, 60, 120] and headline_steps(50) == [20]
    assert headline_steps(6) == [6]


@pytest.fixture(scope="module")
def tiny_layouts_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cache_dir = tmp_path_factory.mktemp("cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("JAXSSL_CACHE", str(cache_dir))
    try:
        # --prepare builds and caches the auto-encoder and the banks with their embeddings
        # (feature 'ae'); the run reuses them
        assert main(["run", str(TINY), "--out", str(out), "--quiet", "--prepare"]) == 0
        rc = main(["run", str(TINY), "--out", str(out), "--quiet"])
    finally:
        mp.undo()
    return rc, out


def test_prepare_then_run_reuses_the_cache(tiny_layouts_run):
    _, out = tiny_layouts_run
    prep = json.loads((out / "prepare.json").read_text())
    assert prep["kind"] == "layouts-prepare" and prep["n_layouts"] == 2
    assert [h["seed"] for h in prep["layouts"]] == [10, 11]
    assert not any(h["bank_cache_hit"] for h in prep["layouts"])  # built by --prepare
    assert prep["embeddings"]["cached_layouts"] == 0
    s = json.loads((out / "summary.json").read_text())
    assert all(h["bank_cache_hit"] for h in s["layouts"])
    assert s["embeddings"]["cached_layouts"] == 2
    # the run used the auto-encoder --prepare trained (same weights, a cache hit)
    assert s["autoencoder"]["cache_hit"] is True and prep["autoencoder"]["cache_hit"] is False
    assert s["autoencoder"]["params_sha256"] == prep["autoencoder"]["params_sha256"]
    assert s["environment"]["pyroomacoustics"] and "cpu_simd" in s["environment"]

def test_prepare_needs_layouts(capsys):
    assert main(["run", str(ROOT / "evals" / "downstream_pra.toml"), "--prepare"]) == 2
    assert "prepare_only: only for specs with random 'layouts'" in capsys.readouterr().err


def test_layouts_run_writes_csv_json_figure(tiny_layouts_run):
    rc, out = tiny_layouts_run
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["kind"] == "layouts" and s["orderings"] == 6
    homes = {h["seed"]: h for h in s["layouts"]}
    assert sorted(homes) == [10, 11]
    assert {h["n_rooms"] for h in homes.values()} == {2, 5}
    # the auto-encoder saw only the held-out home 1000, never an evaluated one
    assert s["autoencoder"]["layout_seeds"] == [1000] and len(s["autoencoder"]["train"]) == 4
    # n_stream caps every home's stream; homes with fewer samples (VAD drops) stream them all
    assert s["n_stream"] == 6 >= max(h["n_stream"] for h in homes.values())
    steps = _rows(out / "steps.csv")
    assert {r["n_rooms"] for r in steps} == {"all", "2", "5"}
    assert {r["arm"] for r in steps} == {"HARAM+AE", "random"}
    assert len(steps) == 2 * 3 * 7 * s["n_stream"]
    t_all = max(h["n_stream"] for h in homes.values())
    per_home = _rows(out / "layouts.csv")
    for arm in ("HARAM+AE", "random"):
        for t in range(1, t_all + 1):
            # 'all' pools the room groups: n adds up, mean = n-weighted mean of the groups
            g = {r["n_rooms"]: r for r in steps if r["arm"] == arm and r["metric"] == "first_hit"
                 and int(r["step"]) == t}
            n = {k: int(v["n"]) for k, v in g.items()}
            assert n["all"] == n["2"] + n["5"]
            assert n["2"] == 6 * (homes[11]["n_stream"] >= t)  # 6 orderings of the 2-room home
            assert n["5"] == 6 * (homes[10]["n_stream"] >= t)  # padding steps are not counted
            want = sum(float(g[k]["mean"]) * n[k] for k in ("2", "5") if n[k]) / n["all"]
            assert float(g["all"]["mean"]) == pytest.approx(want, abs=1e-5)
            assert float(g["all"]["boot_low"]) - 1e-6 <= float(g["all"]["mean"]) \
                <= float(g["all"]["boot_high"]) + 1e-6
        # layouts.csv: the per-home mean over orderings at the headline step
        t = s["headline_steps"][0]
        checked = 0
        for r in per_home:
            if r["arm"] != arm or int(r["n_stream"]) < t:
                continue
            grp = next(x for x in steps if x["arm"] == arm and x["metric"] == "first_hit"
                       and x["n_rooms"] == r["n_rooms"] and int(x["step"]) == t)
            assert float(r[f"first_hit@{t}"]) == pytest.approx(float(grp["mean"]), abs=1e-5)
            checked += 1
        assert checked >= 1
    blocks = _rows(out / "blocks.csv")
    assert {r["n_rooms"] for r in blocks} == {"all", "2", "5"}
    h = s["headline"]["HARAM+AE"]
    assert set(h) == {"all", "2", "5"} and h["all"]["n_layouts"] == 2
    for f in ("fig_rooms_first_hit.png", "fig_4_8_models.png"):
        assert (out / "figures" / f).stat().st_size > 10_000
    table = (out / "figures" / "table.md").read_text()
    assert "hierarchical" in table and "| HARAM+AE | 2 | 1 |" in table


def test_figures_command_on_layouts_run(tiny_layouts_run, tmp_path):
    rc, out = tiny_layouts_run
    figs = tmp_path / "figs"
    assert main(["figures", str(out), "--out", str(figs)]) == 0
    assert (figs / "fig_rooms_first_hit.png").is_file() and (figs / "table.md").is_file()


def test_merge_runs_of_other_arms_on_the_same_homes(tiny_layouts_run, tmp_path, monkeypatch):
    """Runs of other arms on the same homes merge into one figure/table (merge_runs); the arm
    both runs have (random) must agree, and runs of other homes or orderings are refused."""
    import shutil

    from jaxssl.eval import plots

    _, out = tiny_layouts_run
    other = tmp_path / "random_only"
    monkeypatch.setenv("JAXSSL_CACHE", str(tmp_path / "cache"))
    assert main(["run", str(TINY), "--out", str(other), "--quiet", "--arms", "random",
                 "--no-figures"]) == 0
    a, b = plots.load_run(out), plots.load_run(other)
    m = plots.merge_runs([b, a])
    assert [x["name"] for x in m["summary"]["config"]["arms"]] == ["random", "HARAM+AE"]
    assert m["summary"]["headline"]["HARAM+AE"] == a["summary"]["headline"]["HARAM+AE"]
    assert set(m["steps_by_rooms"]) == {2, 5} and set(m["steps_by_rooms"][5]) == {"random",
                                                                                   "HARAM+AE"}
    merged = tmp_path / "merged"  # the merged figure set, as paper_figures/fig_rooms_first_hit.py
    assert main(["figures", str(out), str(other), "--out", str(merged)]) == 0
    fig, table = merged / "fig_rooms_first_hit.png", merged / "table.md"
    assert fig.stat().st_size > 10_000 and "| HARAM+AE | all |" in table.read_text()
    # another ordering count: refused, naming the field
    bad = tmp_path / "bad"
    shutil.copytree(other, bad)
    s = json.loads((bad / "summary.json").read_text())
    s["orderings"] = 7
    (bad / "summary.json").write_text(json.dumps(s))
    with pytest.raises(ValueError, match="orderings = 7"):
        plots.merge_runs([a, plots.load_run(bad)])
    # the shared arm with other numbers: not the same experiment
    s["orderings"] = 6
    s["headline"]["random"]["all"]["n_layouts"] = 99
    (bad / "summary.json").write_text(json.dumps(s))
    with pytest.raises(ValueError, match="arm 'random' has other numbers"):
        plots.merge_runs([a, plots.load_run(bad)])
