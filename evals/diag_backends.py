"""Diagnose backend differences on a scene: pyroomacoustics vs the JAX backend, per sample.

For a subset of a scene's sample positions (default scenes/thesis_lab.toml, every 5th
sample) this loads / renders the RIRs with both backends and reports, per variant of the JAX
backend (cached bank RIRs, fresh default render, ``tail=False``, ``diffraction=True``):

* line of sight (plan view, source to every mic) from the acoustic polygon;
* first arrival per mic (first tap above 10 % of the early peak) vs the straight path;
* early (onset .. onset + 20 ms) and late (after) RIR energy;
* GCC-PHAT peak-lag agreement with pyroomacoustics of the bank's GCC features
  (``jaxssl.data.bank.mix_sample`` + ``jaxssl.doa.gcc_features``: same speech, noise and
  VAD as the bank), split into line-of-sight and occluded sources, and each backend's
  agreement with the lag of the straight (free-field) path.

Run: ``JAX_PLATFORMS=cpu python evals/diag_backends.py [scene.toml] [--every 5]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _los(poly, src, mic_xyz):
    import shapely

    return np.array([poly.contains(shapely.LineString([src[:2], m[:2]])) for m in mic_xyz])


def _onset(h, fs, frac=0.1):
    m = np.abs(h[:, : int(0.15 * fs)])
    return np.argmax(m > frac * m.max(axis=1, keepdims=True), axis=1)


def _gcc_lags(scene, keys, rirs, mic_xyz):
    """Peak lag per (sample, pair) of the bank's GCC-PHAT features (None: VAD drop)."""
    import jax.numpy as jnp

    from jaxssl import arrays, doa
    from jaxssl.data.bank import feature_params, mix_sample
    from jaxssl.scene import noise as noise_mod

    fs = int(scene.fs)
    mixing = noise_mod.diffuse_mixing(mic_xyz, fs, int(noise_mod.NOISE_DEFAULTS["nfft"]))
    max_lag = feature_params(mic_xyz, fs)["max_lag"]
    pairs = arrays.mic_pairs(len(mic_xyz))
    out = []
    for k, h in zip(keys, rirs, strict=True):
        _, cut, _ = mix_sample(k, h, mic_xyz, scene, mixing=mixing)
        if cut is None:
            out.append(None)
            continue
        g = np.asarray(doa.gcc_features(jnp.asarray(cut), pairs, max_lag=max_lag))
        out.append(g)
    return out, np.asarray(pairs), max_lag


def _free_lags(src, mic_xyz, pairs, fs, c=343.0):
    d = np.linalg.norm(mic_xyz - src, axis=1) / c * fs
    return d[pairs[:, 0]] - d[pairs[:, 1]]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default="scenes/thesis_lab.toml")
    ap.add_argument("--every", type=int, default=5)
    ap.add_argument("--variants", default="cached,default,directional,notail,pra-ism")
    args = ap.parse_args(argv)

    import shapely

    from jaxssl import cache
    from jaxssl.acoustics import jax_backend as jb
    from jaxssl.acoustics import rirs as R
    from jaxssl.scene.scene import load_scene

    scene = load_scene(args.scene)
    pp = R.rir_plan(scene, backend="pyroomacoustics")
    pj = R.rir_plan(scene, backend="jax")
    idx = np.arange(0, len(pp["paths"]), args.every)
    mic = pp["mic_xyz"]
    fs = pp["fs"]
    pos = pp["positions"][idx]
    keys = pp["keys"][idx]
    corners, walls, floor, ceiling, height = pp["geom"]
    poly = shapely.Polygon(corners)
    los = np.array([_los(poly, s, mic).all() for s in pos])
    print(f"scene {scene.name}: {len(idx)} samples (every {args.every}), {len(corners)} walls, "
          f"fs {fs}, {len(mic)} mics; line of sight to all mics: {los.sum()}, occluded: "
          f"{(~los).sum()}")
    print(f"mic_xyz[0] {mic[0]}, centre {mic.mean(0)}, equal in both plans: "
          f"{np.array_equal(pp['mic_xyz'], pj['mic_xyz'])}; positions equal: "
          f"{np.array_equal(pp['positions'], pj['positions'])}")

    def load(paths):
        missing = [p for p in paths if not p.exists()]
        if missing:
            return None
        return [cache.load_npz(p)["rir"] for p in paths]

    banks = {"pra": load([pp["paths"][i] for i in idx])}
    if banks["pra"] is None:
        from jaxssl.acoustics import render_polygon
        banks["pra"] = list(render_polygon(corners, height, walls, floor, ceiling, mic, pos,
                                           fs=fs, settings=scene.acoustics))
    kw = {"default": {}, "notail": {"tail": False}, "diffraction": {"diffraction": True},
          "eyring": {"decay": "eyring"}, "directional": {"decay": "directional"},
          "2.5d": {"decay": "2.5d"}, "2.5d-phys": {"decay": "2.5d", "pra_level": False}}
    for v in args.variants.split(","):
        t0 = time.perf_counter()
        if v == "pra-ism":  # pyroomacoustics image sources only (no ray tracing)
            from jaxssl.acoustics import render_polygon
            st = dict(ism_order=scene.acoustics.ism_order, ray_tracing=False,
                      air_absorption=scene.acoustics.air_absorption,
                      rir_max_len_s=scene.acoustics.rir_max_len_s)
            banks["pra-ism"] = [render_polygon(corners, height, walls, floor, ceiling, mic,
                                               s[None], fs=fs, settings=st)[0] for s in pos]
            print(f"  pra-ism: {time.perf_counter() - t0:.1f} s")
            continue
        if v == "cached":
            h = load([pj["paths"][i] for i in idx])
            if h is None:
                continue
        else:
            h = list(jb.render(corners, height, walls, floor, ceiling, mic, pos, fs=fs,
                               settings=scene.acoustics, **kw[v]))
        banks["jax-" + v] = h
        print(f"  jax-{v}: {time.perf_counter() - t0:.1f} s")

    lags, pairs, max_lag = {}, None, None
    feats = {}
    for name, h in banks.items():
        feats[name], pairs, max_lag = _gcc_lags(scene, keys, h, mic)
        lags[name] = [None if g is None else np.argmax(g, axis=-1) - max_lag
                      for g in feats[name]]
    room = pp["room"][idx]
    print("\nleave-one-out 1-NN room accuracy on the GCC-PHAT features (Euclidean, samples "
          "kept by the VAD in every variant):")
    keep = [i for i in range(len(idx)) if all(feats[n][i] is not None for n in feats)]
    for name in feats:
        x = np.stack([feats[name][i].ravel() for i in keep])
        sq = np.sum(x**2, axis=1)
        d = sq[:, None] + sq[None] - 2 * x @ x.T
        np.fill_diagonal(d, np.inf)
        acc = np.mean(room[keep][np.argmin(d, axis=1)] == room[keep])
        print(f"  {name:18s} {acc:.3f} ({len(keep)} samples)")
    free = np.stack([np.round(_free_lags(s, mic, pairs, fs)) for s in pos])
    print(f"\nGCC-PHAT peak lag (max_lag {max_lag}, {len(pairs)} pairs): fraction of "
          "(sample, pair) cells equal to pyroomacoustics' / to the free-field lag (+-1)")
    print("(=ism: equal to the lag of pyroomacoustics' image sources alone, variant pra-ism); "
          "median energies per sample (sum over mics) before / after onset + 20 ms; median "
          "first arrival minus the straight path (samples)")
    print(f"{'rirs':18s} {'=pra LOS':>9s} {'=pra occ':>9s} {'free LOS':>9s} {'free occ':>9s}"
          f" {'=ism LOS':>9s} {'=ism occ':>9s}"
          f" {'Eearly':>8s} {'Elate':>8s} {'onset-direct LOS':>17s} {'occ':>6s}")
    for name, h in banks.items():
        row = []
        for ref_l in ("pra", "free", "pra-ism"):
            for sel in (los, ~los):
                eq = []
                for i in np.flatnonzero(sel):
                    a = lags[name][i]
                    if ref_l not in lags and ref_l != "free":
                        break
                    b = free[i] if ref_l == "free" else lags[ref_l][i]
                    if a is None or b is None:
                        continue
                    eq.append(np.abs(a - b) <= (1 if ref_l == "free" else 0))
                row.append(np.mean(eq) if eq else np.nan)
        ee, el, dl, do = [], [], [], []
        for i, hi in enumerate(h):
            on = _onset(hi, fs)
            direct = np.linalg.norm(mic - pos[i], axis=1) / 343.0 * fs + 40
            n0 = int(on.min())
            n1 = n0 + int(0.02 * fs)
            ee.append(np.sum(hi[:, :n1] ** 2))
            el.append(np.sum(hi[:, n1:] ** 2))
            (dl if los[i] else do).append(np.median(on - direct))
        print(f"{name:18s} {row[0]:9.2f} {row[1]:9.2f} {row[2]:9.2f} {row[3]:9.2f} "
              f"{row[4]:9.2f} {row[5]:9.2f} "
              f"{np.median(ee):8.3f} {np.median(el):8.3f} {np.median(dl):17.1f} "
              f"{np.median(do):6.1f}")


if __name__ == "__main__":
    main()
