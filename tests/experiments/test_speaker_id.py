"""speaker_id: GMM EM vs scikit-learn, folds, wav checks, features, GLDS, the gate, the spec run."""

import json
import wave
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxssl import cli, signal
from jaxssl.experiments import speaker_id as sid

DATA = Path(__file__).resolve().parents[2] / "scenes" / "speakers"


def _blobs(seed=0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(120, 3)) @ np.array([[1.0, 0.3, 0], [0, 0.7, 0.2], [0, 0, 0.5]])
    b = rng.normal(size=(80, 3)) * 0.4 + np.array([3.0, -1.0, 2.0])
    return np.concatenate([a, b])


@pytest.mark.parametrize("cov", sid.COVARIANCE_TYPES)
def test_gmm_em_matches_sklearn(x64, cov):
    from sklearn.mixture import GaussianMixture

    x = _blobs()
    w = np.ones(len(x))
    p0 = sid.gmm_init(jax.random.PRNGKey(1), x, w, n_components=3, n_kmeans=3,
                      covariance_type=cov, reg_covar=1e-6)
    p, ll = sid.gmm_em(p0, x, w, n_iter=15, covariance_type=cov, reg_covar=1e-6)
    c0 = np.asarray(p0.covariances)
    prec = {"full": np.linalg.inv(c0), "tied": np.linalg.inv(c0[0]),
            "diag": 1 / np.diagonal(c0, axis1=1, axis2=2), "spherical": 1 / c0[:, 0, 0]}[cov]
    ref = GaussianMixture(3, covariance_type=cov, reg_covar=1e-6, max_iter=15, tol=0,
                          weights_init=np.asarray(p0.weights), means_init=np.asarray(p0.means),
                          precisions_init=prec)
    with pytest.warns(Warning):  # tol=0: sklearn reports non-convergence
        ref.fit(x)
    np.testing.assert_allclose(p.means, ref.means_, atol=1e-9)
    np.testing.assert_allclose(p.weights, ref.weights_, atol=1e-9)
    rc = {"full": lambda c: c, "tied": lambda c: np.broadcast_to(c, (3, 3, 3)),
          "diag": lambda c: np.stack([np.diag(v) for v in c]),
          "spherical": lambda c: np.stack([v * np.eye(3) for v in c])}[cov](ref.covariances_)
    np.testing.assert_allclose(p.covariances, rc, atol=1e-9)
    # log-likelihood is non-decreasing under EM and matches sklearn's score at the end
    assert np.all(np.diff(np.asarray(ll)) > -1e-9)
    lp = jax.scipy.special.logsumexp(sid.gmm_log_prob(p, x), axis=1)
    np.testing.assert_allclose(np.mean(lp), ref.score(x), atol=1e-9)


def test_gmm_padding_and_vmap():
    x = _blobs().astype(np.float32)
    w = np.ones(len(x), np.float32)
    xp = np.concatenate([x, np.full((50, 3), 1e3, np.float32)])  # padding far away, weight 0
    wp = np.concatenate([w, np.zeros(50, np.float32)])
    kw = dict(n_components=2, n_iter=5, n_kmeans=2, covariance_type="diag", reg_covar=1e-3)
    a, _ = sid.gmm_fit(jax.random.PRNGKey(0), jnp.asarray(x), jnp.asarray(w), **kw)
    # padded copy: same centres need the same draws, so compare EM from one init
    p0 = sid.gmm_init(jax.random.PRNGKey(0), jnp.asarray(x), jnp.asarray(w), n_components=2,
                      n_kmeans=2, covariance_type="diag", reg_covar=1e-3)
    b, _ = sid.gmm_em(p0, jnp.asarray(xp), jnp.asarray(wp), n_iter=5, covariance_type="diag",
                      reg_covar=1e-3)
    np.testing.assert_allclose(a.means, b.means, rtol=1e-4, atol=1e-4)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    xs = jnp.stack([x, x[::-1]])
    ws = jnp.stack([w, w])
    batched = jax.vmap(lambda k, a_, b_: sid.gmm_fit(k, a_, b_, **kw)[0])(keys, xs, ws)
    one = sid.gmm_fit(keys[1], xs[1], ws[1], **kw)[0]
    np.testing.assert_allclose(batched.means[1], one.means, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="covariance_type"):
        sid.gmm_fit(keys[0], x, w, covariance_type="banded")


def test_folds_split_by_utterance():
    spk = np.repeat(np.arange(3), [12, 10, 11])
    f = sid.fold_ids(0, spk, 5)
    assert f.shape == spk.shape and set(f) == set(range(5))
    for s in range(3):  # stratified: every speaker in every fold, balanced within one
        counts = np.bincount(f[spk == s], minlength=5)
        assert counts.max() - counts.min() <= 1
    np.testing.assert_array_equal(f, sid.fold_ids(0, spk, 5))
    with pytest.raises(ValueError, match="folds: 11 folds but speaker 1 has only 10"):
        sid.fold_ids(0, spk, 11)


def _write_wav(path, data, channels=1, width=2, fs=8000):
    with wave.open(str(path), "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(width)
        w.setframerate(fs)
        w.writeframes(data)


def test_bad_wavs_and_folders(tmp_path):
    (tmp_path / "a").mkdir()
    _write_wav(tmp_path / "a" / "0_a_0.wav", np.zeros(400, "<i2").tobytes(), channels=2)
    with pytest.raises(ValueError, match=r"0_a_0.wav: expected a mono 16-bit wav, got 2"):
        sid.load_corpus(tmp_path)
    _write_wav(tmp_path / "a" / "0_a_0.wav", np.zeros(400, "u1").tobytes(), width=1)
    with pytest.raises(ValueError, match="8-bit"):
        sid.load_corpus(tmp_path)
    (tmp_path / "a" / "0_a_0.wav").write_bytes(b"not a wav")
    with pytest.raises(ValueError, match="not a readable PCM wav"):
        sid.load_corpus(tmp_path)
    with pytest.raises(FileNotFoundError, match="unknown speaker 'bob'"):
        sid.load_corpus(tmp_path, ["bob"])


def test_corpus_and_upstream_split():
    c = sid.load_corpus(DATA, ["jackson", "theo"], max_per_speaker=7)
    assert c.fs == 8000 and c.audio.shape[0] == 14 and c.speakers == ("jackson", "theo")
    assert np.all(c.lengths > 0) and c.audio.dtype == np.float32
    up = sid.upstream_test_mask(c.index)
    assert up.sum() == 14  # the first 7 by index are indices 0 (x10 digits) .. -> all <= 4
    x, fs = sid.read_wav(c.files[0])
    np.testing.assert_array_equal(c.audio[0, : c.lengths[0]], x)


def test_frame_features_cmn_gain_and_deltas():
    c = sid.load_corpus(DATA, ["nicolas"], max_per_speaker=2)
    cfg = sid.FeatureConfig(fs=c.fs, kind="gfcc", n_deltas=2)
    f, m = sid.frame_features(jnp.asarray(c.audio[0]), c.lengths[0], cfg)
    f10, m10 = sid.frame_features(jnp.asarray(10 * c.audio[0]), c.lengths[0], cfg)
    np.testing.assert_allclose(f10, f, atol=2e-3)  # gain-normalised
    np.testing.assert_array_equal(m, m10)
    stat = np.asarray(f)[np.asarray(m), :13]
    np.testing.assert_allclose(stat.mean(0), 0, atol=1e-4)  # CMN over the kept frames
    n_valid = cfg.n_frames(int(c.lengths[0]))
    # deltas on the valid frames equal signal.deltas of the static rows there
    ref = signal.deltas(np.asarray(f)[:n_valid, :13].T, order=1).T
    np.testing.assert_allclose(np.asarray(f)[:n_valid, 13:26], ref, atol=1e-5)
    fb, mb = sid.corpus_features(c.audio, c.lengths, cfg)
    np.testing.assert_allclose(fb[0], f, atol=1e-5)


def test_glds_matches_loop():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(3, 5, 4))
    m = rng.random((3, 5)) > 0.3
    m[:, 0] = True
    g = sid.glds_expansion(x, m)
    for u in range(3):
        fr = x[u][m[u]]
        mono = [fr.mean(0)] + [np.array([np.mean(fr[:, i] * fr[:, j])
                                         for i in range(4) for j in range(i, 4)])]
        np.testing.assert_allclose(g[u], np.concatenate(mono), atol=1e-12)


def test_gate_known_answer():
    labels = np.array([0, 0, 1, 1])
    votes = np.array([[0, 1, 1, 0], [0, 1, 1, 1], [0, 0, 1, 1], [0, 1, 1, 1]])
    g = sid.gate_rates(votes, labels, 2, 0.75)
    # utt 0 -> 0 (4/4), utt 1 -> 1 (3/4), utt 2 -> 1 (4/4), utt 3 -> 1 (3/4)
    # target 0: follows utt 0 only (no false follow; misses utt 1); target 1: follows 1, 2, 3
    assert g["false_follow_rate"] == pytest.approx((0 + 0.5) / 2)
    assert g["miss_rate"] == pytest.approx((0.5 + 0) / 2)
    assert g["fired_rate"] == 1.0 and g["accuracy_when_fired"] == 0.75


def test_nets_learn_a_separable_toy():
    rng = np.random.default_rng(0)
    y = np.repeat([0, 1], 20)
    feats = rng.normal(size=(40, 12, 3)).astype(np.float32)
    feats[:, :, 0] *= np.where(y == 1, 3.0, 0.3)[:, None]  # class = spread of coefficient 0
    masks = np.ones((40, 12), bool)
    masks[:, 10:] = False
    train = np.stack([np.arange(40) % 4 != k for k in range(2)])
    for name, net in (("tdnn", sid.NetConfig(kind="tdnn", width=8, steps=150, batch=16)),
                      ("dnn", sid.NetConfig(kind="dnn", width=16, context=1, steps=150,
                                            batch=64))):
        cfg = sid.ModelConfig()._replace(**{name: net})
        s = sid.score_model(jax.random.PRNGKey(0), name, feats, masks, y, train, 2, cfg)
        test = ~train[0]
        assert s.shape == (2, 40, 2)
        assert (s[0][test].argmax(-1) == y[test]).mean() >= 0.9


_SPEC = """experiment = "speaker_id"
data = "{data}"
folds = 3
max_per_speaker = 6
speakers = ["jackson", "theo", "nicolas"]
two_speakers = ["jackson", "theo"]
tasks = {tasks}
features = ["mfcc_d_dd"]
models = ["gmm_diag", "svm"]
[gmm]
components = 2
iters = 8
[room]
n_rirs = 2
ism_order = 2
"""


def test_spec_end_to_end(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(_SPEC.format(data=DATA, tasks='["2-speaker-clean", "3-speaker-reverb-10dB"]'))
    out = tmp_path / "out"
    assert cli.main(["run", str(spec), "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    acc = s["accuracy"]
    assert set(acc) == {"2-speaker-clean", "3-speaker-reverb-10dB"}
    for task in acc.values():
        for model in ("gmm_diag", "svm"):
            iv = task[model]["mfcc_d_dd"]
            assert 0 <= iv["low"] <= iv["mean"] <= iv["high"] <= 1 and len(iv["folds"]) == 3
    # the summary's numbers are the per-fold accuracies of folds.csv and the confusion counts
    rows = [r.split(",") for r in (out / "folds.csv").read_text().splitlines()[1:]]
    svm = [float(r[4]) for r in rows if r[0] == "2-speaker-clean" and r[1] == "svm"]
    np.testing.assert_allclose(acc["2-speaker-clean"]["svm"]["mfcc_d_dd"]["folds"], svm)
    assert acc["2-speaker-clean"]["svm"]["mfcc_d_dd"]["mean"] == pytest.approx(np.mean(svm))
    cm = np.asarray(s["confusion"]["2-speaker-clean"]["matrix"])
    np.testing.assert_array_equal(cm.sum(1), [6, 6])
    best = max(v["mfcc_d_dd"]["mean"] for v in acc["2-speaker-clean"].values())
    assert np.trace(cm) / cm.sum() == pytest.approx(best)
    g = s["gate"]["2-speaker-clean"]
    assert g["votes"] == 2 and 0 <= g["false_follow_rate"] <= 1
    assert (out / "confusion.png").stat().st_size > 0
    rows = (out / "accuracy.csv").read_text().splitlines()
    assert rows[0].startswith("task,model,features,mean") and len(rows) == 1 + 2 * 2
    assert "Per-fold GMM accuracy" in (out / "tables.md").read_text()


def _fails(capsys, argv, pattern):
    """`jaxssl run` exits 2 and its error message matches ``pattern``."""
    import re

    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert re.search(pattern, err), err


def test_bad_specs(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text(_SPEC.format(data=DATA, tasks='["2-speakers-clean"]'))
    _fails(capsys, ["run", str(spec), "--quiet"], r"s.toml: tasks: expected '<n>-speaker-clean'")
    spec.write_text(_SPEC.format(data=DATA, tasks='["2-speaker-clean"]').replace(
        "folds = 3", "folds = 7"))
    _fails(capsys, ["run", str(spec), "--quiet", "--out", str(tmp_path / "o")], "folds: 7 folds but speaker 0 has only 6 utterances")
    spec.write_text(_SPEC.format(data=DATA, tasks='["2-speaker-clean"]').replace(
        '"nicolas"]', '"nobody"]'))
    _fails(capsys, ["run", str(spec), "--quiet", "--out", str(tmp_path / "o")], "unknown speaker 'nobody'")
    spec.write_text(_SPEC.format(data=DATA, tasks='["2-speaker-clean"]') + "colour = 1\n")
    _fails(capsys, ["run", str(spec), "--quiet"], r"unknown keys \['colour'\]")
    spec.write_text(_SPEC.format(data=DATA, tasks='["2-speaker-clean"]').replace(
        '"svm"]', '"svm", "hmm"]'))
    _fails(capsys, ["run", str(spec), "--quiet"], r"models: unknown \['hmm'\]")
