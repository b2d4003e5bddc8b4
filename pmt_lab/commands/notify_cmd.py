"""``pmt-lab notify test``: send one notification to every configured URL, now.

apprise is imported when the command runs (inside :mod:`pmt_lab.notify`'s functions), not
when the CLI starts.
"""

from __future__ import annotations

import argparse
import json
import sys

from pmt_lab.commands.common import add_json_option, load_from_args
from pmt_lab.errors import BadInputError


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``notify`` command group."""
    parser = subparsers.add_parser("notify", help="notifications when the bench needs a person")
    actions = parser.add_subparsers(dest="notify_action", metavar="ACTION", required=True)
    test = actions.add_parser("test", help="send one test notification to every notify.urls URL")
    add_json_option(test)
    test.set_defaults(handler=run_test)


def run_test(args: argparse.Namespace) -> int:
    """Send one notice to each URL of ``notify.urls``; exit 1 if any delivery failed."""
    from pmt_lab.notify import Notice, apprise_sender, redact_url

    settings = load_from_args(args).settings
    if not settings.notify.urls:
        raise BadInputError(
            "notify.urls is empty: name at least one apprise URL in the config file "
            "([notify] urls = [...]) or in PMT_LAB_NOTIFY__URLS"
        )
    senders = [(redact_url(url), apprise_sender(url)) for url in settings.notify.urls]
    notice = Notice(
        title=f"pmt-lab test from {settings.station.name}",
        body=(
            f"Notifications from station {settings.station.name} reach you here: this is "
            "where the bench will say when it needs a person."
        ),
        event="notify.test",
    )
    sent: list[str] = []
    failed: list[dict[str, str]] = []
    for name, send in senders:
        try:
            error = send(notice)
        except Exception as exc:  # a plugin's own error: report it, try the next URL
            error = f"{type(exc).__name__}: {exc}"
        if error is None:
            sent.append(name)
            sys.stderr.write(f"sent     {name}\n")
        else:
            failed.append({"to": name, "error": error})
            sys.stderr.write(f"FAILED   {name}: {error}\n")
    if args.json:
        print(json.dumps({"sent": sent, "failed": failed}))
    return 1 if failed else 0
