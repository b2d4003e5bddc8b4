"""F1: every key of the app in one screen, and the app's actions in the command palette.

The lists are built from the bindings themselves (the app's and each screen's), so a key
added to a screen shows up here without a second copy of it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, ClassVar

from textual.app import ComposeResult, SystemCommand
from textual.binding import Binding, BindingType
from textual.containers import VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Static

if TYPE_CHECKING:
    from pmt_lab.tui.app import PmtLabApp

logger = logging.getLogger(__name__)

#: Keys that belong to no binding table: the dialogs' own.
DIALOG_KEYS = (
    ("Enter", "confirm / submit a dialog"),
    ("Esc", "not now: a prompt pauses its step; a decision stops the run, safe and resumable"),
    ("1–9", "pick that option in a choice"),
    ("Tab", "next field (the file picker under a file prompt)"),
    ("y / n", "answer a yes/no question"),
)

#: How keys are written for people.
_KEY_NAMES = {"slash": "/", "ctrl+q": "Ctrl+Q", "ctrl+t": "Ctrl+T", "ctrl+p": "Ctrl+P"}


def key_name(key: str) -> str:
    """``f5`` → ``F5``, ``ctrl+q`` → ``Ctrl+Q``, ``slash`` → ``/``."""
    if key in _KEY_NAMES:
        return _KEY_NAMES[key]
    if key.startswith("f") and key[1:].isdigit():
        return key.upper()
    return key


def _bindings(table: Iterable[BindingType]) -> list[tuple[str, str]]:
    rows = []
    for binding in table:
        if (
            isinstance(binding, Binding)
            and binding.description
            and not binding.action.startswith("switch_mode")
        ):
            rows.append((key_name(binding.key), binding.description))
    return rows


def key_table(app: PmtLabApp) -> list[tuple[str, list[tuple[str, str]]]]:
    """(section, [(key, what it does)]) for the whole app: everywhere, each screen, dialogs."""
    everywhere = [(key_name(key), f"{label} screen") for key, _, label in app.mode_keys()]
    everywhere += _bindings(app.BINDINGS)
    everywhere.append(("Ctrl+P", "command palette (every action by name)"))
    sections = [("Everywhere", everywhere)]
    for mode, screen in app.MODES.items():
        rows = _bindings(getattr(screen, "BINDINGS", ()))
        if rows:
            title = getattr(screen, "SCREEN_TITLE", mode) or mode
            sections.append((f"{title} screen", rows))
    sections.append(("Dialogs", list(DIALOG_KEYS)))
    return sections


class HelpScreen(ModalScreen[None]):
    """Every key, by where it works. Esc, F1 or q closes it."""

    DEFAULT_CLASSES = "dialog"
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("escape", "close", "Close"),
        Binding("f1", "close", "Close", show=False),
        Binding("q", "close", "Close", show=False),
    ]

    def __init__(self, sections: list[tuple[str, list[tuple[str, str]]]]) -> None:
        super().__init__()
        self.sections = sections

    def compose(self) -> ComposeResult:
        lines = []
        for title, rows in self.sections:
            lines.append(f"[b]{title}[/b]")
            lines += [f"  [b]{key:<7}[/b] {what}" for key, what in rows]
            lines.append("")
        with VerticalScroll(id="dialog"):
            yield Static("Keys (Esc closes)", id="dialog-title")
            yield Static("\n".join(lines).rstrip(), id="help-keys")

    def action_close(self) -> None:
        """Back to where the technician was."""
        self.dismiss(None)


def app_commands(app: PmtLabApp) -> list[SystemCommand]:
    """The app's actions for the command palette (Ctrl+P), beside Textual's own."""
    commands: list[tuple[str, str, Callable[[], Any]]] = [
        (f"Screen: {label}", f"switch to the {label} screen ({key})", _mode(app, mode))
        for key, mode, label in app.mode_keys()
    ]
    commands += [
        ("Run: new run", "pick a sample and start the PMT protocol", _run_action(app, "new_run")),
        ("Run: pause or resume", "F5: pause (UV off at once) or go on", app.action_pause_run),
        (
            "Run: resume an unfinished run",
            "r on Run: stopped, paused or killed runs",
            app.action_resume_run,
        ),
        ("Run: abort", "F8: abort the run after a confirmation", app.action_abort_run),
        ("Clock: speed", "f: cycle the simulated clock's speed", app.action_fast_forward),
        ("Help: keys", "F1: every key of the app", app.action_help),
        ("Quit", "q: stop any run (devices safe, resumable) and quit", app.action_request_quit),
    ]
    return [SystemCommand(title, help_text, callback) for title, help_text, callback in commands]


def _mode(app: PmtLabApp, mode: str) -> Callable[[], Any]:
    def switch() -> None:
        app.call_later(app.switch_mode, mode)

    return switch


def _run_action(app: PmtLabApp, action: str) -> Callable[[], Any]:
    def act() -> None:
        async def go() -> None:
            if app.current_mode != "run":
                await app.switch_mode("run")
            await app.screen.run_action(action)

        app.run_worker(go(), exclusive=False)

    return act
