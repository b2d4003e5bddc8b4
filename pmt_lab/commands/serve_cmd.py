"""``pmt-lab serve``: the bench TUI in a browser, for watching a long run from anywhere.

textual-serve, aiohttp and the app are imported when the command runs.
"""

from __future__ import annotations

import argparse
import sys

from pmt_lab.commands.common import add_db_option, add_operator_option, load_from_args
from pmt_lab.errors import BadInputError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``serve`` command."""
    parser = subparsers.add_parser("serve", help="the bench TUI in a browser (textual-serve)")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1; any other needs the access token)",
    )
    parser.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    parser.add_argument(
        "--watch",
        action="store_true",
        help="read-only: every browser watches the station's runs and no action is accepted",
    )
    parser.add_argument(
        "--new-token",
        action="store_true",
        help="create (or replace) the access token, print it once, and exit",
    )
    parser.add_argument(
        "--simulated",
        action="store_true",
        help="serve the simulated station even if real devices are configured",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="simulated station only: clock seconds per wall second to start with",
    )
    add_db_option(parser)
    add_operator_option(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Serve the TUI until interrupted (or create the access token)."""
    from pmt_lab.serve import app_command, create_token, is_loopback, read_token, secrets_path

    loaded = load_from_args(args)
    secret_file = secrets_path(loaded.file)
    host, port = str(args.host), int(args.port)
    if not 0 < port < 65536:
        raise BadInputError(f"--port {port}: must be 1 to 65535")
    where = f"http://{'[' + host + ']' if ':' in host else host}:{port}/"
    if args.new_token:
        created = create_token(secret_file)
        print(f"access token (shown only now; stored in {secret_file}): {created}")
        print(f"open {where}?token={created}  (use this station's address for {host})")
        return 0
    # once a station has a token, every page asks for it, on loopback too
    token = read_token(secret_file)
    if not is_loopback(host):
        if token is None:
            raise BadInputError(
                f"--host {host} is not a loopback address: serving beyond this machine needs "
                f"an access token and there is none in {secret_file}; create one with "
                "`pmt-lab serve --new-token` (it is printed once), or serve on 127.0.0.1"
            )
    tui = ["--watch"] if args.watch else []
    if args.simulated:
        tui.append("--simulated")
    if not args.speed > 0:
        raise BadInputError(f"--speed {args.speed:g}: must be above 0")
    if args.speed != 1.0:
        tui += ["--speed", f"{args.speed:g}"]
    if args.db:
        tui += ["--db", str(args.db)]
    if args.operator:
        tui += ["--operator", str(args.operator)]
    config = loaded.file if loaded.file_exists else None
    station = loaded.settings.station.name
    mode = "watch only" if args.watch else "first browser controls, others watch"
    access = "access token required" if token else "no token: this machine only"
    banner = (
        f"pmt-lab serve: station {station} on {where}  ({mode}; {access})\nPress Ctrl+C to stop.\n"
    )
    from pmt_lab.serve import serve

    try:
        serve(
            app_command(config, tui),
            host,
            port,
            token=token,
            title=f"pmt-lab · {station}",
            banner=banner,
        )
    except OSError as exc:
        sys.stderr.write(f"pmt-lab: cannot listen on {host}:{port}: {exc.strerror or exc}\n")
        return 1
    return 0
