"""Modal dialogs: each a ``ModalScreen[T]`` that dismisses with its answer.

Operator requests of the protocol (:mod:`pmt_lab.protocols.operator`) become dialogs
here: confirmations, measurements with their unit and allowed range, choices, short
texts. A dialog answers ``None`` when the technician declines (Esc); the operator turns
that into :class:`~pmt_lab.protocols.operator.OperatorDeclined`, which the engine treats
as a fault to retry or abort.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TypeVar

from textual import on
from textual.app import ComposeResult
from textual.await_complete import AwaitComplete
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, DirectoryTree, Input, Label, OptionList, Select, Static
from textual.widgets.option_list import Option

from pmt_lab.protocols.operator import Choice, Confirmation, MeasurementRequest, TextRequest

logger = logging.getLogger(__name__)

T = TypeVar("T")


def parse_number(text: str) -> float:
    """Parse a typed number (a decimal comma is accepted); raise ``ValueError``."""
    cleaned = text.strip().replace(",", ".")
    if not cleaned:
        raise ValueError("type a number")
    try:
        value = float(cleaned)
    except ValueError:
        raise ValueError(f"{text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise ValueError(f"{text!r} is not a finite number")
    return value


class _Dialog(ModalScreen[T | None]):
    """Shared frame: a title, a body, an error line, buttons; Esc declines."""

    BINDINGS = [Binding("escape", "decline", "Not now")]
    DEFAULT_CLASSES = "dialog"

    def __init__(self, title: str, text: str, *, key: str = "") -> None:
        super().__init__()
        self.dialog_title = title
        self.text = text
        self.key = key
        self._answered = False

    def compose_body(self) -> ComposeResult:
        """The dialog's fields (none by default)."""
        yield from ()

    def compose_buttons(self) -> ComposeResult:
        """The dialog's buttons."""
        yield Button("OK", variant="primary", id="ok")

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Label(self.dialog_title, id="dialog-title")
            yield Static(self.text, id="dialog-text")
            yield from self.compose_body()
            yield Label("", id="dialog-error")
            with Horizontal(id="dialog-buttons"):
                yield from self.compose_buttons()

    def show_error(self, message: str) -> None:
        """Say what is wrong with the answer and keep the dialog open."""
        self.query_one("#dialog-error", Label).update(message)

    def dismiss(self, result: T | None = None) -> AwaitComplete:
        """Answer once: a second Enter of a fast burst finds the dialog already closing
        (dismissing twice popped the screen under it and crashed the app)."""
        if self._answered:
            return AwaitComplete(asyncio.sleep(0))
        self._answered = True
        return super().dismiss(result)

    @on(Button.Pressed, "#cancel")
    def action_decline(self) -> None:
        """Close without an answer (Esc, or any dialog's Cancel / Not now button)."""
        self.dismiss(None)


class ConfirmDialog(_Dialog[bool]):
    """Do something, then confirm (Enter); Esc: not now."""

    BINDINGS = [
        Binding("enter", "confirm", "Done", priority=True),
        # A confirmation has no text field: the simulated clock's speed key works here too.
        Binding("f", "app.fast_forward", "Speed", show=False),
    ]

    def __init__(self, request: Confirmation, hazard: bool = False) -> None:
        super().__init__("Confirm", request.text, key=request.key)
        if hazard:
            self.add_class("hazard")

    def compose_buttons(self) -> ComposeResult:
        yield Button("Done  ⏎", variant="primary", id="ok")
        yield Button("Not now  Esc", id="cancel")

    def action_confirm(self) -> None:
        """The technician has done it."""
        self.dismiss(True)

    @on(Button.Pressed, "#ok")
    def _ok(self) -> None:
        self.dismiss(True)


class YesNoDialog(_Dialog[bool]):
    """A question with a default of No: a dangerous action needs a deliberate ``y``."""

    BINDINGS = [Binding("y", "yes", "Yes"), Binding("n", "no", "No")]

    def __init__(self, title: str, text: str, yes: str = "Yes") -> None:
        super().__init__(title, text)
        self.yes = yes

    def compose_buttons(self) -> ComposeResult:
        yield Button(f"{self.yes}  (y)", variant="error", id="yes")
        yield Button("No  (n)", variant="primary", id="no")

    def on_mount(self) -> None:
        self.query_one("#no", Button).focus()

    def action_yes(self) -> None:
        """Yes."""
        self.dismiss(True)

    def action_no(self) -> None:
        """No."""
        self.dismiss(False)

    @on(Button.Pressed, "#yes")
    def _yes(self) -> None:
        self.dismiss(True)

    @on(Button.Pressed, "#no")
    def _no(self) -> None:
        self.dismiss(False)


class InputDialog(_Dialog[str]):
    """One line of input, checked by ``validate`` (returns an error text or ``None``)."""

    def __init__(
        self,
        title: str,
        text: str,
        *,
        key: str = "",
        placeholder: str = "",
        validate: Callable[[str], str | None] | None = None,
        value: str = "",
    ) -> None:
        super().__init__(title, text, key=key)
        self.placeholder = placeholder
        self.validate = validate
        self.initial = value

    def compose_body(self) -> ComposeResult:
        yield Input(value=self.initial, placeholder=self.placeholder, id="answer")

    def compose_buttons(self) -> ComposeResult:
        yield Button("OK  ⏎", variant="primary", id="ok")
        yield Button("Cancel  Esc", id="cancel")

    def on_mount(self) -> None:
        self.query_one("#answer", Input).focus()

    def _submit(self) -> None:
        text = self.query_one("#answer", Input).value
        error = self.validate(text) if self.validate is not None else None
        if error:
            self.show_error(error)
            return
        self.dismiss(text.strip())

    @on(Input.Submitted)
    def _submitted(self) -> None:
        self._submit()

    @on(Button.Pressed, "#ok")
    def _ok(self) -> None:
        self._submit()


class TextDialog(InputDialog):
    """A short text the protocol asks for (a reason, a file path)."""

    def __init__(self, request: TextRequest, value: str = "") -> None:
        def check(text: str) -> str | None:
            if len(text.strip()) < request.min_length:
                return f"at least {request.min_length} characters, please"
            return None

        super().__init__("Enter text", request.text, key=request.key, validate=check, value=value)


class FileDialog(TextDialog):
    """A file's path: typed (kept when it was wrong) or picked in the folder tree below."""

    def __init__(self, request: TextRequest, value: str = "") -> None:
        super().__init__(request, value)
        start = Path(value).expanduser().parent if value else Path.cwd()
        self.start = start if start.is_dir() else Path.cwd()

    def compose_body(self) -> ComposeResult:
        yield from super().compose_body()
        yield Static("or pick it (Tab to the tree, Enter on a file):", classes="dialog-hint")
        yield DirectoryTree(self.start, id="picker")

    @on(DirectoryTree.FileSelected)
    def _picked_file(self, event: DirectoryTree.FileSelected) -> None:
        answer = self.query_one("#answer", Input)
        answer.value = str(event.path)
        answer.focus()


class MeasureDialog(_Dialog[float]):
    """A reading in the request's unit, rejected (with the range) when outside it."""

    def __init__(self, request: MeasurementRequest) -> None:
        super().__init__("Measurement", request.text, key=request.key)
        self.request = request

    def compose_body(self) -> ComposeResult:
        r = self.request
        with Horizontal(id="measure-row"):
            yield Input(placeholder=f"{r.low:g}–{r.high:g}", id="answer", type="text")
            yield Label(f" {r.unit}", id="unit")
        region = f", {r.region} region" if r.region else ""
        yield Label(
            f"{r.quantity}{region}; allowed {r.low:g}–{r.high:g} {r.unit}", id="measure-range"
        )

    def compose_buttons(self) -> ComposeResult:
        yield Button("Record  ⏎", variant="primary", id="ok")
        yield Button("Not now  Esc", id="cancel")

    def on_mount(self) -> None:
        self.query_one("#answer", Input).focus()

    def _submit(self) -> None:
        text = self.query_one("#answer", Input).value
        try:
            value = self.request.check(parse_number(text))
        except ValueError as exc:
            self.show_error(str(exc))
            return
        self.dismiss(value)

    @on(Input.Submitted)
    def _submitted(self) -> None:
        self._submit()

    @on(Button.Pressed, "#ok")
    def _ok(self) -> None:
        self._submit()


class ChoiceDialog(_Dialog[str]):
    """Pick one option: arrow keys and Enter, or the option's number."""

    def __init__(self, request: Choice) -> None:
        super().__init__("Choose", request.text, key=request.key)
        self.options = request.options

    def compose_body(self) -> ComposeResult:
        yield OptionList(
            *(Option(f"{i}  {o}", id=f"o{i}") for i, o in enumerate(self.options, 1)),
            id="choices",
        )

    def compose_buttons(self) -> ComposeResult:
        yield Button("Not now  Esc", id="cancel")

    def on_mount(self) -> None:
        self.query_one(OptionList).focus()

    def on_key(self, event: object) -> None:
        key = getattr(event, "key", "")
        if key.isdigit() and 1 <= int(key) <= len(self.options):
            self.dismiss(self.options[int(key) - 1])

    @on(OptionList.OptionSelected)
    def _picked(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(self.options[event.option_index])


class PickDialog(_Dialog[int]):
    """Pick one of several rows (a sample, a run to resume); answers the row's id."""

    def __init__(self, title: str, text: str, rows: Sequence[tuple[int, str]]) -> None:
        super().__init__(title, text)
        self.rows = list(rows)

    def compose_body(self) -> ComposeResult:
        yield OptionList(*(Option(label, id=f"r{i}") for i, label in self.rows), id="choices")

    def compose_buttons(self) -> ComposeResult:
        yield Button("Cancel  Esc", id="cancel")

    def on_mount(self) -> None:
        self.query_one(OptionList).focus()

    @on(OptionList.OptionSelected)
    def _picked(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(self.rows[event.option_index][0])


class FormDialog(_Dialog[dict[str, str]]):
    """Several labelled fields (inputs, or selects when options are given).

    ``validate`` gets the answers and returns an error text or ``None``.
    """

    def __init__(
        self,
        title: str,
        text: str,
        fields: Sequence[tuple[str, str, str, Sequence[str] | None]],
        validate: Callable[[dict[str, str]], str | None],
    ) -> None:
        super().__init__(title, text)
        self.fields = list(fields)
        """(name, label, initial value, options or None)"""
        self.validate = validate

    def compose_body(self) -> ComposeResult:
        for name, label, value, options in self.fields:
            with Horizontal(classes="form-row"):
                yield Label(label, classes="form-label")
                if options is None:
                    yield Input(value=value, id=f"f-{name}", classes="form-field")
                else:
                    yield Select(
                        [(o, o) for o in options],
                        value=value if value in options else options[0],
                        allow_blank=False,
                        id=f"f-{name}",
                        classes="form-field",
                    )

    def compose_buttons(self) -> ComposeResult:
        yield Button("Save  ⏎", variant="primary", id="ok")
        yield Button("Cancel  Esc", id="cancel")

    def on_mount(self) -> None:
        self.query(".form-field").first().focus()

    def answers(self) -> dict[str, str]:
        """The fields' current values."""
        out: dict[str, str] = {}
        for name, _, _, options in self.fields:
            if options is None:
                out[name] = self.query_one(f"#f-{name}", Input).value.strip()
            else:
                out[name] = str(self.query_one(f"#f-{name}", Select).value)
        return out

    def _submit(self) -> None:
        answers = self.answers()
        error = self.validate(answers)
        if error:
            self.show_error(error)
            return
        self.dismiss(answers)

    @on(Input.Submitted)
    def _submitted(self) -> None:
        self._submit()

    @on(Button.Pressed, "#ok")
    def _ok(self) -> None:
        self._submit()
