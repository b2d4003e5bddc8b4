"""The scripted operator: what a dry run's technician does before answering."""

from __future__ import annotations

import asyncio

import pytest

from pmt_lab.protocols.operator import OperatorDeclined, Request, ScriptedOperator, TextRequest


async def test_a_text_answer_may_be_the_result_of_work_done_first() -> None:
    done: list[str] = []

    async def scan_then_name(request: Request) -> str:
        await asyncio.sleep(0)
        done.append(request.key)
        return "/scans/film.stl"

    operator = ScriptedOperator(answers={"scan/*": scan_then_name})
    assert await operator.enter_text(TextRequest("scan/file", "give the path")) == (
        "/scans/film.stl"
    )
    assert done == ["scan/file"]
    assert operator.keys() == ["scan/file"]


async def test_plain_and_missing_text_answers() -> None:
    operator = ScriptedOperator(answers={"reason/a": "lamp was replaced", "reason/b": "no"})
    assert await operator.enter_text(TextRequest("reason/a", "why?")) == "lamp was replaced"
    assert await operator.enter_text(TextRequest("reason/c", "why?")) == "scripted dry run"
    with pytest.raises(OperatorDeclined, match="too short"):
        await operator.enter_text(TextRequest("reason/b", "why?"))
