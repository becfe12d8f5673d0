"""Where does the HARAM+AE arm lose the room? A measured diagnosis on the thesis bank.

For each feature pipeline on the ``evals/thesis.toml`` bank and split (35 AE samples, the 120
streamed samples the runner uses):

* separability on the 120 streamed samples: leave-one-out 1-NN room accuracy with the L1 distance
  (what fast-learning fuzzy ARAM approximates: a node per sample, activation = 1 - L1/|w|) and
  L2, 1-NN spot accuracy (13 spots), and a 10-fold logistic-regression room accuracy;
* the flat HARAM (MLARAM rule, vigilance 0.965, threshold 0.02, no cluster layer) cumulative
  first / second hit rate at 20 and 120 samples over the runner's 100 orderings, and the mean
  number of nodes committed after the stream.

Pipelines: pooled log spectra (no AE), AE embeddings exactly as the runner builds them, the same
embeddings re-normalised (per-dimension min-max over the held-out set; global min-max), PCA of the
embeddings to fewer dimensions, AE retrained with lr 1e-3 / more steps, with and without the
geometry feature, and the GCC / GCCFB arms for reference; a vigilance sweep for the worst and the
best pipeline.

Usage (after ``jaxssl replicate`` has built the bank and the AE):
  JAX_PLATFORMS=cpu .venv/bin/python evals/diag_ae_arm.py [--orderings 100] [--no-train]
Writes ``evals/results/diag_ae_arm.json`` and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- data

def load(spec_path):
    """The runner's bank, AE split, stream and embeddings (same code path, same caches)."""
    from jaxssl.data import build_bank
    from jaxssl.eval import steps
    from jaxssl.eval.spec import load_spec
    from jaxssl.nn.autoencoder import select_training

    spec = load_spec(spec_path)
    scene = steps.load_experiment_scene(spec.scene, spec.scene_overrides)
    bank = build_bank(scene, features=steps.needed_bank_features(spec.arms), progress=True)
    a = spec.autoencoder
    n = len(bank.room)
    # identical to run_experiment's split
    train_idx, stream_idx = select_training(a.policy, n, key=jax.random.key(a.seed),
                                            n_held_out=a.n_train)
    if spec.n_stream is not None:
        pick = np.random.default_rng(spec.seed).permutation(len(stream_idx))[:spec.n_stream]
        stream_idx = np.sort(stream_idx[pick])
    emb, info = steps.bank_embeddings(spec, bank, train_idx, cache_dir=None, progress=True)
    return spec, scene, bank, train_idx, stream_idx, np.asarray(emb, np.float32), info


def runner_params(spec, bank, train_idx):
    """The runner's trained AE (same call as ``steps.bank_embeddings``: a cache hit)."""
    from jaxssl.nn import autoencoder as ae

    a = spec.autoencoder
    spec_tr, groups = ae.spectra_of(bank.features["spectrum"], train_idx)
    return ae.train(jax.random.key(a.seed), spec_tr, config=a.config, lr=a.lr,
                    batch_size=a.batch_size, steps=a.steps, val_fraction=a.val_fraction,
                    patience=a.patience, eval_every=a.eval_every, freq_cutoff_hz=a.freq_cutoff_hz,
                    fs=bank.fs, groups=groups, max_time_s=a.max_time_s, progress=False)


def recon_report(params, bank, train_idx, stream_idx, mic=0):
    """How much of the per-sample spectrum variation the AE keeps (one mic, stream samples).

    ``explained`` = 1 - sum|x - recon|^2 / sum|x - mean_heldout|^2 with x the model's (normalised)
    input (0: no better than the mean spectrum, 1: perfect); 1-NN room / spot accuracy of the reconstructions (51 x 51 block means)
    next to that of the inputs.
    """
    from jaxssl.nn import autoencoder as ae

    x_u8 = bank.features["spectrum"][:, mic]
    x = np.asarray(ae.normalize_input(params, x_u8), np.float32)  # what the model reconstructs
    r = np.asarray(ae.reconstruct(params, x_u8), np.float32)
    mean = x[train_idx].mean(0)
    s = stream_idx
    y, spot = np.asarray(bank.room)[s], np.asarray(bank.spot)[s]
    pr = pooled_spectra((r * 255).round().astype(np.uint8)[:, None], 5, 5)[s]
    px = pooled_spectra(np.round(x * 255).astype(np.uint8)[:, None], 5, 5)[s]
    out = {"mic": mic,
           "explained": float(1 - np.sum((x[s] - r[s]) ** 2) / np.sum((x[s] - mean) ** 2)),
           "mse_recon": float(np.mean((x[s] - r[s]) ** 2)),
           "mse_mean": float(np.mean((x[s] - mean) ** 2)),
           "nn_l2_recon": loo_1nn(pr, y, "l2"), "spot_nn_l2_recon": loo_1nn(pr, spot, "l2"),
           "nn_l2_input": loo_1nn(px, y, "l2"), "spot_nn_l2_input": loo_1nn(px, spot, "l2")}
    print("reconstruction:", {k: round(v, 3) if isinstance(v, float) else v
                              for k, v in out.items()}, flush=True)
    return out


def train_variant(bank, train_idx, *, lr, steps, config="compact", seed=0, patience=5,
                  eval_every=100):
    """Train the compact AE on the held-out samples with other hyper-parameters (cached)."""
    from jaxssl.nn import autoencoder as ae

    spec_tr, groups = ae.spectra_of(bank.features["spectrum"], train_idx)
    t = time.perf_counter()
    p = ae.train(jax.random.key(seed), spec_tr, config=config, lr=lr, batch_size=4,
                 steps=steps, val_fraction=0.1, patience=patience, eval_every=eval_every,
                 fs=bank.fs, groups=groups, progress=False)
    dt = time.perf_counter() - t
    summ = ae.train.last_summary if dt > 5 else None
    return p, dt, summ


# ----------------------------------------------------------------------------- features

def minmax(x, lo, hi):
    return np.clip((x - lo) / np.maximum(hi - lo, 1e-12), 0.0, 1.0).astype(np.float32)


def pooled_spectra(spec_u8, f_pool=5, t_pool=255):
    """``[n, M, 255, 255]`` uint8 -> ``[n, M * 255 / f_pool * 255 / t_pool]`` block means in [0, 1]."""
    x = spec_u8.astype(np.float32) / 255.0
    n, m = x.shape[:2]
    x = x.reshape(n, m, 255 // f_pool, f_pool, 255 // t_pool, t_pool).mean((3, 5))
    return x.reshape(n, -1)


def spectra_pca(spec_u8, train_idx, k):
    """Per-channel PCA scores ``[n, M, k]`` of the raw spectra, components fitted on the held-out
    samples' spectra (all channels pooled): the linear auto-encoder baseline."""
    n, m = spec_u8.shape[:2]
    x = spec_u8.reshape(n, m, -1).astype(np.float32) / 255.0
    tr = x[train_idx].reshape(-1, x.shape[-1])
    mu = tr.mean(0)
    _, _, vt = np.linalg.svd(tr - mu, full_matrices=False)
    return (x - mu) @ vt[:k].T


def pca_fixed(emb_flat, train_idx, k):
    """PCA fitted on the held-out samples, scores min-max scaled by the held-out range."""
    tr = emb_flat[train_idx]
    mu = tr.mean(0)
    _, _, vt = np.linalg.svd(tr - mu, full_matrices=False)
    z = (emb_flat - mu) @ vt[:k].T
    return minmax(z, z[train_idx].min(0), z[train_idx].max(0))


# ----------------------------------------------------------------------------- measures

def loo_1nn(X, y, metric):
    X = np.asarray(X, np.float64)
    if metric == "l1":
        d = np.stack([np.abs(X - row).sum(1) for row in X])  # row by row: bounded memory
    else:
        sq = (X ** 2).sum(1)
        d = sq[:, None] + sq[None, :] - 2 * X @ X.T
    np.fill_diagonal(d, np.inf)
    return float(np.mean(y[np.argmin(d, 1)] == y))


def logreg_acc(X, y, seed=0):
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold, cross_val_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler

    clf = make_pipeline(StandardScaler(), LogisticRegression(C=0.1, max_iter=2000))
    cv = StratifiedKFold(10, shuffle=True, random_state=seed)
    return float(np.mean(cross_val_score(clf, X, y, cv=cv)))


def fisher_ratio(X, y):
    """Mean over dimensions of between-room variance / total variance (0 = no room info)."""
    tot = X.var(0)
    mu = X.mean(0)
    between = sum(np.mean(y == r) * (X[y == r].mean(0) - mu) ** 2 for r in np.unique(y))
    keep = tot > 1e-12
    return float(np.mean(between[keep] / tot[keep])) if keep.any() else 0.0


def mlaram_nodes(X, rooms, order, vigilance):
    """Nodes committed by fast-learning MLARAM (labels = true rooms) over one ordering (NumPy).

    Complement coding, same-room candidates tried in choice order ``|x^w|/|w|``, strict match
    ``|x^w|/|x| > vigilance``, update ``w <- x^w``; else a new node.
    """
    W, R = [], []
    for i in order:
        x = np.concatenate([X[i], 1.0 - X[i]]).astype(np.float64)
        cand = [k for k in range(len(W)) if R[k] == rooms[i]]
        if cand:
            m = np.stack([np.minimum(x, W[k]) for k in cand]).sum(1)
            choice = m / np.array([W[k].sum() for k in cand])
            for j in np.argsort(-choice, kind="stable"):
                if m[j] / x.sum() > vigilance:
                    W[cand[j]] = np.minimum(x, W[cand[j]])
                    break
            else:
                W.append(x)
                R.append(rooms[i])
            continue
        W.append(x)
        R.append(rooms[i])
    return len(W)


def haram_curve(X, rooms, orders, travel, *, vigilance, threshold=0.02, hierarchical=False,
                seed=0):
    """Cumulative first/second hit @20/@end over the orderings and committed nodes (ordering 0)."""
    from jaxssl import learn
    from jaxssl.eval import metrics as M
    from jaxssl.explore import Detector, run_episodes

    n_steps = orders.shape[1]
    lrn = learn.haram(vigilance=vigilance, threshold=threshold, capacity=n_steps,
                      hierarchical=hierarchical)
    tr = jax.device_get(run_episodes(jax.random.key(seed), lrn, X, rooms, orders, travel,
                                     detector=Detector(1.0, 0.0), sequential=True))
    h1 = M.hit_rate(tr, 1, cumulative=True)
    h2 = M.hit_rate(tr, 2, cumulative=True)
    s20 = min(20, n_steps) - 1
    # perfect detector => labels = true rooms: the nodes do not depend on the rankings
    return {"first@20": float(h1[s20]), "second@20": float(h2[s20]),
            "first@end": float(h1[-1]), "second@end": float(h2[-1]),
            "nodes": float(mlaram_nodes(np.asarray(X), np.asarray(rooms), orders[0], vigilance))}


_ROW_CACHE = Path("/tmp/diag_ae_arm_rows.json")


def _cached(name, X, extra, fn):
    """Memoise a row on (name, X bytes, extra) in /tmp so that reruns skip finished rows."""
    import hashlib

    h = hashlib.sha256(np.ascontiguousarray(X).tobytes() + repr(extra).encode()).hexdigest()[:16]
    store = json.loads(_ROW_CACHE.read_text()) if _ROW_CACHE.exists() else {}
    if h in store:
        return store[h]
    row = fn()
    store = json.loads(_ROW_CACHE.read_text()) if _ROW_CACHE.exists() else {}
    store[h] = row
    _ROW_CACHE.write_text(json.dumps(store))
    return row


def measure(name, X, bank, stream_idx, orders, *, vigilance=0.965, curve=True):
    row = _cached(name, X, (vigilance, curve, orders.shape, list(stream_idx)),
                  lambda: _measure(name, X, bank, stream_idx, orders, vigilance=vigilance,
                                   curve=curve))
    print(fmt_row(row), flush=True)
    return row


def _measure(name, X, bank, stream_idx, orders, *, vigilance=0.965, curve=True):
    y = np.asarray(bank.room)[stream_idx]
    spot = np.asarray(bank.spot)[stream_idx]
    Xs = X[stream_idx]
    t = time.perf_counter()
    row = {"pipeline": name, "dim": int(X.shape[1]),
           "nn_l1": loo_1nn(Xs, y, "l1"), "nn_l2": loo_1nn(Xs, y, "l2"),
           "spot_nn_l1": loo_1nn(Xs, spot, "l1"), "logreg": logreg_acc(Xs, y),
           "fisher": fisher_ratio(Xs, y),
           "spread": float(np.mean(Xs.std(0)))}
    if curve:
        row.update(haram_curve(X, np.asarray(bank.room, np.int32), orders,
                               np.asarray(bank.travel, np.float32), vigilance=vigilance))
    row["seconds"] = round(time.perf_counter() - t, 1)
    return row


COLS = ("pipeline", "dim", "nn_l1", "nn_l2", "spot_nn_l1", "logreg", "fisher", "spread",
        "first@20", "second@20", "first@end", "second@end", "nodes")


def fmt_row(r):
    cells = []
    for c in COLS:
        v = r.get(c, "")
        if isinstance(v, float):
            v = f"{v:.0f}" if c == "nodes" else (f"{v:.3f}" if c in ("fisher", "spread")
                                                  else f"{100 * v:.0f}")
        cells.append(str(v))
    return "| " + " | ".join(cells) + " |"


# ----------------------------------------------------------------------------- main

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--spec", default=str(ROOT / "evals" / "thesis.toml"))
    ap.add_argument("--orderings", type=int, default=100)
    ap.add_argument("--variants", default="1e-3:1500",
                    help="retrained AEs as lr:steps[:config],... ('' = none); cached like any "
                         "training")
    ap.add_argument("--vigilances", type=float, nargs="*", default=[0.9, 0.99])
    ap.add_argument("--out", default=str(ROOT / "evals" / "results" / "diag_ae_arm.json"))
    args = ap.parse_args(argv)

    from jaxssl.eval import steps

    t0 = time.perf_counter()
    spec, scene, bank, train_idx, stream_idx, emb, info = load(args.spec)
    print(f"bank {len(bank.room)} samples, rooms {list(bank.room_names)}, stream {len(stream_idx)}, "
          f"AE train {len(train_idx)}, embeddings {emb.shape} ({info})", flush=True)
    y = np.asarray(bank.room)[stream_idx]
    print("room counts in the stream:", np.bincount(y).tolist(), "majority",
          f"{np.bincount(y).max() / len(y):.2f}", flush=True)
    orders = steps.make_orders(stream_idx, args.orderings, spec.seed)
    n = len(bank.room)
    geo = np.asarray(bank.feature("geometry")).reshape(n, -1).astype(np.float32)
    print(f"geometry feature: per-dim std over samples max {geo.std(0).max():.2e}", flush=True)
    spectra = bank.features["spectrum"]
    E = emb.reshape(n, -1)
    arms = {a.name: a for a in spec.arms}
    rows = []

    print("| " + " | ".join(COLS) + " |\n|" + "---|" * len(COLS), flush=True)
    # 1. the AE embeddings as the runner builds them, and re-normalised (fixed functions of the
    #    held-out set)
    X_run = steps.arm_features(arms["HARAM+AE 16 mics"], bank, emb)
    rows.append(measure("AE16 + geometry (runner X)", X_run, bank, stream_idx, orders))
    rows.append(measure("AE16, no geometry", E, bank, stream_idx, orders))
    sat = float(np.mean((E < 0.02) | (E > 0.98)))
    stats = {"mean": float(E.mean()), "saturated": sat,
             "std_over_stream": float(E[stream_idx].std(0).mean()),
             "range_heldout": float((E[train_idx].max(0) - E[train_idx].min(0)).mean())}
    print(f"AE embeddings: {stats}", flush=True)
    E_mm = minmax(E, E[train_idx].min(0), E[train_idx].max(0))
    rows.append(measure("AE16 min-max/dim (held-out)", E_mm, bank, stream_idx, orders))
    params = runner_params(spec, bank, train_idx)
    recon = {"runner": recon_report(params, bank, train_idx, stream_idx)}
    # 1b. the array as one sensor: channel codes averaged, or the channel-mean spectrum encoded
    within = float(emb[stream_idx].std(1).mean())
    print(f"AE codes: std across the 16 mics of one sample {within:.3f} vs across samples "
          f"{stats['std_over_stream']:.3f}", flush=True)
    stats["std_across_mics"] = within
    Em = emb.mean(1)
    rows.append(measure("AE codes averaged over mics (256)",
                        minmax(Em, Em[train_idx].min(0), Em[train_idx].max(0)), bank, stream_idx,
                        orders))
    from jaxssl.nn import autoencoder as ae

    mean_spec = np.round(spectra.astype(np.float32).mean(1)).astype(np.uint8)  # [n, 255, 255]
    Ems = np.asarray(ae.encode(params, mean_spec), np.float32)
    rows.append(measure("AE code of the mic-mean spectrum (256)",
                        minmax(Ems, Ems[train_idx].min(0), Ems[train_idx].max(0)), bank,
                        stream_idx, orders))
    rows.append(measure("spectra: mic-mean, 51x51 t-f blocks",
                        pooled_spectra(mean_spec[:, None], 5, 5), bank, stream_idx, orders))
    Zm = spectra_pca(mean_spec[:, None], train_idx, 32)[:, 0]
    rows.append(measure("spectra: mic-mean, PCA-32 (held-out fit, min-max)",
                        minmax(Zm, Zm[train_idx].min(0), Zm[train_idx].max(0)), bank,
                        stream_idx, orders))
    # 2. the spectra themselves, no AE: a linear 'auto-encoder' (PCA per channel, fitted on the
    #    held-out spectra) and block means
    pcs = spectra_pca(spectra, train_idx, 32)
    for k in (8, 32):
        Z = pcs[:, :, :k].reshape(n, -1)
        rows.append(measure(f"spectra: PCA-{k}/mic (held-out fit, min-max)",
                            minmax(Z, Z[train_idx].min(0), Z[train_idx].max(0)), bank,
                            stream_idx, orders))
    freq = pooled_spectra(spectra, 1, 255)            # frequency profile, 16 x 255
    rows.append(measure("spectra: freq profile (mean over frames)", freq, bank, stream_idx,
                        orders))
    rows.append(measure("spectra: 17x17 t-f blocks (15x15 means)", pooled_spectra(spectra, 15, 15),
                        bank, stream_idx, orders))
    rows.append(measure("spectra: mic 0 only, 51x51 t-f blocks", pooled_spectra(spectra[:, :1], 5, 5),
                        bank, stream_idx, orders))
    # 2b. other normalisations / fewer dimensions of the runner codes
    rows.append(measure("AE16 min-max/dim + geometry", np.concatenate([E_mm, geo], 1), bank,
                        stream_idx, orders))
    rows.append(measure("AE16 min-max global (held-out)",
                        minmax(E, E[train_idx].min(), E[train_idx].max()), bank, stream_idx,
                        orders))
    rows.append(measure("AE16 PCA-32 (held-out fit, min-max)", pca_fixed(E, train_idx, 32),
                        bank, stream_idx, orders))
    # 3. retrained AEs
    extra = {}
    for item in filter(None, args.variants.split(",")):
        parts = item.split(":")
        lr, steps = float(parts[0]), int(parts[1])
        config = parts[2] if len(parts) > 2 else "compact"
        p, dt, summ = train_variant(bank, train_idx, lr=lr, steps=steps, config=config, patience=5)
        from jaxssl.nn import autoencoder as ae

        e2 = np.asarray(ae.encode(p, spectra), np.float32).reshape(n, -1)
        tag = f"AE16 {config} lr {lr:g}, <= {steps} steps"
        extra[tag] = {"train_s": dt, "summary": summ}
        print(f"{tag}: trained/loaded in {dt:.0f} s", flush=True)
        recon[tag] = recon_report(p, bank, train_idx, stream_idx)
        rows.append(measure(tag, e2, bank, stream_idx, orders))
        rows.append(measure(tag + ", min-max/dim",
                            minmax(e2, e2[train_idx].min(0), e2[train_idx].max(0)), bank,
                            stream_idx, orders))
    # 4. reference arms, as the runner builds them
    for name in ("HARAM+GCC", "HARAM+GCCFB"):
        a = arms[name]
        vig = a.param_dict.get("vigilance", 0.965)
        rows.append(measure(f"{name} (runner X, vig {vig})", steps.arm_features(a, bank), bank,
                            stream_idx, orders, vigilance=vig))
    # 5. vigilance sweep
    sweep = []
    for vig in args.vigilances:
        for name, X in (("AE16 + geometry (runner X)", X_run), ("AE16 min-max/dim", E_mm)):
            r = measure(f"{name}, vig {vig}", X, bank, stream_idx, orders, vigilance=vig)
            r["vigilance"] = vig
            sweep.append(r)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    load_avg = os.getloadavg()
    res = {"rows": rows, "reconstruction": recon, "vigilance_sweep": sweep, "ae_stats": stats, "retrained": extra,
           "n_stream": int(len(stream_idx)), "orderings": args.orderings,
           "room_counts_stream": np.bincount(y).tolist(), "load_avg": load_avg,
           "embeddings": info, "wall_s": time.perf_counter() - t0}
    out.write_text(json.dumps(res, indent=1, default=str))
    print(f"wrote {out} in {res['wall_s']:.0f} s (load {load_avg[0]:.1f})", file=sys.stderr)


if __name__ == "__main__":
    main()
