"""``jaxssl figures`` on a small recorded results folder of each kind.

``tests/eval/data/results/`` holds the outputs of the test-sized specs (``tiny.toml``: one
scene, every file; ``tiny_layouts.toml``: random homes, run twice with other arms on the same
homes, as the recorded 1,000-home runs are). The single-scene run's summary names a scene path
that does not exist here, as a run recorded on another machine does.
"""

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from jaxssl.cli import main
from jaxssl.eval import plots

DATA = Path(__file__).parent / "data" / "results"
SINGLE = DATA / "single"
LAYOUTS_AE = DATA / "layouts_ae"
LAYOUTS_RANDOM = DATA / "layouts_random"


def _drawn(capsys):
    out = capsys.readouterr().out
    files = dict(line.split(": ", 1) for line in out.splitlines() if ": " in line)
    return {k: v for k, v in files.items() if not v.startswith("skipped")}, out


@pytest.fixture
def captured(monkeypatch):
    """The matplotlib figures the plot functions save, before they are closed."""
    figs = []
    save = plots.save

    def keep(fig, path, dpi=plots.DEFAULT_DPI):
        figs.append((Path(path).name, fig, [t.get_text() for t in fig.texts],
                     [ax.get_title() for ax in fig.axes],
                     [[t.get_text() for t in ax.get_yticklabels()] for ax in fig.axes]))
        return save(fig, path, dpi)

    monkeypatch.setattr(plots, "save", keep)
    return figs


def test_single_scene_run_every_figure(tmp_path, capsys, captured):
    assert main(["figures", str(SINGLE), "--out", str(tmp_path)]) == 0
    files, _ = _drawn(capsys)
    assert set(files) == {"fig_4_4_keyframes.png", "fig_4_5_wrong_visits.png",
                          "fig_4_7_mics.png", "fig_4_8_models.png", "table.md"}
    for name, f in files.items():
        assert Path(f).stat().st_size > (300 if name == "table.md" else 5000), name
    by_name = {c[0]: c for c in captured}
    # one unit: every rate axis is in %
    for name in ("fig_4_7_mics.png", "fig_4_8_models.png"):
        ticks = [t for ax in by_name[name][4] for t in ax if t]
        assert ticks and all(t.endswith("%") for t in ticks), (name, ticks)
    # captions say what the bands cover; the AE arm's training spread is not in them
    s = json.loads((SINGLE / "summary.json").read_text())
    cap = " ".join(" ".join(by_name["fig_4_8_models.png"][2]).split())
    assert f"over the {s['orderings']} sample orderings" in cap
    assert "auto-encoder trainings is not in them" in cap
    # no 'Model comparison' title over two arms
    titles = " ".join(by_name["fig_4_8_models.png"][3])
    assert "Model comparison" not in titles
    assert "HARAM+AE 4 mics and random (GCC 2 mics)" in titles
    # keyframes: one panel per recorded keyframe step, titled with the visited rooms
    kf = [t for t in by_name["fig_4_4_keyframes.png"][3] if t.startswith("sample")]
    assert [int(t.split(":")[0].split()[1]) for t in kf] == s["config"]["keyframes"]["steps"]
    with open(SINGLE / "visits.csv", newline="") as f:
        rows = {int(r["step"]): r for r in csv.DictReader(f)
                if r["arm"] == s["config"]["keyframes"]["arm"]}
    for t in kf:
        step = int(t.split(":")[0].split()[1])
        visits = [int(rows[step][f"visit_{v + 1}"]) for v in range(s["n_rooms"])]
        names = [s["room_names"][v] for v in visits if v >= 0]
        assert t.split(": ", 1)[1].split(" (")[0] == " → ".join(names)


def test_table_matches_the_recorded_steps(tmp_path):
    plots.draw_all(SINGLE, out_dir=tmp_path)
    table = (tmp_path / "table.md").read_text()
    with open(SINGLE / "steps.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    n = json.loads((SINGLE / "summary.json").read_text())["n_stream"]
    for r in rows:
        if r["metric"] == "first_hit_cum" and int(r["step"]) == n:
            lo, hi = float(r["boot_low"]), float(r["boot_high"])
            assert f"{float(r['mean']):.1%} [{lo:.0%}, {hi:.0%}]" in table


def test_missing_inputs_are_skipped_with_the_reason(tmp_path, capsys):
    """A folder with steps.csv and summary.json only (as evals/results/thesis) still draws."""
    run = tmp_path / "run"
    run.mkdir()
    for f in ("steps.csv", "summary.json"):
        shutil.copy(SINGLE / f, run / f)
    assert main(["figures", str(run)]) == 0
    files, out = _drawn(capsys)
    assert set(files) == {"fig_4_7_mics.png", "fig_4_8_models.png", "table.md"}
    assert f"fig_4_5_wrong_visits: skipped (no wrong_visits_blocks.csv in {run})" in out
    assert f"fig_4_4_keyframes: skipped (no visits.csv in {run})" in out
    assert all(Path(p).parent == run / "figures" for p in files.values())


def test_layouts_run_and_merged_runs(tmp_path, capsys, captured):
    assert main(["figures", str(LAYOUTS_AE), "--out", str(tmp_path / "ae")]) == 0
    files, _ = _drawn(capsys)
    assert set(files) == {"fig_rooms_first_hit.png", "fig_4_8_models.png", "table.md"}
    caps = " ".join(" ".join(t for c in captured for t in c[2]).split())
    assert "hierarchical percentile bootstrap over the 2 homes" in caps
    # two runs of other arms on the same homes merge into one figure set
    out = tmp_path / "merged"
    assert main(["figures", str(LAYOUTS_RANDOM), str(LAYOUTS_AE), "--out", str(out)]) == 0
    files, _ = _drawn(capsys)
    table = (out / "table.md").read_text()
    assert "| HARAM+AE |" in table and "| random |" in table
    ae = plots.load_run(LAYOUTS_AE)
    merged = plots.merge_runs([plots.load_run(LAYOUTS_RANDOM), ae])
    np.testing.assert_array_equal(merged["steps"]["HARAM+AE"]["first_hit"]["mean"],
                                  ae["steps"]["HARAM+AE"]["first_hit"]["mean"])
    assert main(["figures", str(LAYOUTS_RANDOM), str(LAYOUTS_AE)]) == 2  # needs --out
    assert "--out: required with several run folders" in capsys.readouterr().err


def test_results_folder_draws_every_run_under_it(tmp_path, capsys):
    root = tmp_path / "results"
    shutil.copytree(DATA, root)
    (root / "experiment").mkdir()  # an experiment module's results: its own summary.json
    (root / "experiment" / "summary.json").write_text('{"name": "cocktail_party"}')
    assert main(["figures", str(root), "--format", "svg"]) == 0
    files, out = _drawn(capsys)
    assert f"{root / 'experiment'}: skipped (no steps.csv" in out
    assert not (root / "experiment" / "figures").exists()
    assert main(["figures", str(root / "experiment")]) == 0  # given directly: skipped too
    for run in ("single", "layouts_ae", "layouts_random"):
        assert (root / run / "figures" / "fig_4_8_models.svg").is_file()
        assert (root / run / "figures" / "table.md").is_file()
    assert all(not f.endswith(".png") for f in files)


@pytest.mark.parametrize("fmt", ["pdf", "svg"])
def test_format(tmp_path, capsys, fmt):
    assert main(["figures", str(LAYOUTS_AE), "--out", str(tmp_path), "--format", fmt]) == 0
    head = (tmp_path / f"fig_rooms_first_hit.{fmt}").read_bytes()[:200]
    assert head.startswith(b"%PDF") if fmt == "pdf" else b"<svg" in head or b"<?xml" in head


def test_dpi_sets_the_raster_size(tmp_path):
    from PIL import Image

    sizes = []
    for dpi in (50, 100):
        files = plots.draw_all(LAYOUTS_AE, out_dir=tmp_path / str(dpi), dpi=dpi)
        with Image.open(files["fig_4_8_models.png"]) as im:
            sizes.append(im.size)
    assert sizes[1][0] == pytest.approx(2 * sizes[0][0], rel=0.05)


@pytest.mark.parametrize("argv, message", [
    (["--format", "jpg"], "--format: expected one of png, pdf, svg"),
    (["--dpi", "0"], "--dpi: expected a positive number"),
])
def test_bad_arguments_name_the_option(argv, message, capsys):
    assert main(["figures", str(LAYOUTS_AE), *argv]) == 2
    assert message in capsys.readouterr().err


def test_not_a_run_folder(tmp_path, capsys):
    assert main(["figures", str(tmp_path)]) == 2
    assert f"{tmp_path}: not a run folder (no summary.json in it or under it)" in \
        capsys.readouterr().err


def test_bands_caption_names_what_is_resampled():
    s = json.loads((SINGLE / "summary.json").read_text())
    arms = [a["name"] for a in s["config"]["arms"]]
    assert plots.bands_caption(s, arms).endswith(
        "; the spread between auto-encoder trainings is not in them.")
    several = dict(s, autoencoders={"n": 4})
    text = plots.bands_caption(several, arms)
    assert "over the 4 auto-encoders, then the orderings of each" in text
    assert "not in them" not in text
    no_ae = [a["name"] for a in s["config"]["arms"] if "ae" not in a["features"]]
    assert plots.bands_caption(s, no_ae) == (
        f"Bands: 95 % percentile bootstrap over the {s['orderings']} sample orderings.")
