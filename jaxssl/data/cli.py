"""``jaxssl build-bank SCENE.toml [--features ...] [--autoencoder AE.msgpack] [--jobs N]
[--layouts N] [--backend B] [--cache-dir DIR]``: build (or find in the cache) a scene's SampleBank and say where it is.

A random-home settings file (``scenes/random_homes.toml``, with a ``[generator]`` table)
builds ``--layouts`` banks, layouts ``0 .. N-1`` (default: the file's ``n_layouts``).
Feature ``ae`` (auto-encoder embeddings, spectra not stored) needs ``--autoencoder``: a
checkpoint written by :func:`jaxssl.nn.autoencoder.save` (or the training cache's
``<cache>/autoencoder/<hash>.msgpack``).
"""

from __future__ import annotations

import os
from pathlib import Path

from jaxssl._checks import read_toml

__all__ = ["register", "main"]


def register(subparsers):
    p = subparsers.add_parser(
        "build-bank", help="render a scene's recordings and features into a cached SampleBank",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    p.add_argument("scene", help="scene TOML (or a random-home settings TOML)")
    p.add_argument("--features", default="spectrum,gcc,gccfb,geometry",
                   help="comma-separated subset of spectrum,ae,gcc,gccfb,geometry (default: "
                        "spectrum,gcc,gccfb,geometry)")
    p.add_argument("--autoencoder", default=None, metavar="AE.msgpack",
                   help="trained auto-encoder checkpoint for feature 'ae' "
                        "(jaxssl.nn.autoencoder.save)")
    p.add_argument("--jobs", type=int, default=None,
                   help="worker processes: RIR workers (pyroomacoustics), or layout workers "
                        "for many layouts with the JAX backend (default: all cores)")
    p.add_argument("--layouts", type=int, default=None,
                   help="number of random layouts (random-home settings files only)")
    p.add_argument("--backend", choices=("pyroomacoustics", "jax"), default=None,
                   help="acoustic backend (default: the scene's acoustics.backend)")
    p.add_argument("--cache-dir", default=None,
                   help="cache directory (default: $JAXSSL_CACHE, else ~/.cache/jaxssl)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=main)


def _scenes(path: Path, layouts):
    from jaxssl.scene import load_scene

    raw = read_toml(path, "scene file")
    if "generator" in raw:
        from jaxssl.scene.random_homes import load_random_homes, random_home

        settings = load_random_homes(path)
        n = int(getattr(settings, "n_layouts", 1)) if layouts is None else int(layouts)
        if n < 1:
            raise ValueError(f"--layouts: must be >= 1, got {n}")
        return (random_home(settings, i) for i in range(n)), n
    if layouts not in (None, 1):
        raise ValueError(f"--layouts: {path} is a fixed scene, not random-home settings")
    return iter([load_scene(path)]), 1


def _mb(n_bytes):
    if n_bytes < 2**20:
        return f"{n_bytes / 2**10:.1f} KiB"
    return f"{n_bytes / 2**20:.1f} MiB"


def main(args) -> int:
    from jaxssl.data.bank import build_bank, check_features
    from jaxssl.data.many import build_banks

    encoder = None
    if args.autoencoder is not None:
        from jaxssl.nn import autoencoder as ae

        if not Path(args.autoencoder).is_file():
            raise FileNotFoundError(f"--autoencoder: {args.autoencoder} is not a file")
        encoder = ae.load(args.autoencoder)
    features = check_features(args.features, encoder)
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"--jobs: must be >= 1, got {args.jobs}")
    scenes, n = _scenes(Path(args.scene), args.layouts)
    if n > 1:  # many layouts: one bar, banks not held in memory (paths only)
        import time

        t = time.perf_counter()
        from jaxssl.cache import enable_compile_cache

        enable_compile_cache(args.cache_dir)  # compiles per wall count, kept across runs
        jobs = args.jobs if args.jobs is not None else (os.cpu_count() or 1)
        paths = build_banks(scenes, features, jobs=jobs, cache_dir=args.cache_dir,
                            backend=args.backend, progress=not args.quiet, keep=False,
                            encoder=encoder)
        total = sum(os.path.getsize(p) for p in paths)
        print(f"{n} banks, {_mb(total)} in all, {time.perf_counter() - t:.1f} s; "
              f"in {Path(paths[0]).parent}")
        print(f"first: {paths[0]}")
        print(f"last: {paths[-1]}")
        return 0
    for scene in scenes:
        bank = build_bank(scene, features, jobs=args.jobs, cache_dir=args.cache_dir,
                          backend=args.backend, progress=not args.quiet, encoder=encoder)
        size = os.path.getsize(bank.meta["path"])
        shapes = ", ".join(f"{k} {tuple(v.shape)} {v.dtype}" for k, v in bank.features.items())
        hit = " (cached)" if bank.meta.get("cache_hit") else ""
        print(f"{scene.name}: {bank.n_samples} samples, {len(bank.room_names)} rooms, "
              f"{bank.meta['n_dropped']} dropped; {shapes}")
        print(f"bank: {bank.meta['path']} ({_mb(size)}){hit}")
    return 0
