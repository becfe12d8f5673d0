"""Does the JAX tail's onset matter? Occluded sources' late energy vs pyroomacoustics.

The JAX tail is gated at the shortest path around the walls (``jax_paths.geodesic``), so an
occluded source's first energy arrives ~20 samples after the straight path, while
pyroomacoustics' first energy (image sources through the doors, ray-traced energy after
``ism_order`` reflections, one-hop scattering) comes ~500+ samples later at 48 kHz. This
script moves the JAX tail's gate without changing the backend: the tail part of a RIR is
``render(...) - render(..., tail=False)`` (the tail is added linearly before the linear
10 Hz high-pass), and it is zeroed before a later time per mic, then added back:

* ``jax``: the default render (gate at the geodesic path);
* ``jax-gate-early``: no tail before the mic's first image-source arrival (first tap of the
  early part above 10 % of its peak; pairs with no early energy keep the geodesic gate);
* ``jax-gate-pra``: an oracle, no tail before pyroomacoustics' own first arrival at that mic;
* ``jax-notail``: the early part alone.

For each it prints what ``evals/diag_backends.py`` prints (its own functions: GCC-PHAT peak
lag agreement with pyroomacoustics on the bank's features, 1-NN room accuracy, onset minus
straight path, early/late energy), on pyroomacoustics' cached RIRs of the scene.

Run: ``JAX_PLATFORMS=cpu python evals/diag_tail_onset.py [scene.toml] [--every 5]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


def gate_tail(full, early, t_gate):
    """``early + tail`` with the tail (``full - early``) zeroed before ``t_gate``.

    Args:
      full, early: ``[M, T]`` RIRs with and without the tail.
      t_gate: ``[M]`` first sample at which the tail may sound.

    Returns:
      ``[M, T]``.
    """
    keep = np.arange(full.shape[-1])[None, :] >= np.asarray(t_gate)[:, None]
    return early + (full - early) * keep


def first_arrival(h, fs, frac=0.1):
    """``[M]`` first tap above ``frac`` of each row's peak in the first 0.15 s, or -1 if the row
    is silent there (the onset rule of ``diag_backends._onset``)."""
    m = np.abs(h[:, : int(0.15 * fs)])
    peak = m.max(axis=1, keepdims=True)
    return np.where(peak[:, 0] > 0, np.argmax(m > frac * peak, axis=1), -1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="scenes/thesis_lab.toml")
    ap.add_argument("--every", type=int, default=5)
    args = ap.parse_args(argv)

    import shapely
    from diag_backends import _gcc_lags, _los, _onset

    from jaxssl import cache
    from jaxssl.acoustics import jax_backend as jb
    from jaxssl.acoustics import render_polygon
    from jaxssl.acoustics import rirs as R
    from jaxssl.scene.scene import load_scene

    print(f"load average {os.getloadavg()[0]:.2f}")
    c0 = time.process_time()
    scene = load_scene(args.scene)
    pp = R.rir_plan(scene, backend="pyroomacoustics")
    idx = np.arange(0, len(pp["paths"]), args.every)
    mic, fs, pos, keys = pp["mic_xyz"], pp["fs"], pp["positions"][idx], pp["keys"][idx]
    corners, walls, floor, ceiling, height = pp["geom"]
    los = np.array([_los(shapely.Polygon(corners), s, mic).all() for s in pos])
    paths = [pp["paths"][i] for i in idx]
    if all(p.exists() for p in paths):
        pra = [cache.load_npz(p)["rir"] for p in paths]
    else:
        pra = list(render_polygon(corners, height, walls, floor, ceiling, mic, pos, fs=fs,
                                  settings=scene.acoustics))
    full = np.asarray(jb.render(corners, height, walls, floor, ceiling, mic, pos, fs=fs,
                                settings=scene.acoustics))
    early = np.asarray(jb.render(corners, height, walls, floor, ceiling, mic, pos, fs=fs,
                                 settings=scene.acoustics, tail=False))
    n = min(full.shape[-1], early.shape[-1])
    full = full[..., :n]
    early = np.pad(early, ((0, 0), (0, 0), (0, n - early.shape[-1])))[..., :n]
    banks = {"pra": pra, "jax": list(full), "jax-gate-early": [], "jax-gate-pra": [],
             "jax-notail": list(early)}
    shift_e, shift_p = [], []
    for i in range(len(pos)):
        geo = _onset(full[i], fs)  # where the default's first energy is
        t_e = first_arrival(early[i], fs)
        t_e = np.where(t_e >= 0, t_e, geo)
        t_p = _onset(np.asarray(pra[i]), fs)
        banks["jax-gate-early"].append(gate_tail(full[i], early[i], t_e))
        banks["jax-gate-pra"].append(gate_tail(full[i], early[i], t_p))
        if not los[i]:
            shift_e.append(np.median(t_e - geo))
            shift_p.append(np.median(t_p - geo))
    print(f"scene {scene.name}: {len(idx)} samples, LOS {los.sum()}, occluded {(~los).sum()}, "
          f"fs {fs}; occluded: gate moved by a median {np.median(shift_e):.0f} samples "
          f"(gate-early) / {np.median(shift_p):.0f} (gate-pra)")

    feats, lags = {}, {}
    for name, h in banks.items():
        feats[name], pairs, max_lag = _gcc_lags(scene, keys, h, mic)
        lags[name] = [None if g is None else np.argmax(g, axis=-1) - max_lag for g in feats[name]]
    keep = [i for i in range(len(idx)) if all(feats[k][i] is not None for k in feats)]
    room = pp["room"][idx][keep]
    print(f"{'rirs':16s} {'1-NN room':>9s} {'=pra LOS':>9s} {'=pra occ':>9s} {'Eearly':>8s} "
          f"{'Elate':>8s} {'onset-direct LOS':>17s} {'occ':>6s} {'late occ dB vs pra':>19s}")
    for name, h in banks.items():
        x = np.stack([feats[name][i].ravel() for i in keep])
        sq = np.sum(x**2, axis=1)
        d = sq[:, None] + sq[None] - 2 * x @ x.T
        np.fill_diagonal(d, np.inf)
        acc = np.mean(room[np.argmin(d, axis=1)] == room)
        agree = []
        for sel in (los, ~los):
            eq = [np.mean(lags[name][i] == lags["pra"][i]) for i in np.flatnonzero(sel)
                  if lags[name][i] is not None and lags["pra"][i] is not None]
            agree.append(np.mean(eq) if eq else np.nan)
        ee, el, dl, do, lo = [], [], [], [], []
        for i, hi in enumerate(h):
            hi = np.asarray(hi)
            on = _onset(hi, fs)
            direct = np.linalg.norm(mic - pos[i], axis=1) / 343.0 * fs + 40
            n1 = int(on.min()) + int(0.02 * fs)
            ee.append(np.sum(hi[:, :n1] ** 2))
            el.append(np.sum(hi[:, n1:] ** 2))
            (dl if los[i] else do).append(np.median(on - direct))
            if not los[i]:  # late energy after pra's own onset + 20 ms, same window both
                n_p = int(_onset(np.asarray(pra[i]), fs).min()) + int(0.02 * fs)
                lo.append(10 * np.log10(np.sum(hi[:, n_p:] ** 2)
                                        / np.sum(np.asarray(pra[i])[:, n_p:] ** 2)))
        print(f"{name:16s} {acc:9.3f} {agree[0]:9.2f} {agree[1]:9.2f} {np.median(ee):8.3f} "
              f"{np.median(el):8.3f} {np.median(dl):17.1f} {np.median(do):6.1f} "
              f"{np.median(lo):+19.1f}")
    print(f"({len(keep)} samples kept by the VAD in every variant; CPU "
          f"{time.process_time() - c0:.0f} s, load average {os.getloadavg()[0]:.2f})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
