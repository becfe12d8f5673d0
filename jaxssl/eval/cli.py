"""``jaxssl run SPEC.toml``, ``jaxssl replicate`` (= evals/thesis.toml) and ``jaxssl figures RUN``."""

from __future__ import annotations

from pathlib import Path

__all__ = ["register", "thesis_spec_path"]


def thesis_spec_path() -> Path:
    """``evals/thesis.toml`` of this checkout (the package is installed editable)."""
    return Path(__file__).resolve().parents[2] / "evals" / "thesis.toml"


def _common(p):
    p.add_argument("--orderings", type=int, default=None,
                   help="number of random sample orderings (default: the spec's)")
    p.add_argument("--out", default=None, help="output folder (default: the spec's 'out')")
    p.add_argument("--jobs", type=int, default=None, help="bank-building processes")
    p.add_argument("--cache-dir", default=None,
                   help="cache root (default $JAXSSL_CACHE, else ~/.cache/jaxssl)")
    p.add_argument("--layouts", type=int, default=None,
                   help="number of random homes (specs with 'layouts'; default: the spec's n)")
    p.add_argument("--no-figures", action="store_true", help="skip drawing the figures")
    p.add_argument("--prepare", action="store_true",
                   help="specs with 'layouts': only build (cache) the banks, auto-encoder and "
                        "embeddings, no episodes (resumable; run again without it after)")
    p.add_argument("--arms", default=None,
                   help="comma-separated arm names: run only these arms of the spec (their "
                        "results equal the full run's)")
    p.add_argument("--draw", type=int, default=None,
                   help="acoustic realisation (scene acoustics.draw): re-seed the ray tracer / "
                        "tail noise, same homes, samples and orderings (default: the spec's)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _run(args, spec_path) -> int:
    from jaxssl.eval.runner import run_experiment
    from jaxssl.eval.spec import load_spec, select_arms

    if args.orderings is not None and args.orderings < 1:
        raise ValueError(f"--orderings: expected a positive integer, got {args.orderings}")
    spec = load_spec(spec_path)
    if args.arms is not None:
        spec = select_arms(spec, args.arms.split(","))
    if args.draw is not None:
        if args.draw < 0:
            raise ValueError(f"--draw: expected an integer >= 0, got {args.draw}")
        import dataclasses

        over = dict(spec.scene_overrides or {})
        over["acoustics"] = {**over.get("acoustics", {}), "draw": int(args.draw)}
        spec = dataclasses.replace(spec, scene_overrides=over)
    if args.layouts is not None:
        if spec.layouts is None:
            raise ValueError(f"--layouts: {spec_path} has a single scene, not random 'layouts'")
        if args.layouts < 1:
            raise ValueError(f"--layouts: expected a positive integer, got {args.layouts}")
        import dataclasses

        spec = dataclasses.replace(spec, layouts=dataclasses.replace(spec.layouts,
                                                                     n=args.layouts))
        a, lay = spec.autoencoder, spec.layouts
        if a.layout_seed < lay.seed + lay.n and lay.seed < a.layout_seed + a.layouts:
            raise ValueError(f"--layouts: {args.layouts} homes (seeds {lay.seed}.."
                             f"{lay.seed + lay.n - 1}) would include the auto-encoder's "
                             f"held-out homes (seeds {a.layout_seed}.."
                             f"{a.layout_seed + a.layouts - 1})")
    run_experiment(spec, orderings=args.orderings, out=args.out, jobs=args.jobs,
                   cache_dir=args.cache_dir, figures=not args.no_figures,
                   progress=not args.quiet, prepare_only=args.prepare)
    return 0


def _cmd_run(args) -> int:
    from jaxssl.experiments import experiment_of, run_experiment_spec

    if not Path(args.spec).is_file():
        raise FileNotFoundError(f"{args.spec}: no such spec file")
    name = experiment_of(args.spec)
    if name is not None:  # an experiment of jaxssl.experiments parses its own options
        argv = list(args.argv)
        del argv[argv.index("run")]
        del argv[argv.index(args.spec)]  # everything but the command and the spec
        return run_experiment_spec(name, args.spec, argv)
    if args.argv_rest:
        raise ValueError(f"run: unrecognized arguments: {' '.join(args.argv_rest)}")
    return _run(args, args.spec)


def _cmd_replicate(args) -> int:
    path = thesis_spec_path()
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the thesis spec is missing from this checkout")
    return _run(args, path)


def _cmd_figures(args) -> int:
    from jaxssl.eval.plots import draw_all

    files = draw_all(args.run_dir, out_dir=args.out)
    for name, path in files.items():
        print(f"{name}: {path}")
    return 0


def register(subparsers) -> None:
    """Add ``replicate``, ``run`` and ``figures`` to the ``jaxssl`` command."""
    p = subparsers.add_parser(
        "replicate", help="re-run the thesis's experiments (evals/thesis.toml): bank, "
        "auto-encoder, all arms, figures",
        description="Re-run the thesis's experiments (evals/thesis.toml) on scenes/thesis_lab.toml: "
        "build or reuse the bank, train or reuse the auto-encoder, run every arm over the "
        "orderings, write CSV/JSON/figures and print the headline table.")
    _common(p)
    p.set_defaults(func=_cmd_replicate)

    p = subparsers.add_parser("run", help="run an experiment spec (evals/*.toml)")
    p.add_argument("spec", help="experiment spec TOML")
    _common(p)
    p.set_defaults(func=_cmd_run)

    p = subparsers.add_parser("figures", help="draw every figure and the table of a run folder")
    p.add_argument("run_dir", help="folder written by 'jaxssl run' / 'jaxssl replicate'")
    p.add_argument("--out", default=None, help="output folder (default RUN_DIR/figures)")
    p.set_defaults(func=_cmd_figures)
