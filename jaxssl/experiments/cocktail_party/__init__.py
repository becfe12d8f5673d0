"""The cocktail-party experiment: find and approach one talker among several.

A robot in a 10.5 x 10.5 m office hears three people talking at once and a TV. The one who
says the keyword is the target. It localizes the talkers with SEVD- or GSVD-MUSIC, picks one
(a random peak, the highest peak, or speaker ID + face verification) and drives to them,
straight or with the motion module that keeps away from the others. Reproduces Tables 4 and
6 of Z. Shi, L. Zhang, D. Wang, "Audio-visual sound source localization and tracking based
on mobile robot for the cocktail party problem", Applied Sciences 13(10), 6056, 2023, in
simulation (WER is replaced by the SI-SDR of a beam on the target).

Run: ``jaxssl run evals/cocktail_party.toml [--episodes N] [--out DIR]`` (``--help``).
"""

from __future__ import annotations

import argparse
import glob
import json
import time
from pathlib import Path

import jax
import numpy as np
import scipy.io.wavfile

from jaxssl.experiments.cocktail_party import report, scene, voice
from jaxssl.experiments.cocktail_party.episode import ARMS, Setup, run_batch
from jaxssl.experiments.cocktail_party.music import (
    Sources,
    active_sources,
    gsvd_music,
    noise_covariance,
    sevd_music,
    window_covariances,
)
from jaxssl.experiments.cocktail_party.spec import SPEAKERS, Spec, load_spec

__all__ = ["main", "run", "prepare", "load_spec", "Spec", "SPEAKERS", "ARMS", "sevd_music", "gsvd_music",
           "noise_covariance", "window_covariances", "active_sources", "Sources"]

_ROOT = Path(__file__).resolve().parents[3]


def _parser():
    p = argparse.ArgumentParser(
        prog="jaxssl run SPEC.toml", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, help="number of episodes (spec: episodes)")
    p.add_argument("--out", help="output folder (spec: out, relative to the spec)")
    p.add_argument("--seed", type=int, help="base seed (spec: seed)")
    p.add_argument("--batch", type=int, help="episodes rendered together (spec: batch)")
    p.add_argument("--backend", choices=["jax", "pyroomacoustics"], help="room.backend")
    p.add_argument("--array", choices=sorted(scene.ARRAYS), help="array.kind")
    p.add_argument("--checkpoint-every", type=int, default=4, metavar="K",
                   help="write the outputs of the episodes done so far every K batches")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _speakers_dir(spec: Spec) -> Path:
    given = spec.sources["speakers_dir"]
    cands = [spec.resolve(given)] if given else [
        _ROOT / "scenes" / "speakers", _ROOT.parent / "shared" / "data" / "speakers"]
    for c in cands:
        if c.is_dir():
            return c
    raise ValueError(f"{spec.path}: key 'sources.speakers_dir': no Free Spoken Digit Dataset "
                     f"folder (one sub-folder per speaker) at {[str(c) for c in cands]}")


def _tv_clips(spec: Spec) -> list[np.ndarray]:
    d = spec.resolve(spec.sources["tv_clips_dir"]) if spec.sources["tv_clips_dir"] \
        else _ROOT / "scenes" / "speech"
    files = sorted(glob.glob(str(d / "*.wav")))
    if not files:
        raise ValueError(f"{spec.path}: key 'sources.tv_clips_dir': no .wav files in {d}")
    clips = []
    for f in files:
        fs, x = scipy.io.wavfile.read(f)
        if fs != voice.FS:
            continue
        x = x.astype(np.float64)
        clips.append((x / max(np.sqrt(np.mean(x**2)), 1e-12)).astype(np.float32))
    if not clips:
        raise ValueError(f"{spec.path}: key 'sources.tv_clips_dir': no 16 kHz clip in {d}")
    return clips


def prepare(spec: Spec):
    """Load the voices, train the speaker GMMs and build the :class:`Setup`."""
    so, vo = spec.sources, spec.voice
    root = _speakers_dir(spec)
    names = so["speakers"]
    train = [list(voice.load_utterances(root, n, range(*vo["train_indices"])).values())
             for n in names]
    gmms = voice.train_speakers(jax.random.PRNGKey(spec.top["seed"]), train,
                                n_components=vo["n_components"], n_iter=vo["n_iter"])
    words, keywords = [], []
    for n in names:
        u = voice.load_utterances(root, n, range(*vo["scene_indices"]))
        keywords.append([x for (d, _), x in u.items() if d == so["keyword_digit"]])
        words.append([x for (d, _), x in u.items() if d != so["keyword_digit"]])
    return Setup(spec, gmms, words, keywords, _tv_clips(spec))


def _draw(spec: Spec, setup: Setup, k: int) -> scene.Episode:
    so = spec.sources
    tgt = so["keyword_speaker"]
    return scene.draw_episode(
        scene.rng_of(spec.top["seed"], k, 0), size=spec.room["size"][:2],
        n_talkers=so["n_talkers"], n_speakers=len(so["speakers"]),
        min_separation=so["min_separation_m"], wall_margin=so["wall_margin_m"], fov=setup.fov,
        target_speaker=so["speakers"].index(tgt) if tgt else None)


def run(spec: Spec, *, progress: bool = True, checkpoint=None,
        checkpoint_every: int = 0) -> tuple[dict, dict]:
    """Run every episode of ``spec``; returns (summary, concatenated per-episode results).

    ``checkpoint(summary, results)`` is called every ``checkpoint_every`` batches with the
    episodes done so far (so a long run leaves readable results while it goes)."""
    from tqdm import tqdm

    t0 = time.time()
    setup = prepare(spec)
    n, B = spec.top["episodes"], spec.top["batch"]
    e0 = _draw(spec, setup, 0)
    rir = setup.renderer(np.repeat(setup.mic_world(e0.start)[None], B, 0),
                         np.repeat(setup.sources_xyz(e0)[None], B, 0), np.arange(B))
    room = {"rt60_sabine_s": spec.room["rt60_s"],
            "absorption": setup.renderer.material["absorption"],
            "t30_measured_s": setup.renderer.t30(rir[0, 0, 0]), "backend": spec.room["backend"]}
    parts, examples = [], []
    bar = tqdm(total=n, desc="cocktail_party episodes", disable=not progress, unit="ep")

    def summary_of(parts):
        res = _concat(parts)
        res["examples"] = examples
        s = report.summarize(res, n_boot=spec.metrics["bootstrap"], seed=spec.top["seed"])
        s["room"] = room
        s["runtime_s"] = round(time.time() - t0, 1)
        return s, res

    for j, lo in enumerate(range(0, n, B)):
        ks = list(range(lo, min(n, lo + B)))
        eps = [_draw(spec, setup, k) for k in ks]
        r = run_batch(setup, ks, eps)
        r["episode"] = np.array(ks)
        r["target"] = np.array([e.target for e in eps])
        for arm in ARMS:
            r[arm]["locked_is_target"] = r[arm]["locked"] == r["target"]
        if len(examples) < 2:
            examples += _examples(eps, ks, r, 2 - len(examples))
        parts.append(r)
        bar.update(len(ks))
        if checkpoint is not None and checkpoint_every and (j + 1) % checkpoint_every == 0 \
                and lo + B < n:
            checkpoint(*summary_of(parts))
    bar.close()
    return summary_of(parts)


def _examples(eps, ks, r, k):
    """Episodes for the trajectory figure: the target outside / between the others."""
    out = []
    for i, ep in enumerate(eps):
        if not (r["id_motion"]["locked_is_target"][i] and r["id_straight"]["locked_is_target"][i]):
            continue
        out.append({"episode": ks[i], "talkers": ep.talkers, "target": ep.target, "tv": ep.tv,
                    "start": ep.start,
                    "trail": {a: r[a]["trail"][i] for a in ("id_motion", "id_straight")}})
        if len(out) == k:
            break
    return out


def _concat(parts):
    res = {"episode": np.concatenate([p["episode"] for p in parts]),
           "target": np.concatenate([p["target"] for p in parts]),
           "who_correct": np.concatenate([p["who_correct"] for p in parts]),
           "doa": {k: np.concatenate([p["doa"][k] for p in parts]) for k in parts[0]["doa"]}}
    for arm in ARMS:
        res[arm] = {k: np.concatenate([p[arm][k] for p in parts]) for k in parts[0][arm]
                    if k != "trail"}
    return res


def main(spec_path: Path, argv: list[str]) -> int:
    """``jaxssl run SPEC.toml [options]`` for ``experiment = "cocktail_party"``."""
    args = _parser().parse_args(argv)
    over = {k: v for k, v in (("episodes", args.episodes), ("seed", args.seed),
                              ("batch", args.batch), ("room.backend", args.backend),
                              ("array.kind", args.array)) if v is not None}
    spec = load_spec(spec_path, over)
    out = Path(args.out) if args.out else spec.resolve(spec.top["out"])
    meta = {"name": spec.top["name"], "spec": str(spec_path), "seed": spec.top["seed"],
            "array": spec.array["kind"], "room_size": spec.room["size"],
            "speakers": list(spec.sources["speakers"]), "episodes_requested": spec.top["episodes"]}
    summary, res = run(spec, progress=not args.quiet,
                       checkpoint=lambda s, r: report.write_outputs(out, r, s, meta),
                       checkpoint_every=args.checkpoint_every)
    files = report.write_outputs(out, res, summary, meta)
    s = summary["arms"]
    print(f"{'arm':<13} {'success':>22} {'distance m':>20} {'SI-SDR dB':>22}")
    for arm in ARMS:
        cells = [f"{s[arm][m]['mean']:.3f} [{s[arm][m]['low']:.3f}, {s[arm][m]['high']:.3f}]"
                 for m in ("success", "distance_m", "si_sdr_db")]
        print(f"{arm:<13} {cells[0]:>22} {cells[1]:>20} {cells[2]:>22}")
    print(json.dumps({"doa": summary["doa"], "keyword_speaker_id":
                      summary["keyword_speaker_id"]}))
    print("wrote", ", ".join(str(f) for f in files))
    return 0
