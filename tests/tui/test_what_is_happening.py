"""The Run screen says what is happening: work longer than half a second is named with its
time so far, the whole protocol's timed steps left are shown, and the end of a run shows
its result (mean and max deviation)."""

from __future__ import annotations

import asyncio
from typing import Any

from textual.widgets import Input, Static

from pmt_lab.tui.app import PmtLabApp
from pmt_lab.tui.dialogs import FileDialog, PickDialog
from tests.tui.test_run import dialog, wait_for
from tests.tui.test_uv_safety import seed_run


def shown(app: PmtLabApp, selector: str) -> str:
    return str(app.screen_stack[0].query_one(selector, Static).render())  # the Run screen


class SlowEvaluator:
    def __init__(self) -> None:
        self.release = asyncio.Event()

    async def evaluate_scan(self, path: str) -> dict[str, object]:
        await self.release.wait()  # an ICP on a large scan: tens of seconds at the bench
        return {"mean_deviation_pct": 4.52, "max_deviation_pct": 14.41}


async def test_time_left_busy_indicator_and_result(
    app: PmtLabApp, bench: Any, tmp_path: Any
) -> None:
    evaluator = SlowEvaluator()
    bench.context.evaluator_for = lambda sample_id, target: evaluator
    scan = tmp_path / "film.stl"
    scan.write_text("solid film\nendsolid film\n")
    seed_run(bench.context.db, "wash")
    async with app.run_test(size=(120, 40)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the resume offer")
        await pilot.press("enter")
        await wait_for(pilot, lambda: getattr(dialog(app), "key", "") == "wash/start", "wash")
        # wash 600 s + drying 3600 s + post-cure 300 s still to come
        await wait_for(
            pilot, lambda: "1 h 15 min of timed steps left" in shown(app, "#protocol-left"), "left"
        )
        while True:
            await wait_for(pilot, lambda: dialog(app) is not None, "a prompt")
            d = dialog(app)
            if isinstance(d, FileDialog):
                break
            if d.key.startswith("measure/"):
                value = {"irr": "32.7", "non": "21.9"}[d.request.region]
                d.query_one(Input).value = value
            await pilot.press("enter")
            await pilot.pause()
        d.query_one("#answer", Input).value = str(scan)
        await pilot.press("enter")
        await wait_for(pilot, lambda: "evaluating the scan" in shown(app, "#busy"), "busy")
        assert "working" in shown(app, "#busy")
        evaluator.release.set()
        await wait_for(pilot, lambda: app.model.status == "completed", "the end")
        await wait_for(pilot, lambda: shown(app, "#busy") == "", "busy to clear")
        result = shown(app, "#result")
        assert "mean deviation 4.52 %, max 14.41 %" in result and "Samples (3)" in result
        assert shown(app, "#protocol-left") == ""
        await app.close_station()


async def test_the_run_screen_names_the_prompt_in_words(app: PmtLabApp, bench: Any) -> None:
    seed_run(bench.context.db, "wash")
    async with app.run_test(size=(120, 40)) as pilot:
        await wait_for(pilot, lambda: isinstance(app.screen, PickDialog), "the resume offer")
        await pilot.press("enter")
        await wait_for(pilot, lambda: getattr(dialog(app), "key", "") == "wash/start", "wash")
        d = dialog(app)
        await wait_for(pilot, lambda: "waiting for" in shown(app, "#step-prompt"), "the prompt")
        text = shown(app, "#step-prompt")
        assert "wash/start" not in text  # the request's key is not for the technician
        assert d.text.split("\n")[0][:30] in " ".join(text.split())
        await app.close_station()
