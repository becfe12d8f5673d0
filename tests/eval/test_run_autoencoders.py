"""Several auto-encoders in one single-scene run: orderings divided over them, the intervals
resample auto-encoders then orderings, and one auto-encoder is the run it always was."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from jaxssl.eval import metrics as M
from jaxssl.eval.runner import run_experiment
from jaxssl.eval.spec import SpecError, load_spec
from jaxssl.eval.stats import nested_bootstrap_ci

TINY = Path(__file__).with_name("data") / "tiny.toml"
AE_ARM = "HARAM+AE 4 mics"
OTHER = "random (GCC 2 mics)"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cache_dir = tmp_path_factory.mktemp("cache")
    spec = load_spec(TINY)
    out = {}
    for k in (1, 2):
        s = dataclasses.replace(spec, autoencoder=dataclasses.replace(spec.autoencoder,
                                                                      autoencoders=k))
        out[k] = run_experiment(s, out=tmp_path_factory.mktemp(f"k{k}"), cache_dir=cache_dir,
                                figures=False, progress=False, print_table=False)
    return spec, out


def test_summary_says_what_was_resampled(runs):
    spec, out = runs
    s1, s2 = out[1].summary, out[2].summary
    assert s1["autoencoder_draws"] == 1 and s1["autoencoders"]["n"] == 1
    a = s2["autoencoders"]
    assert s2["autoencoder_draws"] == 2 and a["n"] == 2 and a["seeds"] == [0, 1]
    assert a["orderings_per_autoencoder"] == spec.orderings // 2
    assert "auto-encoders, then" in a["intervals"]
    assert len(a["trainings"]) == 2
    assert a["trainings"][0]["params_sha256"] != a["trainings"][1]["params_sha256"]
    # auto-encoder 0 is the single auto-encoder of the one-auto-encoder run (cache hit)
    assert a["trainings"][0]["params_sha256"] == s1["embeddings"]["autoencoder"]["params_sha256"]


def test_first_block_and_other_arms_equal_the_single_autoencoder_run(runs):
    spec, out = runs
    half = spec.orderings // 2
    t1, t2 = out[1].traces, out[2].traces
    for f in t1[AE_ARM]._fields:
        a, b = np.asarray(getattr(t1[AE_ARM], f)), np.asarray(getattr(t2[AE_ARM], f))
        assert a.shape == b.shape  # flattened back to [O, T, ...]
        np.testing.assert_array_equal(a[:half], b[:half])  # same weights, same episode keys
        np.testing.assert_array_equal(np.asarray(getattr(t1[OTHER], f)),
                                      np.asarray(getattr(t2[OTHER], f)))
    assert out[1].summary["headline"][OTHER] == out[2].summary["headline"][OTHER]


def test_intervals_are_the_nested_bootstrap_and_per_autoencoder_means(runs):
    spec, out = runs
    st, res = spec.stats, out[2]
    tr = res.traces[AE_ARM]
    n_steps = tr.valid.shape[-1]
    vals = M.per_ordering_metrics(tr)["first_hit_cum"].reshape(2, spec.orderings // 2, n_steps)
    ci = nested_bootstrap_ci(vals, levels=2, level=st.level, n_boot=st.n_boot, seed=st.seed)
    h = res.summary["headline"][AE_ARM][f"first_hit_cum@{n_steps}"]
    assert h["boot_low"] == pytest.approx(ci.low[-1], abs=1e-12)
    assert h["boot_high"] == pytest.approx(ci.high[-1], abs=1e-12)
    assert h["mean"] == pytest.approx(vals[..., -1].mean(), abs=1e-12)
    per = res.summary["autoencoders"]["per_autoencoder"][AE_ARM]
    for k in range(2):
        assert per[k][f"first_hit_cum@{n_steps}"] == pytest.approx(vals[k, :, -1].mean())
    sp = res.summary["autoencoders"]["spread"][AE_ARM][f"first_hit_cum@{n_steps}"]
    assert sp == pytest.approx(abs(vals[0, :, -1].mean() - vals[1, :, -1].mean()))


def test_orderings_must_divide_over_the_autoencoders(runs, tmp_path):
    spec, _ = runs
    s = dataclasses.replace(spec, orderings=7, autoencoder=dataclasses.replace(
        spec.autoencoder, autoencoders=2))
    with pytest.raises(ValueError, match="autoencoder.autoencoders"):
        run_experiment(s, out=tmp_path, figures=False, progress=False, print_table=False)


@pytest.mark.parametrize("line,match", [("autoencoders = 0", "autoencoder.autoencoders"),
                                        ("schedule = 'linear'", "autoencoder.schedule"),
                                        ("max_shift = 300", "autoencoder.max_shift"),
                                        ("schedule = 'cosine'\nwarmup_steps = 4",
                                         "autoencoder.warmup_steps")])
def test_spec_rejects_bad_autoencoder_settings(tmp_path, line, match):
    text = TINY.read_text().replace("[autoencoder]\n", f"[autoencoder]\n{line}\n")
    text = text.replace('scene = "../../../scenes/', f'scene = "{TINY.parents[3]}/scenes/')
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises((SpecError, ValueError), match=match):
        load_spec(p)
