"""The ``pmt-lab`` command line (also ``python -m pmt_lab``).

The CLI contract in DESIGN.md is an interface users script against: exit codes are
0 ok, 1 failure of the work, 2 bad input (message on stderr says what and where);
progress and logs go to stderr; with ``--json`` stdout holds exactly one JSON object.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Callable, Sequence

from pmt_lab import __version__
from pmt_lab.errors import PmtLabError

logger = logging.getLogger(__name__)

Handler = Callable[[argparse.Namespace], int]

#: Every command, in the order of ``--help``: the module in :mod:`pmt_lab.commands` that
#: registers it, and its line in the command list. Only the module of the command being run
#: is imported (numpy, SQLAlchemy, Textual and pydantic cost 1-2 s of start-up together), so
#: ``pmt-lab --help`` and ``--version`` never import one; tests/test_cli_startup.py checks that
#: each line here is the help its module registers.
COMMANDS: dict[str, tuple[str, str]] = {
    "tui": ("tui_cmd", "the bench TUI (also `pmt-lab` with no arguments, in a terminal)"),
    "serve": ("serve_cmd", "the bench TUI in a browser (textual-serve)"),
    "dry-run": ("dryrun_cmd", "run the whole PMT protocol on simulated devices (virtual clock)"),
    "design": ("design_cmd", "design the exposure bitmap and crease pattern for a target surface"),
    "morph": ("morph_cmd", "forward model: the 3D shape a design's film takes after drying"),
    "evaluate": (
        "evaluate_cmd",
        "scan-to-target deviation: registration, deviation map, edge shells",
    ),
    "sweep": ("sweep_cmd", "parameter sweep of design + forward model, one Dask task per point"),
    "status": ("status", "show the station's config, database and devices"),
    "config": ("config_cmd", "show or create the station config"),
    "db": ("db_cmd", "sample database schema"),
    "batches": ("batches", "batches of parent film"),
    "samples": ("samples", "specimens and their history"),
    "measurements": ("measurements", "import hand-taken measurements"),
    "runs": ("runs", "protocol runs: list, show, resume"),
    "report": ("report", "Table 1, Table 2 and the deviation table from the database"),
    "devices": ("devices", "check the configured instruments"),
    "sim": ("sim", "run a device simulator on a pty or socket"),
    "printer": ("printer", "printer jobs and calibration"),
    "calibrate": ("calibrate_cmd", "calibrate the forward model from coupons"),
    "notify": ("notify_cmd", "notifications when the bench needs a person"),
}


def command_module(command: str) -> object:
    """Import and return the module that registers ``command`` (a key of :data:`COMMANDS`)."""
    return importlib.import_module(f"pmt_lab.commands.{COMMANDS[command][0]}")


class _Parser(argparse.ArgumentParser):
    """Argument parser whose usage errors exit 2 with the contract's message format."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        sys.stderr.write(f"pmt-lab: error: {message}\n")
        raise SystemExit(2)


def build_parser(command: str | None = None, *, every: bool = True) -> argparse.ArgumentParser:
    """Build the argument parser.

    Parameters
    ----------
    command
        The command whose module registers its full parser (options, sub-actions, handler).
    every
        Register every command's full parser (``True``, the default) or only ``command``'s,
        the others as bare entries of the command list (what :func:`main` does: a parser
        for one command needs only that command's imports).
    """
    parser = _Parser(
        prog="pmt-lab",
        description="Station software for Polymer Membrane Tensegrity fabrication.",
    )
    parser.add_argument("--version", action="version", version=f"pmt-lab {__version__}")
    parser.add_argument(
        "--config",
        metavar="FILE",
        help="station config file (TOML); overrides PMT_LAB_CONFIG and the default location",
    )
    parser.add_argument(
        "-v", "--verbose", action="count", default=0, help="more log output on stderr (-vv: debug)"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (_module, help_text) in COMMANDS.items():
        if every or name == command:
            command_module(name).register(subparsers)  # type: ignore[attr-defined]
        else:
            subparsers.add_parser(name, help=help_text)
    return parser


def _command_named(arguments: Sequence[str]) -> str | None:
    """The command ``arguments`` name, if any: the first word that is not a top-level option
    (``--config FILE`` or an abbreviation of it takes the word after it)."""
    words = iter(arguments)
    for word in words:
        if word == "--":
            return next(words, None)
        if word.startswith("--") and "=" not in word:
            if "--config".startswith(word):
                next(words, None)
            continue
        if word.startswith("-"):
            continue
        return word
    return None


def _configure_logging(verbosity: int) -> None:
    level = logging.WARNING - 10 * min(verbosity, 2)
    logging.basicConfig(
        level=level, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s"
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI and return its exit code.

    Parameters
    ----------
    argv
        Arguments without the program name; ``None`` reads ``sys.argv``.
    """
    arguments = list(sys.argv[1:] if argv is None else argv)
    args = build_parser(_command_named(arguments), every=False).parse_args(arguments)
    _configure_logging(args.verbose)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        # No sub-command: the TUI in a terminal; piped or scripted, the station's status.
        command = "tui" if sys.stdin.isatty() and sys.stdout.isatty() else "status"
        args = build_parser(command, every=False).parse_args([*arguments, command])
        handler = args.handler
    try:
        return handler(args)
    except PmtLabError as exc:
        sys.stderr.write(f"pmt-lab: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("pmt-lab: interrupted\n")
        return 130
    except Exception as exc:
        from pmt_lab.commands.failures import translate

        known = translate(exc)  # bad input met inside a library: a message, not a traceback
        if known is None:
            raise
        sys.stderr.write(f"pmt-lab: {known}\n")
        return known.exit_code
