"""The cocktail-party experiment end to end at a tiny size (``jaxssl run SPEC``), and the
spec's errors."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from jaxssl.cli import main
from jaxssl.experiments.cocktail_party import ARMS, load_spec

HERE = Path(__file__).resolve().parent
VOICES = HERE / "test_cocktail_party_data" / "speakers"
SPEECH = HERE.parent / "data" / "speech"

TINY = f"""
experiment = "cocktail_party"
episodes = 2
batch = 2
seed = 3
[room]
backend = "pyroomacoustics"
rt60_s = 0.4
rir_len_s = 0.08
ism_order = 1
[sources]
speakers = ["george", "jackson", "lucas"]
speakers_dir = "{VOICES}"
tv_clips_dir = "{SPEECH}"
[array]
kind = "ps_eye"
[voice]
train_indices = [10, 11]
scene_indices = [0, 1]
n_components = 2
n_iter = 3
[motion]
max_steps = 64
replan_m = 2.5
[metrics]
bootstrap = 200
"""


def _spec(tmp_path, text=TINY, name="tiny.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_tiny_run_end_to_end(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(_spec(tmp_path)), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["episodes"] == 2 and set(s["arms"]) == set(ARMS)
    rows = list(csv.DictReader((out / "episodes.csv").open()))
    assert len(rows) == 2 * len(ARMS)
    for arm in ARMS:
        r = [x for x in rows if x["arm"] == arm]
        succ = np.array([int(x["success"]) for x in r])
        dist = np.array([float(x["distance_m"]) for x in r])
        a = s["arms"][arm]
        assert a["success"]["mean"] == pytest.approx(succ.mean())
        assert a["distance_m"]["mean"] == pytest.approx(dist.mean(), abs=1e-3)
        assert a["success"]["low"] <= a["success"]["mean"] <= a["success"]["high"]
        assert np.isfinite(a["si_sdr_db"]["mean"])
        for x in r:  # a robot that locked onto the target stops 1 m from it and succeeds
            if x["locked"] == x["target"] and x["reached"] == "1":
                assert float(x["distance_m"]) == pytest.approx(1.0, abs=0.05)
                assert x["success"] == "1"
    assert 0.0 <= s["doa"]["sevd"]["recall_10deg"] <= 1.0
    assert s["room"]["backend"] == "pyroomacoustics" and s["room"]["t30_measured_s"] > 0
    for f in ("table4.png", "si_sdr.png", "doa.csv"):
        assert (out / f).stat().st_size > 0
    assert "sevd_random" in capsys.readouterr().out


@pytest.mark.parametrize("edit, key", [
    (("kind = \"ps_eye\"", "kind = \"ps_eye\"\n[sources.x]"), "sources"),
    (("n_iter = 3", "n_iter = 3\nbogus = 1"), "voice.bogus"),
    (("[array]", "[array]\nheight_m = 9.0"), "array.height_m"),
])
def test_bad_spec_keys(tmp_path, edit, key):
    text = TINY.replace(*edit)
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        load_spec(_spec(tmp_path, text))


def test_bad_spec_values_name_the_key(tmp_path, capsys):
    cases = {
        "sources.n_talkers": ('speakers = ["george", "jackson", "lucas"]',
                              'speakers = ["george", "jackson", "lucas", "theo"]\n'
                              'n_talkers = 4'),  # 4 talkers, a 4-mic array resolves 3
        "sources.keyword_speaker": ('tv_clips_dir', 'keyword_speaker = "alice"\ntv_clips_dir'),
        "sources.tv_spl_db": ('tv_clips_dir', 'tv_spl_db = -3.0\ntv_clips_dir'),
        "sources.speakers": ('"lucas"]', '"lucas", "bob"]'),
        "doa.max_sources": ('[voice]', '[doa]\nmax_sources = 5\n[voice]'),
    }
    for key, edit in cases.items():
        p = _spec(tmp_path, TINY.replace(*edit), f"{key}.toml")
        with pytest.raises(ValueError, match=key.replace(".", r"\.")) as e:
            load_spec(p)
        assert str(p) in str(e.value)
        assert main(["run", str(p), "--quiet"]) == 2
        assert key in capsys.readouterr().err
    p = _spec(tmp_path, TINY.replace(str(VOICES), str(tmp_path / "none")), "nodata.toml")
    assert main(["run", str(p), "--quiet"]) == 2
    assert "sources.speakers_dir" in capsys.readouterr().err


def test_help(capsys):
    from jaxssl.experiments.cocktail_party import main as experiment_main

    with pytest.raises(SystemExit) as e:
        experiment_main(HERE.parents[1] / "evals" / "cocktail_party.toml", ["--help"])
    assert e.value.code == 0
    assert "--episodes" in capsys.readouterr().out
