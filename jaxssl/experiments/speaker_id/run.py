"""``jaxssl run evals/speaker_id.toml``: active-speaker identification on real voices.

For every task (speakers, clean or reverberant + noisy), feature set and
model, 10-fold cross-validation split by utterance (and the corpus's upstream
test split as a second check); accuracies with 95 % t-intervals over folds;
the identification gate (follow only when the models agree); tables (CSV,
JSON, markdown) and a confusion-matrix figure.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
import zlib
from pathlib import Path

import jax
import numpy as np
import scipy.stats
from tqdm import tqdm

from jaxssl import cache
from jaxssl.experiments.speaker_id.corpus import fold_ids, load_corpus, upstream_test_mask
from jaxssl.experiments.speaker_id.features import FEATURE_SETS, FeatureConfig, corpus_features
from jaxssl.experiments.speaker_id.models import score_model
from jaxssl.experiments.speaker_id.reverb import reverberate, rir_bank
from jaxssl.experiments.speaker_id.spec import load_spec

__all__ = ["main", "fold_interval", "gate_rates"]


def fold_interval(values, level: float = 0.95) -> dict:
    """Mean and two-sided Student-t interval ``{mean, low, high}`` over folds, clipped to [0, 1]."""
    v = np.asarray(values, float)
    m = float(v.mean())
    if v.size < 2:
        return {"mean": m, "low": m, "high": m}
    half = scipy.stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size)
    return {"mean": m, "low": max(0.0, m - half), "high": min(1.0, m + half)}


def gate_rates(votes, labels, n_speakers: int, threshold: float) -> dict:
    """The follow gate: follow target ``s`` only when >= ``threshold`` of the votes name ``s``.

    Args:
      votes: int ``[V, U]`` predicted speaker of each utterance by each of V
        (model, features) pairs.
      labels: int ``[U]`` true speakers.
      threshold: agreement needed (the paper's 93.75 %).

    Returns:
      dict: ``false_follow_rate`` (a non-target utterance followed as the
      target, averaged over targets), ``miss_rate`` (a target utterance not
      followed), ``fired_rate`` (gate fired at all) and ``accuracy_when_fired``.
    """
    votes, labels = np.asarray(votes), np.asarray(labels)
    counts = np.stack([(votes == s).sum(0) for s in range(n_speakers)])  # [S, U]
    top = counts.argmax(0)
    fired = counts.max(0) >= threshold * votes.shape[0]
    ff, miss = [], []
    for s in range(n_speakers):
        follow = fired & (top == s)
        ff.append(float(follow[labels != s].mean()))
        miss.append(float((~follow[labels == s]).mean()))
    acc = float((top[fired] == labels[fired]).mean()) if fired.any() else float("nan")
    return {"false_follow_rate": float(np.mean(ff)), "miss_rate": float(np.mean(miss)),
            "fired_rate": float(fired.mean()), "accuracy_when_fired": acc,
            "threshold": threshold, "votes": int(votes.shape[0])}


def _parser():
    p = argparse.ArgumentParser(prog="jaxssl run SPEC (speaker_id)",
                                description="Speaker identification: GMM/SVM/DNN/TDNN on "
                                            "MFCC/GFCC, k-fold by utterance.")
    p.add_argument("--out", default=None, help="output folder (default: the spec's 'out')")
    p.add_argument("--max-per-speaker", type=int, default=None,
                   help="utterances per speaker (default: the spec's)")
    p.add_argument("--folds", type=int, default=None, help="folds (default: the spec's)")
    p.add_argument("--tasks", default=None, help="comma-separated task names to run")
    p.add_argument("--no-figures", action="store_true", help="skip the confusion figure")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _task_audio(spec, task, corpus, idx, rirs):
    audio, lengths = corpus.audio[idx], corpus.lengths[idx]
    if task.snr_db is None:
        return audio, lengths
    seed = spec.seed + zlib.crc32(task.name.encode()) % 100000
    out, ln, _ = reverberate(seed, audio, lengths, rirs, fs=corpus.fs, snr_db=task.snr_db,
                             noise_color=spec.room.noise_color)
    return out, ln


def main(spec_path, argv) -> int:
    """Run the speaker-identification spec; writes summary.json, CSVs, tables.md, confusion.png."""
    args = _parser().parse_args(argv)
    spec = load_spec(spec_path)
    if args.max_per_speaker is not None:
        spec = spec._replace(max_per_speaker=args.max_per_speaker)
    if args.folds is not None:
        spec = spec._replace(folds=args.folds)
    tasks = spec.tasks
    if args.tasks:
        want = args.tasks.split(",")
        unknown = [t for t in want if t not in {x.name for x in tasks}]
        if unknown:
            raise ValueError(f"--tasks: {unknown} not in the spec's tasks "
                             f"{[t.name for t in tasks]}")
        tasks = tuple(t for t in tasks if t.name in want)
    out = Path(args.out) if args.out else spec.out
    out.mkdir(parents=True, exist_ok=True)
    corpus = load_corpus(spec.data, spec.speakers, max_per_speaker=spec.max_per_speaker,
                         max_seconds=spec.max_seconds)
    names = corpus.speakers
    for s in spec.two_speakers:
        if s not in names:
            raise ValueError(f"{spec.path}: two_speakers: {s!r} is not a speaker folder of "
                             f"{spec.data} (have {list(names)})")
    rirs = None
    if any(t.snr_db is not None for t in tasks):
        rirs, _ = rir_bank(spec.seed, spec.room, corpus.fs)
    acc, ups, fold_rows, gates, confusions = {}, {}, [], {}, {}
    n_steps = len(tasks) * len(spec.features) * len(spec.models)
    bar = tqdm(total=n_steps, disable=args.quiet, desc="speaker_id")
    t0 = time.time()
    for ti, task in enumerate(tasks):
        if task.n_speakers == 2:
            members = spec.two_speakers
        elif task.n_speakers <= len(names):
            members = names[: task.n_speakers]
        else:
            raise ValueError(f"{spec.path}: tasks: {task.name!r} needs {task.n_speakers} speakers, "
                             f"the corpus has {len(names)}")
        ids = [names.index(s) for s in members]
        idx = np.flatnonzero(np.isin(corpus.speaker, ids))
        labels = np.array([ids.index(int(s)) for s in corpus.speaker[idx]])  # `members` order
        audio, lengths = _task_audio(spec, task, corpus, idx, rirs)
        try:
            folds = fold_ids(spec.seed, labels, spec.folds)
        except ValueError as e:
            raise ValueError(f"{spec.path}: {e} (task {task.name!r})") from None
        train = [folds != k for k in range(spec.folds)]
        up_test = upstream_test_mask(corpus.index[idx])
        use_up = spec.upstream_split and up_test.any() and (~up_test).any()
        if use_up:
            train.append(~up_test)
        train = np.stack(train)
        votes, conf_src = [], None
        acc[task.name], ups[task.name] = {}, {}
        for fi, fname in enumerate(spec.features):
            kind, nd = FEATURE_SETS[fname]
            fcfg = FeatureConfig(fs=corpus.fs, kind=kind, n_deltas=nd)
            feats, masks = corpus_features(audio, lengths, fcfg)
            for mi, model in enumerate(spec.models):
                key = jax.random.fold_in(jax.random.PRNGKey(spec.seed), ti * 1000 + fi * 100 + mi)
                scores = score_model(key, model, feats, masks, labels, train, len(ids),
                                     spec.model_cfg)
                pred = np.full(labels.shape, -1)
                per_fold = []
                for k in range(spec.folds):
                    te = folds == k
                    pred[te] = scores[k][te].argmax(-1)
                    per_fold.append(float((pred[te] == labels[te]).mean()))
                    fold_rows.append([task.name, model, fname, k + 1, per_fold[-1]])
                iv = fold_interval(per_fold)
                acc[task.name].setdefault(model, {})[fname] = {**iv, "folds": per_fold}
                if use_up:
                    up_pred = scores[-1][up_test].argmax(-1)
                    ups[task.name].setdefault(model, {})[fname] = float(
                        (up_pred == labels[up_test]).mean())
                votes.append(pred)
                if conf_src is None or iv["mean"] > conf_src[0]:
                    conf_src = (iv["mean"], model, fname, pred.copy())
                bar.update(1)
        gates[task.name] = gate_rates(np.stack(votes), labels, len(ids), spec.gate_threshold)
        cm = np.zeros((len(ids), len(ids)), int)
        np.add.at(cm, (labels, conf_src[3]), 1)
        confusions[task.name] = {"model": conf_src[1], "features": conf_src[2],
                                 "speakers": list(members), "matrix": cm.tolist()}
        _write_outputs(out, spec, names, corpus, acc, ups, fold_rows, gates, confusions,
                       time.time() - t0, figures=not args.no_figures)  # after every task
    bar.close()
    if not args.quiet:
        print(f"speaker_id: wrote {out}/summary.json, accuracy.csv, folds.csv, tables.md")
    return 0


def _write_outputs(out, spec, names, corpus, acc, ups, fold_rows, gates, confusions, seconds,
                   *, figures):
    summary = {
        "experiment": "speaker_id",
        "spec": str(spec.path),
        "accuracy": acc,
        "upstream_split_accuracy": ups,
        "gate": gates,
        "confusion": confusions,
        "config": {"folds": spec.folds, "max_per_speaker": spec.max_per_speaker,
                   "max_seconds": spec.max_seconds, "speakers": list(names),
                   "two_speakers": list(spec.two_speakers), "seed": spec.seed,
                   "fs": corpus.fs, "utterances": int(corpus.audio.shape[0]),
                   "models": list(spec.models), "features": list(spec.features),
                   "model_config": _jsonable(spec.model_cfg._asdict()),
                   "room": _jsonable(spec.room._asdict())},
        "seconds": round(seconds, 1),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    _write_tables(out, acc, ups, fold_rows, gates, spec)
    if figures:
        _confusion_figure(out / "confusion.png", confusions)


def _jsonable(d):
    return {k: (v._asdict() if hasattr(v, "_asdict") else v) for k, v in d.items()}


def _write_tables(out, acc, ups, fold_rows, gates, spec):
    with (out / "accuracy.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "model", "features", "mean", "low", "high", "upstream_split"])
        for task, by_model in acc.items():
            for model, by_feat in by_model.items():
                for feat, iv in by_feat.items():
                    w.writerow([task, model, feat, f"{iv['mean']:.4f}", f"{iv['low']:.4f}",
                                f"{iv['high']:.4f}", f"{ups[task].get(model, {}).get(feat, '')}"])
    with (out / "folds.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["task", "model", "features", "fold", "accuracy"])
        w.writerows(fold_rows)
    lines = [f"# Speaker identification ({spec.folds}-fold CV by utterance, 95 % t-intervals)", ""]
    for task, by_model in acc.items():
        feats = list(next(iter(by_model.values())))
        lines += [f"## {task}", "", "| model | " + " | ".join(feats) + " |",
                  "|---|" + "---|" * len(feats)]
        for model, by_feat in by_model.items():
            cells = [f"{100 * by_feat[f]['mean']:.1f} [{100 * by_feat[f]['low']:.1f}, "
                     f"{100 * by_feat[f]['high']:.1f}]" for f in feats]
            lines.append(f"| {model} | " + " | ".join(cells) + " |")
        g = gates[task]
        lines += ["", f"Gate ({100 * g['threshold']:.2f} % of {g['votes']} votes): false-follow "
                      f"{100 * g['false_follow_rate']:.2f} %, miss {100 * g['miss_rate']:.1f} %, "
                      f"fired {100 * g['fired_rate']:.1f} %, accuracy when fired "
                      f"{100 * g['accuracy_when_fired']:.2f} %", ""]
        gmm = [m for m in by_model if m.startswith("gmm_")]
        if gmm:
            lines += [f"Per-fold GMM accuracy (%), as the paper's Table 1 ({task}):", "",
                      "| k | " + " | ".join(f"{m[4:]} {f}" for f in feats for m in gmm) + " |",
                      "|---|" + "---|" * (len(gmm) * len(feats))]
            for k in range(spec.folds):
                lines.append(f"| {k + 1} | " + " | ".join(
                    f"{100 * by_model[m][f]['folds'][k]:.1f}" for f in feats for m in gmm) + " |")
            lines.append("")
    (out / "tables.md").write_text("\n".join(lines) + "\n")


def _confusion_figure(path, confusions):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(confusions)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 3.6), squeeze=False)
    for ax, (task, c) in zip(axes[0], confusions.items(), strict=False):
        m = np.asarray(c["matrix"], float)
        m = m / np.maximum(m.sum(1, keepdims=True), 1)
        ax.imshow(m, vmin=0, vmax=1, cmap="Blues")
        for i in range(m.shape[0]):
            for j in range(m.shape[1]):
                ax.text(j, i, f"{100 * m[i, j]:.0f}", ha="center", va="center", fontsize=7,
                        color="white" if m[i, j] > 0.5 else "black")
        ax.set_xticks(range(len(c["speakers"])), c["speakers"], rotation=60, fontsize=7)
        ax.set_yticks(range(len(c["speakers"])), c["speakers"], fontsize=7)
        ax.set_title(f"{task}\n{c['model']} / {c['features']}", fontsize=8)
        ax.set_xlabel("predicted", fontsize=7)
    axes[0][0].set_ylabel("true (row %)", fontsize=7)
    fig.tight_layout()
    cache.save_figure(fig, path, dpi=130)
    plt.close(fig)
