"""Experiment specs: the built-in specs load; bad specs fail with file, key and reason."""

from pathlib import Path

import pytest

from jaxssl.cli import main
from jaxssl.eval import SpecError, load_spec, spec_from_dict

ROOT = Path(__file__).resolve().parents[2]
TINY = Path(__file__).with_name("data") / "tiny.toml"


def test_thesis_spec_arms():
    s = load_spec(ROOT / "evals" / "thesis.toml")
    names = [a.name for a in s.arms]
    assert names == ["HARAM+AE 16 mics", "HARAM+AE 8 mics", "HARAM+AE 4 mics",
                     "HARAM+AE 2 mics", "HARAM+GCC", "HARAM+GCCFB", "MLP+AE", "random"]
    assert [a.mics for a in s.arms[:4]] == [16, 8, 4, 2]
    assert s.orderings == 100 and s.n_stream == 120 and s.autoencoder.n_train == 35
    assert s.arms[0].param_dict == {"vigilance": 0.965, "threshold": 0.02, "quantized": True}
    assert s.arms[5].param_dict["vigilance"] == 0.999
    assert s.scene.name == "thesis_lab.toml" and s.scene.is_file()
    r = s.resolved()
    assert r["arms"][6]["learner"] == "mlp" and r["detector"] == {"p_detect": 1.0, "p_false": 0.0}


def _base():
    return {"scene": str(ROOT / "scenes" / "test_home.toml"),
            "arms": [{"name": "a", "features": ["gcc"], "learner": "haram"}]}


@pytest.mark.parametrize("patch, key", [
    ({"orderngs": 3}, "orderngs: unknown key"),
    ({"orderings": 0}, "orderings: expected an integer >= 1"),
    ({"scene": "nope.toml"}, "scene: scene file not found"),
    ({"detector": {"p_detect": 1.5}}, "detector.p_detect: expected a number <= 1"),
    ({"arms": []}, "arms: expected at least one"),
    ({"arms": [{"name": "a", "features": ["mfcc"], "learner": "haram"}]}, "arms[0].features"),
    ({"arms": [{"name": "a", "features": ["gcc"], "learner": "svm"}]}, "arms[0].learner"),
    ({"arms": [{"name": "a", "features": ["gcc"], "learner": "haram",
                "params": {"vigilence": 0.9}}]}, "arms[0].params.vigilence: unknown key"),
    ({"arms": [{"name": "a", "features": ["gcc"], "learner": "haram", "mics": "16"}]},
     "arms[0].mics: expected an integer"),
    ({"arms": [{"name": "a", "features": ["gcc"], "learner": "haram"},
               {"name": "a", "features": ["ae"], "learner": "mlp"}]}, "arms[1].name: duplicate"),
    ({"autoencoder": {"policy": "magic"}}, "autoencoder.policy"),
    ({"stats": {"level": 1.0}}, "stats.level"),
    ({"keyframes": {"arm": "zzz"}}, "keyframes.arm"),
])
def test_bad_specs_name_key(patch, key):
    d = _base()
    d.update(patch)
    with pytest.raises(SpecError) as e:
        spec_from_dict(d, path="x.toml", base_dir=ROOT)
    assert str(e.value).startswith("x.toml: ") and key in str(e.value)


def test_cli_bad_spec_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'scene = "{ROOT / "scenes" / "test_home.toml"}"\n'
                   '[[arms]]\nname = "a"\nfeatures = ["gcc"]\nlearner = "svm"\n')
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "arms[0].learner" in err and str(bad) in err
    assert main(["run", str(tmp_path / "missing.toml")]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "broken.toml").write_text("orderings = [\n")
    assert main(["run", str(tmp_path / "broken.toml")]) == 2
    assert "invalid TOML" in capsys.readouterr().err
    assert main(["run", str(TINY), "--orderings", "0"]) == 2
    assert "--orderings" in capsys.readouterr().err


def test_cli_figures_on_missing_run(tmp_path, capsys):
    assert main(["figures", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err


def _layouts_base(**ae):
    return {"layouts": {"settings": str(ROOT / "scenes" / "random_homes.toml"), "n": 10},
            "autoencoder": {"policy": "pretrained", **ae},
            "arms": [{"name": "a", "features": ["ae"], "learner": "haram"}]}


def test_random_homes_spec():
    s = load_spec(ROOT / "evals" / "random_homes.toml")
    assert s.scene is None and s.layouts.settings.name == "random_homes.toml"
    assert s.layouts.min_samples == 125 and s.n_stream == 120 and s.orderings == 100
    assert s.autoencoder.policy == "pretrained" and s.autoencoder.layout_seed >= s.layouts.n
    assert [a.name for a in s.arms] == ["HARAM+AE", "HARAM+GCC", "MLP+AE", "random"]
    assert s.resolved()["layouts"]["n"] == s.layouts.n
    # defaults: min_samples = n_stream + 5, seeds seed..seed+n-1, policy pretrained
    d = _layouts_base()
    d["n_stream"] = 30
    d["autoencoder"] = {}
    t = spec_from_dict(d, path="x.toml", base_dir=ROOT)
    assert t.layouts.min_samples == 35 and t.layouts.seeds == list(range(10))
    assert t.autoencoder.policy == "pretrained"
    assert t.layouts.room_counts is None  # default: the settings file's generator.room_counts
    d["layouts"]["room_counts"] = "balanced"
    t = spec_from_dict(d, path="x.toml", base_dir=ROOT)
    assert t.layouts.room_counts == "balanced" == t.resolved()["layouts"]["room_counts"]


@pytest.mark.parametrize("patch, key", [
    ({"scene": "scenes/test_home.toml"}, "layouts: expected exactly one of 'scene' (a scene "
                                         "TOML) and 'layouts' (random homes), got both"),
    ({"layouts": {"n": 3}}, "layouts.settings: missing"),
    ({"layouts": {"settings": "nope.toml", "n": 3}}, "layouts.settings: random-home settings "
                                                     "file not found"),
    ({"layouts": {"settings": "scenes/random_homes.toml", "n": 0}},
     "layouts.n: expected an integer >= 1"),
    ({"layouts": {"settings": "scenes/random_homes.toml", "n": 3, "seeds": 1}},
     "layouts.seeds: unknown key"),
    ({"layouts": {"settings": "scenes/random_homes.toml", "n": 3, "room_counts": "even"}},
     "layouts.room_counts: expected one of uniform, balanced, got 'even'"),
    ({"autoencoder": {"policy": "held_out"}}, "autoencoder.policy: 'held_out' takes training "
                                              "samples from the evaluated scene"),
    ({"autoencoder": {"layout_seed": 5}}, "autoencoder.layout_seed: the auto-encoder's layouts "
                                          "(seeds 5..6) overlap the evaluated ones (0..9)"),
])
def test_bad_layout_specs_name_key(patch, key):
    d = _layouts_base()
    d.update({k: v for k, v in patch.items() if k != "autoencoder"})
    d["autoencoder"].update(patch.get("autoencoder", {}))
    with pytest.raises(SpecError) as e:
        spec_from_dict(d, path="x.toml", base_dir=ROOT)
    assert str(e.value).startswith("x.toml: ") and key in str(e.value)


def test_scene_spec_rejects_layout_only_keys():
    d = _base()
    del d["scene"]
    with pytest.raises(SpecError, match="scene: expected exactly one .* got neither"):
        spec_from_dict(d, path="x.toml", base_dir=ROOT)
    for ae, msg in (({"policy": "pretrained"}, "autoencoder.policy: 'pretrained' trains on "
                     "held-out random layouts"),
                    ({"layouts": 3}, "autoencoder.layouts: only used with 'pretrained'")):
        d = _base()
        d["autoencoder"] = ae
        with pytest.raises(SpecError) as e:
            spec_from_dict(d, path="x.toml", base_dir=ROOT)
        assert msg in str(e.value)


def test_downstream_specs_differ_only_in_backend():
    pra, jx, jp = (load_spec(ROOT / "evals" / f"downstream_{n}.toml")
                   for n in ("pra", "jax", "jax_pra"))
    ji = load_spec(ROOT / "evals" / "downstream_jax_indep.toml")
    assert pra.scene_overrides == {"acoustics": {"backend": "pyroomacoustics"}}
    assert jx.scene_overrides == {"acoustics": {"backend": "jax"}}
    assert jp.scene_overrides == {"acoustics": {"backend": "jax", "jax_pra_hybrid": True}}
    assert ji.scene_overrides == {"acoustics": {"backend": "jax",
                                                "jax_tail_coherence": "independent"}}
    keep = ("name", "scene_overrides", "out", "description", "config", "spec_file")
    a = pra.resolved()
    for other in (jx, jp, ji):
        assert pra.arms == other.arms and pra.scene == other.scene
        b = other.resolved()
        assert {k: v for k, v in a.items() if k not in keep} == \
            {k: v for k, v in b.items() if k not in keep}


def test_cli_layouts_flag_errors(capsys):
    spec = str(ROOT / "evals" / "random_homes.toml")
    assert main(["run", spec, "--layouts", "2000000"]) == 2
    err = capsys.readouterr().err
    assert "--layouts: 2000000 homes (seeds 0..1999999) would include the auto-encoder's" in err
    assert main(["run", spec, "--layouts", "0"]) == 2
    assert "--layouts: expected a positive integer" in capsys.readouterr().err
    assert main(["run", str(TINY), "--layouts", "3"]) == 2
    assert "has a single scene" in capsys.readouterr().err


def test_cli_draw_flag_sets_the_acoustic_draw(capsys, monkeypatch):
    import jaxssl.eval.runner as runner

    seen = []
    monkeypatch.setattr(runner, "run_experiment", lambda spec, **kw: seen.append(spec))
    spec = str(ROOT / "evals" / "downstream_jax.toml")
    assert main(["run", spec, "--draw", "2"]) == 0
    assert seen[0].scene_overrides == {"acoustics": {"backend": "jax", "draw": 2}}
    assert load_spec(spec).scene_overrides == {"acoustics": {"backend": "jax"}}
    assert main(["run", spec, "--draw", "-1"]) == 2
    assert "--draw: expected an integer >= 0, got -1" in capsys.readouterr().err


def test_select_arms_keeps_order_and_moves_keyframes(capsys):
    from jaxssl.eval import select_arms

    s = load_spec(ROOT / "evals" / "random_homes.toml")
    sub = select_arms(s, ["random", "HARAM+GCC"])
    assert [a.name for a in sub.arms] == ["HARAM+GCC", "random"]   # spec order
    assert sub.arms == tuple(a for a in s.arms if a.name in ("HARAM+GCC", "random"))
    assert sub.keyframes["arm"] == "HARAM+GCC" and s.keyframes["arm"] == "HARAM+AE"
    assert sub.layouts == s.layouts and sub.orderings == s.orderings
    with pytest.raises(SpecError, match=r"--arms: no arm named 'MLP' .*arms: HARAM\+AE, "):
        select_arms(s, ["MLP"])
    with pytest.raises(SpecError, match="--arms: expected at least one arm name"):
        select_arms(s, [" ", ""])
    assert main(["run", str(ROOT / "evals" / "random_homes.toml"), "--arms", "nope"]) == 2
    assert "--arms: no arm named 'nope'" in capsys.readouterr().err
