"""The ``pmt-lab`` command line (also ``python -m pmt_lab``).

The CLI contract in DESIGN.md is an interface users script against: exit codes are
0 ok, 1 failure of the work, 2 bad input (message on stderr says what and where);
progress and logs go to stderr; with ``--json`` stdout holds exactly one JSON object.
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Sequence

from pmt_lab import __version__
from pmt_lab.commands import (
    batches,
    config_cmd,
    db_cmd,
    design_cmd,
    devices,
    dryrun_cmd,
    evaluate_cmd,
    measurements,
    morph_cmd,
    printer,
    report,
    runs,
    samples,
    sim,
    status,
    tui_cmd,
)
from pmt_lab.errors import PmtLabError

logger = logging.getLogger(__name__)

Handler = Callable[[argparse.Namespace], int]

#: Command modules in the order their commands appear in ``--help``.
COMMAND_MODULES = (
    tui_cmd,
    dryrun_cmd,
    design_cmd,
    morph_cmd,
    evaluate_cmd,
    status,
    config_cmd,
    db_cmd,
    batches,
    samples,
    measurements,
    runs,
    report,
    devices,
    sim,
    printer,
)


class _Parser(argparse.ArgumentParser):
    """Argument parser whose usage errors exit 2 with the contract's message format."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.print_usage(sys.stderr)
        sys.stderr.write(f"pmt-lab: error: {message}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """Build the full argument parser with every sub-command registered."""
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
    for module in COMMAND_MODULES:
        module.register(subparsers)
    return parser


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
    parser = build_parser()
    args = parser.parse_args(arguments)
    _configure_logging(args.verbose)
    handler: Handler | None = getattr(args, "handler", None)
    if handler is None:
        # No sub-command: the TUI in a terminal; piped or scripted, the station's status.
        command = "tui" if tui_cmd.interactive() else "status"
        args = parser.parse_args([*arguments, command])
        handler = args.handler
    try:
        return handler(args)
    except PmtLabError as exc:
        sys.stderr.write(f"pmt-lab: {exc}\n")
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write("pmt-lab: interrupted\n")
        return 130
