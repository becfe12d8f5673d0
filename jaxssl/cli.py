"""The ``jaxssl`` command.

Each stage contributes its subcommands: a module listed in ``_COMMAND_MODULES``
defines ``register(subparsers)``, which adds its parsers and sets
``func=<callable(args) -> int>`` as the parser default.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Order = order in --help.
_COMMAND_MODULES = (
    "jaxssl.eval.cli",      # replicate, run, figures
    "jaxssl.data.cli",      # build-bank
    "jaxssl.scene.cli",     # scene show
    "jaxssl.doa.demo",      # doa-demo
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxssl",
        description="JAX-vectorized sound source localization in multi-room homes: "
        "scenes, acoustics, features, incremental learners, exploration episodes.",
    )
    from jaxssl import __version__

    parser.add_argument("--version", action="version", version=f"jaxssl {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # stage not built yet
                continue
            raise
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as e:
        print(f"jaxssl {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
