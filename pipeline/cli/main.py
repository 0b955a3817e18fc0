"""`pipeline` entry point: builds the subcommands and returns an exit code.

Each command lives in its own module `pipeline.cli.<name>` with
``add_args(parser)`` and ``run(args) -> int``.  Command modules import their
heavy libraries inside ``run`` so that ``pipeline --help`` and
``pipeline trace`` start fast.  A command module that does not import is a
broken installation: every invocation says so and exits 4, so that a
missing command can never turn CI green.

Exit codes: `pipeline.errors` (0 done, 1 a check failed or is incomplete,
2 bad input, 3 the machine refused, 4 broken installation, 130 interrupted).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from pipeline import __version__
from pipeline.errors import (EXIT_BROKEN, EXIT_INPUT, EXIT_INTERRUPTED, MachineError,
                             PipelineError, is_machine_error, os_cause)

#: command name -> (module, one-line help), in the order a user meets them
COMMANDS = {
    "run": ("pipeline.cli.run", "optimize, shape, verify and report a design (start here)"),
    "trace": ("pipeline.cli.trace", "trace photons: a design with a surface, a mesh or a flat top"),
    "optimize": ("pipeline.cli.optimize", "optimise the reflector heightfield (GA or CMA-ES)"),
    "shape": ("pipeline.cli.shape", "smooth a surface, export the part (STL, 3MF, STEP)"),
    "verify": ("pipeline.cli.verify", "re-trace an exported part, check it is printable"),
    "tolerance": ("pipeline.cli.tolerance", "efficiency of an exported part as printed and mounted: "
                  "offsets, tilts, warp, layers, finish"),
    "report": ("pipeline.cli.report", "rebuild report.md and its figures from a run folder"),
    "check": ("pipeline.cli.check", "regression checks of the committed designs"),
}

DESCRIPTION = """\
Design the reflector of a photon trap (an ARAPUCA-like light detector), turn it
into a part you can 3D print or mill, and prove that the part still catches
the light the optimiser promised.  Lengths are millimetres, in the box frame
(the window is z = 0, the reflector looks down at it)."""

EPILOG = """\
start here:
  pipeline run designs/arapuca-parallel.toml --out exports/arapuca-parallel
  pipeline COMMAND --help      what one command reads, writes and accepts

exit codes:
  0    done; for verify, run and check: every check that applies ran and passed
  1    a check failed, or could not run (verdict "incomplete"; --skip CHECK to
       leave one out on purpose); each one is named
  2    bad input: one line naming the file, the key and the problem; nothing written
  3    the machine refused: disk full, permission denied, out of memory, or a size
       that cannot fit in this machine's memory; nothing half-written
  4    broken installation: a command does not load
  130  interrupted

documentation: README.md and docs/ in the repository."""


class _OneLineParser(argparse.ArgumentParser):
    """Usage errors as one line and exit code 2 (argparse prints the usage too)."""

    def error(self, message: str):  # noqa: D102 - argparse API
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message}\n")


class CommandLoadError(PipelineError):
    """A command module that does not import: the installation is broken.  Exit code 4."""

    exit_code = EXIT_BROKEN


def load_commands() -> dict:
    """Import every command module; `CommandLoadError` naming each one that fails."""
    modules, broken = {}, []
    for name, (module_name, _) in COMMANDS.items():
        try:
            modules[name] = importlib.import_module(module_name)
        except Exception as exc:  # noqa: BLE001 - any import failure is a broken installation
            where = f" ({exc.filename}, line {exc.lineno})" if isinstance(exc, SyntaxError) else ""
            broken.append(f"command '{name}' does not load ({module_name}: {type(exc).__name__}: {exc}{where})")
    if broken:
        raise CommandLoadError("; ".join(broken) + "; the installation is broken: reinstall it "
                               "(pip install -e .) or restore the file")
    return modules


def build_parser() -> argparse.ArgumentParser:
    modules = load_commands()
    parser = _OneLineParser(prog="pipeline", description=DESCRIPTION, epilog=EPILOG,
                            formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"pipeline {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands",
                                parser_class=_OneLineParser)
    for name, (_, help_text) in COMMANDS.items():
        module = modules[name]
        doc = (module.__doc__ or "").strip()
        body = doc.split("\n\n", 1)[1] if "\n\n" in doc else ""
        p = sub.add_parser(name, help=help_text, description=help_text + (f"\n\n{body}" if body else ""),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_args(p)
        p.set_defaults(_handler=module.run)
    return parser


def _machine_hint(args, error: MachineError) -> str:
    """What to do after the machine refused a write: nothing was left half-written."""
    if error.no_space:
        todo = "free space and run the command again"
    elif error.no_permission:
        todo = "make the folder writable, or write elsewhere (--out), and run the command again"
    else:
        todo = "run the command again once the machine is fixed"
    hint = f"no file was left half-written: {todo}"
    if getattr(args, "command", None) in ("optimize", "run"):
        hint += " (with --resume it continues from the last complete generation)"
    return hint


def _what(args) -> str:
    """The input a command was working on, for messages that have no file of their own."""
    for name in ("design", "dir", "folder"):
        value = getattr(args, name, None)
        if isinstance(value, str) and value:
            return value
    return "pipeline"


def main(argv: list[str] | None = None) -> int:
    """Run the CLI on argv (default sys.argv[1:]); return the exit code."""
    from pipeline.source_date import source_date

    try:
        source_date()  # before any command loads scipy, whose numpy.f2py reads it too
    except PipelineError as exc:
        print(f"pipeline: {exc}", file=sys.stderr)
        return exc.exit_code
    try:
        parser = build_parser()
    except CommandLoadError as exc:
        print(f"pipeline: {exc}", file=sys.stderr)
        return exc.exit_code
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or usage error (2)
        return int(exc.code or 0)
    if not getattr(args, "command", None):
        parser.print_help(sys.stderr)
        return EXIT_INPUT
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    prefix = f"pipeline {args.command}"
    try:
        return int(args._handler(args) or 0)
    except MachineError as exc:
        print(f"{prefix}: {exc}" + ("" if exc.hint else f"; {_machine_hint(args, exc)}"), file=sys.stderr)
        return exc.exit_code
    except PipelineError as exc:
        print(f"{prefix}: {exc}", file=sys.stderr)
        return exc.exit_code
    except MemoryError:
        error = MachineError(_what(args), "out of memory",
                             "ask for less (fewer --photons, a smaller grid) or use a machine with more memory")
        print(f"{prefix}: {error}", file=sys.stderr)
        return error.exit_code
    except OSError as exc:
        if not is_machine_error(exc):  # a path of the user's that does not exist or is not a file
            print(f"{prefix}: {exc.filename or _what(args)}: {os_cause(exc)}", file=sys.stderr)
            return EXIT_INPUT
        from pipeline.atomic import target_of

        if exc.filename:
            exc.filename = str(target_of(exc.filename))  # name the output, not its temporary
        error = MachineError.from_os_error(exc, getattr(args, "out", None) or _what(args))
        error.hint = _machine_hint(args, error)
        print(f"{prefix}: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print(f"{prefix}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


def entry() -> None:
    """Console-script entry point."""
    sys.exit(main())
