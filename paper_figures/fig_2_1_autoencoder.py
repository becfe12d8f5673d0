"""Figure 2.1 of the thesis: (a) a log spectrum, (b) its auto-encoder reconstruction, (c) the
binary map of pixels whose relative reconstruction error exceeds 5 % (black).

Spectra come from a SampleBank (``--bank`` file, or ``--scene``, built or loaded from the cache
by ``jaxssl.data.build_bank``) when one is given, else from synthetic speech-like spectra
(``jaxssl.nn.synthetic``); the title says which. Parameters come from ``--params`` (a
checkpoint written by ``jaxssl.nn.autoencoder.save``/``train``) or are trained here on the
thesis's held-out policy (``--n-train`` samples of the source, all channels; cached), and the
spectrum shown is from a sample that was not used for training.

Usage:
  .venv/bin/python paper_figures/fig_2_1_autoencoder.py --out fig_2_1.png
  .venv/bin/python paper_figures/fig_2_1_autoencoder.py --scene scenes/thesis_lab.toml \
      --params ~/.cache/jaxssl/autoencoder/<hash>.msgpack --sample 3 --channel 0
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxssl.nn import autoencoder as ae  # noqa: E402
from jaxssl.nn.synthetic import synthetic_spectra  # noqa: E402


def load_source(scene: str | None, n_synthetic: int, n_mics: int, bank_path: str | None = None):
    """``(spectra uint8 [n, n_mics, 255, 255], label, fs)`` from a bank if given, else synthetic."""
    if bank_path:
        from jaxssl.data import load_bank
        bank = load_bank(Path(bank_path).expanduser())
        name = bank.meta.get("scene", Path(bank_path).stem) if isinstance(bank.meta, dict) else ""
        return np.asarray(bank.features["spectrum"]), f"bank: {name}", int(bank.fs)
    if scene:
        try:
            from jaxssl.data import build_bank
            from jaxssl.scene import load_scene
            sc = load_scene(scene)
            bank = build_bank(sc)  # default features: the same cache entry as the experiments
            return np.asarray(bank.features["spectrum"]), f"bank: {sc.name}", sc.fs
        except (ImportError, AttributeError) as e:  # bank stage not available in this checkout
            print(f"fig_2_1: no SampleBank ({e}); using synthetic spectra", file=sys.stderr)
    return synthetic_spectra(0, n_synthetic, n_mics=n_mics), "synthetic spectra", 48000


def relative_error_map(x, r, threshold=0.05):
    """Boolean map of pixels with ``|r - x| / x > threshold`` (x floored at 1/255)."""
    return np.abs(r - x) / np.maximum(x, 1.0 / 255) > threshold


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", help="scene TOML whose SampleBank supplies the spectra")
    ap.add_argument("--bank", help="a SampleBank file (jaxssl.data.load_bank) instead of --scene")
    ap.add_argument("--params", help="auto-encoder checkpoint (default: train one here)")
    ap.add_argument("--config", default="compact", choices=sorted(ae.CONFIGS))
    ap.add_argument("--n-train", type=int, default=35, help="held-out training samples")
    ap.add_argument("--steps", type=int, default=ae.DEFAULT_STEPS)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--n-synthetic", type=int, default=45, help="synthetic samples if no bank")
    ap.add_argument("--n-mics", type=int, default=16, help="synthetic channels if no bank")
    ap.add_argument("--sample", type=int, default=0, help="index into the stream (not trained)")
    ap.add_argument("--channel", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="fig_2_1_autoencoder.png",
                    help="figure file; its suffix (.png, .pdf, .svg) sets the format")
    ap.add_argument("--dpi", type=float, default=150)
    a = ap.parse_args(argv)

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec, label, fs = load_source(a.scene, a.n_synthetic, a.n_mics, a.bank)
    train_idx, stream_idx = ae.select_training("held_out", spec.shape[0],
                                               key=jax.random.key(a.seed), n_held_out=a.n_train)
    if a.params:
        params = ae.load(Path(a.params).expanduser())
    else:
        x, groups = ae.spectra_of(spec, train_idx)
        params = ae.train(jax.random.key(a.seed), x, config=a.config, steps=a.steps, lr=a.lr,
                          groups=groups, fs=fs)
    if not 0 <= a.sample < len(stream_idx):
        raise SystemExit(f"--sample: expected 0..{len(stream_idx) - 1}")
    if not 0 <= a.channel < spec.shape[1]:
        raise SystemExit(f"--channel: expected 0..{spec.shape[1] - 1}")
    s = spec[stream_idx[a.sample], a.channel]
    x = s.astype(np.float64) / 255
    r = np.asarray(ae.reconstruct(params, s), np.float64)
    bad = relative_error_map(x, r)

    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2), constrained_layout=True)
    khz = 254 * fs / 1024 / 1000
    ms = 254 * 32 / fs * 1000
    ext = (0, ms, 0, khz)
    for ax, img, title, cmap in ((axes[0], x, "(a) original, normalised to [0, 1]", "magma"),
                                 (axes[1], r, f"(b) reconstruction ({params.config.name})",
                                  "magma"),
                                 (axes[2], ~bad, f"(c) rel. error > 5 %: {bad.mean():.1%} black",
                                  "gray")):
        ax.imshow(img, origin="lower", aspect="auto", cmap=cmap, extent=ext,
                       vmin=0, vmax=1, interpolation="nearest")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("time (ms)")
    axes[0].set_ylabel("frequency (kHz)")
    fig.colorbar(axes[1].images[0], ax=axes[:2], shrink=0.8)
    fig.suptitle(f"Fig. 2.1 - spectrum auto-encoder on {label} "
                 f"(stream sample {stream_idx[a.sample]}, channel {a.channel})")
    fig.savefig(a.out, dpi=a.dpi)
    print(f"wrote {a.out}: {label}, {bad.mean():.1%} of pixels with relative error > 5 %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
