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
    p.add_argument("--layouts", default=None, metavar="N|START:STOP",
                   help="random homes (specs with 'layouts'): the first N, or the homes "
                        "START..STOP-1 (batch-aligned; join ranges with 'jaxssl merge'); "
                        "default: the spec's n")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS|local:N",
                   help="run the batches of homes on a dask.distributed scheduler "
                        "(tcp://HOST:PORT) or on N local worker processes (local:N)")
    p.add_argument("--save-banks", action="store_true",
                   help="also write every home's bank to the cache (default: results only)")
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
    p.add_argument("--autoencoders", type=int, default=None,
                   help="auto-encoders trained on the held-out samples (seeds autoencoder.seed "
                        "+ 0..N-1, cached); the orderings are divided over them and the "
                        "intervals resample auto-encoders, then orderings (default: the "
                        "spec's autoencoder.autoencoders; 1 = one auto-encoder)")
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
    if args.autoencoders is not None:
        if args.autoencoders < 1:
            raise ValueError(f"--autoencoders: expected a positive integer, got {args.autoencoders}")
        import dataclasses

        spec = dataclasses.replace(spec, autoencoder=dataclasses.replace(
            spec.autoencoder, autoencoders=int(args.autoencoders)))
    layout_kw = {}
    if args.layouts is not None or args.scheduler is not None or args.save_banks:
        if spec.layouts is None:
            raise ValueError(f"--layouts/--scheduler/--save-banks: {spec_path} has a single "
                             f"scene, not random 'layouts'")
    if spec.layouts is not None:
        import dataclasses

        from jaxssl.eval.multi import parse_range

        lay = spec.layouts
        _, stop = parse_range(args.layouts, max(lay.n, _stop_of(args.layouts)), lay.batch)
        lay = dataclasses.replace(lay, n=max(lay.n, stop) if ":" in str(args.layouts or "")
                                  else stop)
        spec = dataclasses.replace(spec, layouts=lay)
        a = spec.autoencoder
        if a.layout_seed < lay.seed + lay.n and lay.seed < a.layout_seed + a.layouts:
            raise ValueError(f"--layouts: {lay.n} homes (seeds {lay.seed}.."
                             f"{lay.seed + lay.n - 1}) would include the auto-encoder's held-out "
                             f"homes (seeds {a.layout_seed}..{a.layout_seed + a.layouts - 1})")
        layout_kw = {"homes": args.layouts, "scheduler": args.scheduler,
                     "save_banks": args.save_banks}
    run_experiment(spec, orderings=args.orderings, out=args.out, jobs=args.jobs,
                   cache_dir=args.cache_dir, figures=not args.no_figures,
                   progress=not args.quiet, prepare_only=args.prepare, **layout_kw)
    return 0


def _stop_of(text) -> int:
    """The STOP of ``--layouts`` text (0 if absent or malformed: parse_range says why)."""
    try:
        return int(str(text).split(":")[-1]) if text is not None else 0
    except ValueError:
        return 0


def _cmd_merge(args) -> int:
    from jaxssl.eval.multi import merge_ranges

    merge_ranges(args.out, args.runs, figures=not args.no_figures, progress=not args.quiet)
    return 0


def _cmd_run(args) -> int:
    from jaxssl.experiments import experiment_of, run_experiment_spec

    if not Path(args.spec).is_file():
        raise FileNotFoundError(f"{args.spec}: spec file not found")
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


_OTHER = ("no steps.csv: the results of an experiment module, whose figures its own "
          "'jaxssl run SPEC' writes")


def _is_run(d: Path) -> bool:
    """A run folder of the thesis pipeline (``jaxssl run`` / ``replicate`` / ``merge``)."""
    return (d / "summary.json").is_file() and (d / "steps.csv").is_file()


def _other_results(d: Path) -> bool:
    """Results of a ``jaxssl.experiments`` module (a summary.json but no steps.csv)."""
    return (d / "summary.json").is_file() and not (d / "steps.csv").is_file()


def _cmd_figures(args) -> int:
    from jaxssl.eval.plots import FORMATS, draw_all, load_run, skipped

    if args.format not in FORMATS:
        raise ValueError(f"--format: expected one of {', '.join(FORMATS)}, got {args.format!r}")
    if args.dpi <= 0:
        raise ValueError(f"--dpi: expected a positive number, got {args.dpi}")
    paths = [Path(d) for d in args.run_dir]
    for d in paths:
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: no such folder")
    if len(paths) == 1 and _other_results(paths[0]):
        print(f"{paths[0]}: skipped ({_OTHER})")
        return 0
    runs = [d for d in paths if _is_run(d)]
    if len(paths) > 1 or runs:
        if len(runs) < len(paths):
            bad = next(d for d in paths if d not in runs)
            raise FileNotFoundError(f"{bad}: not a run folder (no summary.json and steps.csv); "
                                    "several folders are merged, so each must be a run")
        if len(paths) > 1 and args.out is None:
            raise ValueError("--out: required with several run folders (they are merged)")
        groups = [(paths, args.out)]
    else:  # a folder of results: every run folder under it, each into its own figures/
        if args.out is not None:
            raise ValueError(f"--out: only with run folders; {paths[0]} holds "
                             "several runs, each drawn into its own figures/")
        found = sorted(p.parent for p in paths[0].rglob("summary.json"))
        groups = [([d], None) for d in found if _is_run(d)]
        for d in found:
            if _other_results(d):
                print(f"{d}: skipped ({_OTHER})")
        if not found:
            raise FileNotFoundError(f"{paths[0]}: not a run folder (no summary.json in it or under it)")
    for dirs, out in groups:
        files = draw_all(dirs if len(dirs) > 1 else dirs[0], out_dir=out, fmt=args.format,
                         dpi=args.dpi)
        for name, path in files.items():
            print(f"{name}: {path}")
        if len(dirs) == 1:
            for stem, why in skipped(load_run(dirs[0])).items():
                print(f"{stem}: skipped ({why})")
    return 0


def register(subparsers) -> None:
    """Add ``replicate``, ``run``, ``merge`` and ``figures`` to the ``jaxssl`` command."""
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

    p = subparsers.add_parser(
        "merge", help="join runs of home ranges of one spec (jaxssl run --layouts START:STOP)",
        description="Join the per-home results of runs of disjoint home ranges of one spec "
        "into OUT: the same steps.csv / blocks.csv / layouts.csv as one run over all of them.")
    p.add_argument("out", help="output folder of the merged run")
    p.add_argument("runs", nargs="+", help="run folders (each with homes/)")
    p.add_argument("--no-figures", action="store_true", help="skip drawing the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_cmd_merge)

    p = subparsers.add_parser(
        "figures", help="redraw the figures and table of run folders",
        description="Redraw every figure and the table of a run folder (into RUN_DIR/figures), "
        "of several multi-layout runs of the same homes merged into one set (--out required), "
        "or of every run folder under a results folder (e.g. evals/results). Figures whose "
        "input file the folder lacks are skipped with the reason.")
    p.add_argument("run_dir", nargs="+",
                   help="run folder(s) written by 'jaxssl run' / 'jaxssl replicate', or one "
                        "folder holding run folders")
    p.add_argument("--out", default=None, help="output folder (default RUN_DIR/figures)")
    p.add_argument("--format", default="png", help="figure file format: png, pdf or svg")
    p.add_argument("--dpi", type=float, default=150, help="raster resolution (default 150)")
    p.set_defaults(func=_cmd_figures)
