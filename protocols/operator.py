"""What a protocol may ask of the person at the bench.

Steps ask through an :class:`Operator`: confirm that something is done, enter a
measurement (with its unit and allowed range), choose one of several options, type a
reason, or acknowledge a warning. The TUI answers with dialogs, the CLI with prompts, a
dry run with a :class:`ScriptedOperator`. Every request has a stable ``key`` (e.g.
``measure/initial/length/irr``) so scripts and tests can address it.

An operator may refuse (:class:`OperatorDeclined`), which the engine treats as a pause.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Awaitable, Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol


class OperatorDeclined(Exception):
    """The operator would not or could not answer; the run pauses."""


@dataclass(frozen=True)
class Confirmation:
    """Ask the operator to do something and confirm when done."""

    key: str
    text: str


@dataclass(frozen=True)
class MeasurementRequest:
    """Ask for one reading; the answer must lie in ``[low, high]`` of ``unit``."""

    key: str
    text: str
    quantity: str
    unit: str
    low: float
    high: float
    region: str | None = None

    def check(self, value: float) -> float:
        """Return ``value`` if it is finite and within range, else raise ``ValueError``."""
        if not math.isfinite(value) or not self.low <= value <= self.high:
            raise ValueError(
                f"{self.quantity} {value:g} {self.unit} is outside the allowed range "
                f"{self.low:g}–{self.high:g} {self.unit}"
            )
        return value


@dataclass(frozen=True)
class Choice:
    """Ask the operator to pick one option."""

    key: str
    text: str
    options: tuple[str, ...]


@dataclass(frozen=True)
class TextRequest:
    """Ask for a short free text, such as the reason for an override."""

    key: str
    text: str
    min_length: int = 3
    value: str = ""
    """What the answer field starts with (the path tried last time, to correct it)."""
    kind: Literal["text", "file"] = "text"
    """``file``: the answer is a path to an existing file (a face may offer a picker)."""


@dataclass(frozen=True)
class Warning_:
    """A warning the operator must acknowledge before the run goes on."""

    key: str
    text: str


Request = Confirmation | MeasurementRequest | Choice | TextRequest | Warning_


class Operator(Protocol):
    """The person at the bench, as the protocol sees them."""

    async def confirm(self, request: Confirmation) -> None:
        """Return once the operator confirms."""

    async def measure(self, request: MeasurementRequest) -> float:
        """Return a reading within the request's range, in its unit."""

    async def choose(self, request: Choice) -> str:
        """Return one of ``request.options``."""

    async def enter_text(self, request: TextRequest) -> str:
        """Return at least ``request.min_length`` characters."""

    async def acknowledge(self, request: Warning_) -> None:
        """Return once the operator has read the warning."""


Answer = float | str | None
Rule = Callable[[Request], Answer | Awaitable[Answer]]


@dataclass
class ScriptedOperator:
    """An operator that answers from a script, for dry runs and tests.

    Parameters
    ----------
    answers
        Request key → answer (a value, an option, a text) or a callable computing it
        from the request; for confirmations, a callable is what the person does before
        confirming (it may return an awaitable). Keys may end in ``*`` to match a prefix.
    measure_default
        Answers measurement requests that no entry matches; ``None`` declines them.
    choices_default
        Option picked for choices no entry matches, if it is offered; else the first.
    """

    answers: Mapping[str, Answer | Rule] = field(default_factory=dict)
    measure_default: Callable[[MeasurementRequest], float] | None = None
    choices_default: str | None = None
    asked: list[Request] = field(default_factory=list)
    """Every request in the order it was asked."""

    def _lookup(self, request: Request) -> tuple[bool, Answer | Awaitable[Answer]]:
        entry: Answer | Rule = None
        found = False
        if request.key in self.answers:
            entry, found = self.answers[request.key], True
        else:
            for key, value in self.answers.items():
                if key.endswith("*") and request.key.startswith(key[:-1]):
                    entry, found = value, True
                    break
        if callable(entry):
            return True, entry(request)
        return found, entry

    async def _act(self, request: Request) -> None:
        # A script entry for a confirmation is what the person does before confirming
        # (put the film on the pan, press Print); it may be a coroutine.
        found, result = self._lookup(request)
        if found and inspect.isawaitable(result):
            await result

    async def confirm(self, request: Confirmation) -> None:
        """Do what the script says for this key, then confirm."""
        self.asked.append(request)
        await self._act(request)

    async def acknowledge(self, request: Warning_) -> None:
        """Acknowledge at once."""
        self.asked.append(request)
        await self._act(request)

    async def measure(self, request: MeasurementRequest) -> float:
        """Answer from the script or ``measure_default``; values are range-checked."""
        self.asked.append(request)
        found, answer = self._lookup(request)
        if isinstance(answer, int | float | str):
            try:
                return request.check(float(answer))
            except ValueError as exc:
                raise OperatorDeclined(f"scripted answer for {request.key}: {exc}") from None
        if self.measure_default is None:
            raise OperatorDeclined(f"no scripted answer for {request.key}")
        return request.check(self.measure_default(request))

    async def choose(self, request: Choice) -> str:
        """Answer from the script, else ``choices_default`` or the first option."""
        self.asked.append(request)
        found, answer = self._lookup(request)
        if found:
            if answer not in request.options:
                raise OperatorDeclined(
                    f"scripted answer {answer!r} is not an option of "
                    f"{request.key}: {', '.join(request.options)}"
                )
            return str(answer)
        if self.choices_default in request.options:
            return str(self.choices_default)
        return request.options[0]

    async def enter_text(self, request: TextRequest) -> str:
        """Answer from the script, else a text naming the dry run."""
        self.asked.append(request)
        found, answer = self._lookup(request)
        if found and inspect.isawaitable(answer):
            answer = await answer  # what the person does to get the text (scan, then name)
        text = str(answer) if found and answer is not None else "scripted dry run"
        if len(text.strip()) < request.min_length:
            raise OperatorDeclined(f"scripted text for {request.key} is too short")
        return text

    def keys(self) -> Sequence[str]:
        """Return the keys of every request asked so far."""
        return [r.key for r in self.asked]
