"""`pipeline` entry point: builds the subcommands and returns an exit code.

Each command lives in its own module `pipeline.cli.<name>` with
``add_args(parser)`` and ``run(args) -> int``.  Command modules import their
heavy libraries inside ``run`` so that ``pipeline --help`` and
``pipeline trace`` start fast.

Exit codes (DESIGN.md): 0 done / all checks passed, 1 a check failed,
2 bad input or usage (one line on stderr, nothing written).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pipeline import __version__
from pipeline.errors import PipelineError

#: command name -> (module, one-line help)
COMMANDS = {
    "trace": ("pipeline.cli.trace", "trace photons through a design with a surface, a mesh or a flat top"),
    "optimize": ("pipeline.cli.optimize", "optimise the reflector heightfield (GA or CMA-ES)"),
    "shape": ("pipeline.cli.shape", "smooth a surface and export the printable part (STL, 3MF, STEP)"),
    "verify": ("pipeline.cli.verify", "re-trace an exported part and check it is printable"),
    "tolerance": ("pipeline.cli.tolerance", "efficiency of an exported part as printed and mounted: "
                  "offsets, tilts, warp, layers, finish"),
    "run": ("pipeline.cli.run", "optimize, shape and verify a design end to end"),
    "report": ("pipeline.cli.report", "rebuild report.md and its figures from a run folder"),
    "check": ("pipeline.cli.check", "regression checks on the committed designs"),
}


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line and exit code 2 (argparse prints the usage too)."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(prog="pipeline", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"pipeline {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for name, (module_name, help_text) in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # a stage not built yet
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_args(p)
        p.set_defaults(_handler=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI on argv (default sys.argv[1:]); return the exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or usage error (2)
        return int(exc.code or 0)
    if not getattr(args, "command", None):
        parser.print_help(sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args._handler(args) or 0)
    except PipelineError as exc:
        print(f"pipeline {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"pipeline {args.command}: interrupted", file=sys.stderr)
        return 130


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
