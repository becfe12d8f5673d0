"""sound_pretext end to end through ``jaxssl run`` at a tiny size, and bad-spec errors."""

import json
import re

import numpy as np
import pytest

from jaxssl import cli
from jaxssl.experiments.sound_pretext import metrics as mt
from jaxssl.experiments.sound_pretext.spec import SpecError, load_spec

TINY = """
experiment = "sound_pretext"
out = "{out}"
seed = 3
seeds = 2
[camera]
width = 32
height = 32
[data]
train_sessions = 1
frames_per_session = 40
test_frames = 16
[audio]
late_order = 6
[train]
steps = 4
batch = 4
width = 0.1
label_fractions = [0.5]
arms = ["Dummy", "SaP", "SaP-50", "AO"]
"""


def _spec(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_tiny_run_through_the_cli(tmp_path, tmp_cache):
    out = tmp_path / "out"
    spec = _spec(tmp_path, TINY.format(out=out))
    assert cli.main(["run", str(spec), "--quiet", "--no-figures"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["arms"]) == ["Dummy", "SaP", "SaP-50", "AO"]
    assert summary["sets"] == {"T_u": 28, "T_l": 4, "V": 8, "Q": 16}
    assert summary["seeds"] == 2
    for arm in summary["arms"].values():
        for m in mt.METRICS:
            v = arm[m]
            assert np.isfinite([v["mean"], v["low"], v["high"]]).all()
            assert v["low"] <= v["mean"] <= v["high"]
    pred = np.load(out / "predictions.npz")
    truth = pred["truth"]
    assert truth.shape == (16, 3) and pred["pred_SaP"].shape == (2, 16, 3)
    # the numbers are the metrics of the stored predictions
    m = mt.position_metrics(pred["pred_SaP"], truth)
    assert summary["arms"]["SaP"]["MAE_d"]["mean"] == pytest.approx(m["MAE_d"].mean(), rel=1e-6)
    # Dummy predicts the labelled mean: no seed spread, and R2 <= 0 on the test set up to
    # the gap between the labelled and the test means
    d = summary["arms"]["Dummy"]
    assert d["MAE_xy"]["low"] == pytest.approx(d["MAE_xy"]["high"])
    assert d["R2_x"]["mean"] <= 1e-6
    rows = (out / "per_seed.csv").read_text().splitlines()
    assert rows[0].split(",") == ["arm", "seed", *mt.METRICS] and len(rows) == 1 + 4 * 2
    # a second run reads the simulated data from the cache and gives the same numbers
    out2 = tmp_path / "out2"
    assert cli.main(["run", str(spec), "--quiet", "--no-figures", "--out", str(out2),
                     "--arms", "Dummy,AO"]) == 0
    s2 = json.loads((out2 / "summary.json").read_text())
    assert s2["arms"]["AO"] == summary["arms"]["AO"]


@pytest.mark.parametrize("edit, match", [
    ("label_fractions = [0.5]", "label_fractions = [0.0]"),
    ("label_fractions = [0.5]", "label_fractions = [1.5]"),
    ("width = 32", "width = 72"),
    ("height = 32", "height = 8"),
    ("batch = 4", "bogus = 4"),
    ("steps = 4", "steps = \"many\""),
    ('arms = ["Dummy", "SaP", "SaP-50", "AO"]', 'arms = ["SaP-60"]'),
    ("height = 32", "height = 32\nbackgrounds = \"no_such_dir\""),
])
def test_bad_specs_name_file_and_key(tmp_path, edit, match):
    text = TINY.format(out=tmp_path / "o").replace(edit, match)
    spec = _spec(tmp_path, text)
    key = {"backgrounds": "camera.backgrounds: no such folder",
           "label_fractions": "train.label_fractions[0]", "width = 72": "camera.width",
           "height": "camera.height", "bogus": "train.bogus", "steps": "train.steps",
           "arms": "train.arms"}
    want = next(v for k, v in key.items() if k in match)
    with pytest.raises(SpecError, match=re.escape(want)) as e:
        load_spec(spec)
    assert str(spec) in str(e.value)


def test_cli_reports_bad_options(tmp_path, capsys):
    from jaxssl.experiments.sound_pretext import main

    spec = _spec(tmp_path, TINY.format(out=tmp_path / "o"))
    assert cli.main(["run", str(spec), "--arms", "Nope"]) == 2
    assert "--arms: unknown arm(s) ['Nope']" in capsys.readouterr().err
    bad = _spec(tmp_path, TINY.format(out=tmp_path / "o").replace("[0.5]", "[0.0]"), "b.toml")
    assert cli.main(["run", str(bad)]) == 2
    assert "train.label_fractions[0]: expected > 0.0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(spec, ["--help"])
    assert "--full" in capsys.readouterr().out
    with pytest.raises(SpecError, match="no such spec file"):
        load_spec(tmp_path / "missing.toml")


def test_full_option_applies_the_full_table(tmp_path):
    text = TINY.format(out=tmp_path / "o") + "\n[full.train]\nsteps = 60\nwidth = 1.0\n"
    spec = load_spec(_spec(tmp_path, text), full=True)
    assert spec.train.steps == 60 and spec.train.width == 1.0
    assert load_spec(_spec(tmp_path, text)).train.steps == 4


def test_background_folder_is_read_and_checked(tmp_path):
    import matplotlib.image as mpimg

    from jaxssl.experiments.sound_pretext.dataset import load_backgrounds

    folder = tmp_path / "photos"
    folder.mkdir()
    with pytest.raises(ValueError, match="holds no"):
        load_backgrounds(folder)
    empty = _spec(tmp_path, TINY.format(out=tmp_path / "o").replace(
        "height = 32", 'height = 32\nbackgrounds = "photos"'))
    with pytest.raises(SpecError, match="camera.backgrounds: .* holds no PNG/JPEG"):
        load_spec(empty)
    img = np.zeros((10, 20, 3), np.float32)
    img[:, 10:] = [1.0, 0.0, 0.0]
    mpimg.imsave(folder / "a.png", img)
    atlas = load_backgrounds(folder, texels=8)
    assert atlas.shape == (1, 8, 8, 3)
    np.testing.assert_allclose(atlas[0, :, :4], 0.0, atol=1e-6)
    np.testing.assert_allclose(atlas[0, :, 4:], np.broadcast_to([1.0, 0.0, 0.0], (8, 4, 3)),
                               atol=1e-6)
    assert load_spec(empty).sim.backgrounds == str(folder.resolve())


def test_arm_sets_follow_the_paper_splits():
    from jaxssl.experiments.sound_pretext.dataset import SPLITS, PairedData
    from jaxssl.experiments.sound_pretext.run import arm_sets
    from jaxssl.experiments.sound_pretext.train import ARMS

    split = np.array(([SPLITS["T_u"]] * 7 + [SPLITS["T_l"]] * 2 + [SPLITS["V"]]) * 2
                     + [SPLITS["Q"]] * 3, np.int8)
    session = np.repeat([0, 1, 2], [10, 10, 3]).astype(np.int16)
    z = np.zeros(split.size)
    data = PairedData(z, z, z, z, z, split, session, z)
    lab, pre = arm_sets(data, ARMS["SaP"])
    assert lab.tolist() == [7, 8, 17, 18]
    assert pre.tolist() == list(range(9)) + list(range(10, 19))
    lab, pre = arm_sets(data, ARMS["SaP-10"])  # at least one labelled frame per session
    assert lab.tolist() == [7, 17] and pre.tolist() == list(range(8)) + list(range(10, 18))
    lab, pre = arm_sets(data, ARMS["UB"])  # T_u labelled too, no row twice
    assert lab.tolist() == pre.tolist() == list(range(9)) + list(range(10, 19))
