"""The technician as the protocol sees them: each request a modal dialog.

:class:`TuiOperator` implements :class:`~pmt_lab.protocols.operator.Operator`. A request
switches the app to the Run screen and pushes a dialog; the protocol's task waits on a
future the dialog's dismissal resolves, so the event loop never blocks. Esc answers
"not now" (:class:`~pmt_lab.protocols.operator.OperatorDeclined`). If the run is aborted
while a dialog is open, the dialog is closed. On a simulated station, a confirmation is
then acted out on the simulators (:class:`~pmt_lab.tui.context.BenchHands`).
"""

from __future__ import annotations

import asyncio
import logging
from typing import TYPE_CHECKING, Any, TypeVar

from textual.screen import ModalScreen

from pmt_lab.protocols.operator import (
    Choice,
    Confirmation,
    MeasurementRequest,
    OperatorDeclined,
    TextRequest,
    Warning_,
)
from pmt_lab.tui.dialogs import (
    ChoiceDialog,
    ConfirmDialog,
    FileDialog,
    MeasureDialog,
    TextDialog,
)

if TYPE_CHECKING:
    from pmt_lab.tui.app import PmtLabApp
    from pmt_lab.tui.context import BenchHands

logger = logging.getLogger(__name__)

T = TypeVar("T")

#: Dialogs that are the protocol's own prompts (a prompt never waits for one of these).
PROMPTS = (ChoiceDialog, ConfirmDialog, MeasureDialog, TextDialog)


class TuiOperator:
    """Answers the protocol's requests through dialogs on ``app``.

    Parameters
    ----------
    app
        The running app.
    hands
        Acts on a simulated bench after each confirmation (``None`` at a real bench).
    """

    def __init__(self, app: PmtLabApp, hands: BenchHands | None = None) -> None:
        self.app = app
        self.hands = hands
        self.asked: list[str] = []
        """Keys of every request asked, in order."""

    async def _ask(self, key: str, screen: ModalScreen[Any]) -> Any:
        self.asked.append(key)
        loop = asyncio.get_running_loop()
        answer: asyncio.Future[Any] = loop.create_future()

        def dismissed(value: Any) -> None:
            if not answer.done():
                answer.set_result(value)

        await self._wait_for_other_dialog()
        if self.app.current_mode != "run":
            await self.app.switch_mode("run")  # the prompt brings its screen forward
        self.app.push_screen(screen, callback=dismissed)
        self.app.prompt_shown(key)
        try:
            value = await answer
        except asyncio.CancelledError:
            if screen.is_attached and screen is self.app.screen:
                self.app.pop_screen()
            raise
        if value is None:
            raise OperatorDeclined(f"{key}: not now")
        return value

    async def _wait_for_other_dialog(self) -> None:
        """While the technician is in a dialog of their own (a form, a question), the
        prompt waits: it must not take keys typed for that dialog."""
        other = self.app.screen
        if not isinstance(other, ModalScreen) or isinstance(other, PROMPTS):
            return
        self.app.notify(
            "the run is waiting for you: finish or close this dialog to see its prompt",
            severity="warning",
        )
        closed = asyncio.Event()

        def check() -> None:
            if not (other.is_attached and self.app.screen is other):
                closed.set()

        timer = self.app.set_interval(0.05, check)  # wall time: the technician's
        try:
            await closed.wait()
        finally:
            timer.stop()

    async def confirm(self, request: Confirmation) -> None:
        """Show the instruction; on a simulated bench, act it out once confirmed."""
        hazard = request.key.startswith(("exposure/", "postcure/"))
        await self._ask(request.key, ConfirmDialog(request, hazard=hazard))
        if self.hands is not None:
            self.app.set_busy(f"the simulated bench acts out {request.key}")
            try:
                await self.hands.confirmed(request)
            finally:
                self.app.set_busy("")

    async def acknowledge(self, request: Warning_) -> None:
        """Show the warning until it is acknowledged."""
        await self._ask(request.key, ConfirmDialog(Confirmation(request.key, request.text), True))

    async def measure(self, request: MeasurementRequest) -> float:
        """Ask for the reading (validated against unit and range in the dialog)."""
        value = await self._ask(request.key, MeasureDialog(request))
        return request.check(float(value))

    async def choose(self, request: Choice) -> str:
        """Ask for one of the options. Esc puts the decision off: the engine stops the run,
        devices safe, resumable (``F5`` or ``r`` goes on). Only "the devices could not be
        made safe" cannot be put off (the lamp may be on): Esc asks again."""
        while True:
            try:
                return str(await self._ask(request.key, ChoiceDialog(request)))
            except OperatorDeclined:
                if not request.key.startswith("safe_state/"):
                    raise
                self.app.notify(
                    "the lamp may be on: switch it off at its controller, then choose",
                    severity="error",
                )

    async def enter_text(self, request: TextRequest) -> str:
        """Ask for a short text; a simulated bench may offer one (its scan's path)."""
        offered = None
        if self.hands is not None:
            self.app.set_busy("the simulated bench prepares the answer (scanning the film)")
            try:
                offered = await self.hands.suggested_text(request)
            finally:
                self.app.set_busy("")
        value = request.value or offered or ""  # a path that failed is kept to be corrected
        dialog = (
            FileDialog(request, value) if request.kind == "file" else TextDialog(request, value)
        )
        return str(await self._ask(request.key, dialog))
