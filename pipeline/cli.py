"""``fgeqa``: one command line for the whole toolkit.

Each command group lives beside the code it drives and exposes ``register(subparsers)``; the
modules import their heavy dependencies lazily so ``fgeqa --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# (module, what it adds) in the order ``--help`` lists them.
COMMAND_MODULES = [
    "pipeline.world.commands",      # scene list | scene preview
    "pipeline.commands",            # run | verify
    "pipeline.flights.commands",    # import flights
    "annotators.review.commands",   # review endpoints | qa | episodes | status
    "pipeline.export.commands",     # export lerobot | inspect | stats
    "train.commands",               # train | eval
    "train.serving.commands",       # serve
]


from pipeline.errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, UserError  # noqa: E402  (also under ``python -m``)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fgeqa",
        description="FG-EQA toolkit: build fine-grained UAV viewpoint-refinement EQA datasets in "
                    "simulation, review them, export them, train and evaluate on them.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name and name.startswith(e.name):
                continue  # that part of the toolkit is not installed in this checkout
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return EXIT_FAILED
    try:
        rc = args.func(args)
    except UserError as e:
        print(f"fgeqa: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("fgeqa: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
