"""`jaxssl run` end to end on a tiny spec: files, numbers, figures, cache reuse."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from jaxssl.cli import main
from jaxssl.eval.spec import load_spec
from jaxssl.eval.steps import load_experiment_scene

TINY = Path(__file__).with_name("data") / "tiny.toml"
FIGS = ("fig_4_4_keyframes.png", "fig_4_5_wrong_visits.png", "fig_4_7_mics.png",
        "fig_4_8_models.png")


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    cache_dir = tmp_path_factory.mktemp("cache")
    mp = pytest.MonkeyPatch()
    mp.setenv("JAXSSL_CACHE", str(cache_dir))  # the tmp_cache fixture, module-scoped
    try:
        rc = main(["run", str(TINY), "--out", str(out), "--quiet"])
    finally:
        mp.undo()
    return rc, out, cache_dir


def test_run_writes_csv_json_figures(tiny_run, capsys):
    rc, out, _ = tiny_run
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    n_stream, n_ord = s["n_stream"], s["orderings"]
    assert n_ord == 20 and n_stream == s["n_samples"] - 4
    assert not set(s["stream_idx"]) & set(s["ae_train_idx"])
    assert s["config"]["scene_overrides"]["fs"] == 8000 and s["scene_spec"]["fs"] == 8000
    steps = _rows(out / "steps.csv")
    arms = {r["arm"] for r in steps}
    assert arms == {"HARAM+AE 4 mics", "random (GCC 2 mics)"}
    assert len(steps) == 2 * 7 * n_stream
    assert all(int(r["n"]) == n_ord for r in steps)
    for r in steps:
        assert float(r["boot_low"]) <= float(r["mean"]) + 1e-9 <= float(r["boot_high"]) + 2e-9
    # blocks.csv = sums of the per-step wrong-visit means over each block of 4 steps.
    for arm in arms:
        wv = [float(r["mean"]) for r in steps if r["arm"] == arm and r["metric"] == "wrong_visits"]
        blocks = [float(r["mean"]) for r in _rows(out / "blocks.csv") if r["arm"] == arm]
        np.testing.assert_allclose(blocks, [sum(wv[i:i + 4]) for i in range(0, 4 * len(blocks), 4)],
                                   rtol=1e-5)
        raw = [int(r["wrong_visits"]) for r in _rows(out / "wrong_visits_blocks.csv")
               if r["arm"] == arm and r["block"] == "1"]
        assert len(raw) == n_ord and np.mean(raw) == pytest.approx(blocks[0], rel=1e-5)
        h = s["headline"][arm]
        assert 0 <= h[f"first_hit_cum@{n_stream}"]["mean"] <= h[f"second_hit_cum@{n_stream}"]["mean"] <= 1
    # visits.csv: ordering 0 streams each stream sample once; travel = the scene's path lengths.
    scene = load_experiment_scene(load_spec(TINY).scene, s["config"]["scene_overrides"])
    travel = np.asarray(scene.travel)
    vis = [r for r in _rows(out / "visits.csv") if r["arm"] == "HARAM+AE 4 mics"]
    assert sorted(int(r["sample"]) for r in vis) == sorted(s["stream_idx"])
    for r in vis:
        rooms = [int(r[f"visit_{k}"]) for k in (1, 2, 3) if int(r[f"visit_{k}"]) >= 0]
        path = [0] + [q + 1 for q in rooms] + [0]
        want = sum(travel[a, b] for a, b in zip(path[:-1], path[1:], strict=True))
        assert float(r["travel_m"]) == pytest.approx(want, rel=1e-4)
        assert rooms[-1] == int(r["room"]) and int(r["hit_visit"]) == len(rooms)
    for f in FIGS:
        assert (out / "figures" / f).stat().st_size > 10_000
    table = (out / "figures" / "table.md").read_text()
    assert "HARAM+AE 4 mics" in table and "thesis" in table and "cumulative" in table


def test_rerun_reuses_caches_and_figures_command(tiny_run, tmp_path, monkeypatch, capsys):
    rc, out, cache_dir = tiny_run
    monkeypatch.setenv("JAXSSL_CACHE", str(cache_dir))
    before = {p: p.stat().st_mtime for p in cache_dir.rglob("*.npz")}
    assert before
    out2 = tmp_path / "again"
    assert main(["run", str(TINY), "--out", str(out2), "--quiet", "--no-figures",
                 "--orderings", "20"]) == 0
    assert (out / "steps.csv").read_text() == (out2 / "steps.csv").read_text()  # deterministic
    assert {p: p.stat().st_mtime for p in cache_dir.rglob("*.npz")} == before  # nothing rebuilt
    s2 = json.loads((out2 / "summary.json").read_text())
    assert s2["embeddings"]["cached"] is True
    # which auto-encoder and host produced the numbers: the same weights, found in the cache
    s = json.loads((out / "summary.json").read_text())
    a1, a2 = s["embeddings"]["autoencoder"], s2["embeddings"]["autoencoder"]
    assert a1["cache_hit"] is False and a2["cache_hit"] is True
    assert a1["params_sha256"] == a2["params_sha256"] and a1["cache_key"] == a2["cache_key"]
    assert a1["best_step"] == a2["best_step"] and a1["environment"] == a2["environment"]
    env = s2["environment"]
    assert env["pyroomacoustics"] and env["flax"] and env["optax"] and "cpu_simd" in env
    assert "HARAM+AE 4 mics" in capsys.readouterr().out  # the final table
    figs = tmp_path / "figs"
    assert main(["figures", str(out2), "--out", str(figs)]) == 0
    assert all((figs / f).is_file() for f in FIGS)
