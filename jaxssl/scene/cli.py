"""``jaxssl scene show SCENE.toml [--out plot.png]``: draw a scene (or one random home)."""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

from jaxssl import cache

__all__ = ["register", "load_any"]


def load_any(path, seed: int = 0):
    """A ``Scene`` from a scene TOML, or layout ``seed`` of a random-homes settings TOML
    (a file with a ``[generator]`` table)."""
    from jaxssl.scene.random_homes import load_random_homes, random_home
    from jaxssl.scene.scene import load_scene

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: scene file not found")
    try:
        is_random = "generator" in tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{path}: invalid TOML: {e}") from None
    if is_random:
        return random_home(load_random_homes(path), seed)
    return load_scene(path)


def _show(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxssl.scene.plot import plot_scene

    scene = load_any(args.scene, seed=args.seed)
    out = Path(args.out) if args.out else Path(f"{scene.name}.png")
    fig, ax = plt.subplots(figsize=(8, 8))
    plot_scene(scene, ax, paths=None if args.no_paths else "travel")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    cache.save_figure(fig, out, dpi=args.dpi)
    plt.close(fig)
    corners, _ = scene.acoustic_polygon()
    print(f"{scene.name}: {len(scene.plan.rooms)} rooms ({', '.join(scene.plan.room_names)}), "
          f"{len(scene.spots)} spots, acoustic polygon {len(corners)} walls -> {out}")
    return 0


def _usage(parser) -> int:
    """``jaxssl scene`` without a subcommand: its help on stderr, exit status 2."""
    parser.print_help(sys.stderr)
    print("jaxssl scene: error: a subcommand is required (show)", file=sys.stderr)
    return 2


def register(subparsers) -> None:
    """Add the ``scene`` subcommand group (see ``jaxssl.cli``)."""
    p = subparsers.add_parser("scene", help="inspect scenes (floor plans, spots, paths)")
    p.set_defaults(func=lambda args: _usage(p))
    sub = p.add_subparsers(dest="scene_command", metavar="SUBCOMMAND")
    show = sub.add_parser("show", help="draw a scene: walls, doors, rooms, spots, station, "
                          "mic array, travel paths")
    show.add_argument("scene", help="scene TOML (scenes/*.toml) or random-homes settings")
    show.add_argument("--out", help="output image (default: <scene name>.png)")
    show.add_argument("--seed", type=int, default=0,
                      help="layout seed for a random-homes settings file (default 0)")
    show.add_argument("--no-paths", action="store_true", help="do not draw travel paths")
    show.add_argument("--dpi", type=int, default=110)
    show.set_defaults(func=_show)
