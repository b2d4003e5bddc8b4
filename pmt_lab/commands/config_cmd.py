"""``pmt-lab config show|init``: the effective station config and a commented default file."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from pmt_lab.commands.common import add_db_option, add_json_option, load_from_args
from pmt_lab.config import (
    CONFIG_ENV_VAR,
    default_config_path,
    default_config_text,
    effective_values,
)
from pmt_lab.errors import BadInputError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``config show`` and ``config init``."""
    parser = subparsers.add_parser("config", help="show or create the station config")
    sub = parser.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="print the effective config and where each value came from")
    add_db_option(show)
    add_json_option(show)
    show.set_defaults(handler=run_show)
    init = sub.add_parser("init", help="write a commented default config file")
    init.add_argument(
        "path",
        nargs="?",
        help=f"where to write it (default: --config, ${CONFIG_ENV_VAR} or {default_config_path()})",
    )
    init.add_argument("--force", action="store_true", help="overwrite an existing file")
    init.set_defaults(handler=run_init)


def run_show(args: argparse.Namespace) -> int:
    """Print every config field with its effective value and its origin."""
    loaded = load_from_args(args)
    rows = effective_values(loaded)
    if args.json:
        payload = {
            "file": str(loaded.file),
            "file_exists": loaded.file_exists,
            "values": {name: {"value": value, "source": origin} for name, value, origin in rows},
        }
        print(json.dumps(payload))
        return 0
    note = "" if loaded.file_exists else " (not present: defaults apply)"
    print(f"# config file: {loaded.file}{note}")
    width = max(len(name) for name, _, _ in rows)
    value_width = min(48, max(len(value) for _, value, _ in rows))
    for name, value, origin in rows:
        print(f"{name:<{width}}  {value:<{value_width}}  [{origin}]")
    return 0


def run_init(args: argparse.Namespace) -> int:
    """Write the commented default config file; refuse to overwrite without ``--force``."""
    import os

    target = args.path or args.config or os.environ.get(CONFIG_ENV_VAR) or default_config_path()
    path = Path(target).expanduser()
    if path.exists() and not args.force:
        raise BadInputError(f"{path} already exists; use --force to overwrite it")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(default_config_text(), encoding="utf-8")
    tmp.replace(path)
    print(f"wrote {path}")
    return 0
