"""The PMT fabrication protocol (pmt-paper-facts.md, "Protocol steps").

measure parent film (Table 1 step 1) → swell to constant mass → measure (2) → PET
sandwich on the LCD, measure (3) → expose 80–90 s → measure (4) → acetone wash, measure
(5) → dry, measure (6) → post-cure 5 min at ~20 mW/cm² → scan → summary.

Every parameter has the paper's value (or, where the paper gives none, a station default
said so in its docstring) and a validated range. Protocols never import a user interface.
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pmt_lab.protocols.engine import ProtocolDefinition, RunAborted, Step, StepContext
from pmt_lab.protocols.mass_constancy import MassConstancy
from pmt_lab.protocols.operator import MeasurementRequest, OperatorDeclined
from pmt_lab.protocols.pmt_devices import PMTDevices
from pmt_lab.protocols.recorder import MeasurementRecord

logger = logging.getLogger(__name__)

HOUR = 3600.0
#: The paper's exposure window, s: shortest time that cures through the full thickness.
EXPOSURE_WINDOW = (80.0, 90.0)


class PMTParameters(BaseModel):
    """Parameters of the PMT protocol; times in s, irradiance in mW/cm²."""

    model_config = ConfigDict(extra="forbid", use_attribute_docstrings=True, frozen=True)

    weigh_interval: float = Field(default=1800.0, ge=60.0, le=6 * HOUR)
    """Time between blot-and-weigh prompts while swelling (station default 30 min)."""
    mass_epsilon: float = Field(default=0.005, gt=0.0, le=0.05)
    """Relative mass change below which a weighing counts as constant (0.5 %)."""
    mass_consecutive: int = Field(default=2, ge=1, le=10)
    """Consecutive constant weighings needed."""
    swelling_min: float = Field(default=12 * HOUR, ge=0.0, le=72 * HOUR)
    """Shortest immersion in the second monomer (paper: ≥ 12 h)."""
    swelling_max: float = Field(default=48 * HOUR, ge=HOUR, le=168 * HOUR)
    """Immersion after which the operator decides (station default 48 h)."""
    balance_timeout: float = Field(default=60.0, gt=0.0, le=600.0)
    """Longest wait for a stable balance reading."""
    exposure: float = Field(default=85.0, gt=0.0, le=600.0)
    """LCD exposure time (paper: 80–90 s; outside only with an override reason)."""
    exposure_override_reason: str | None = Field(default=None, min_length=10, max_length=500)
    """Why the exposure lies outside 80–90 s (required for any such value)."""
    wash: float = Field(default=1800.0, ge=60.0, le=4 * HOUR)
    """Acetone wash time (the paper gives none; station default 30 min)."""
    drying_mode: Literal["timed", "constant-mass"] = "timed"
    """Dry for a fixed time, or until the mass is constant."""
    drying: float = Field(default=24 * HOUR, ge=600.0, le=168 * HOUR)
    """Drying time (timed) or the longest drying (constant mass); station default 24 h."""
    postcure: float = Field(default=300.0, ge=10.0, le=3600.0)
    """Post-cure time at the target irradiance (paper: 5 min)."""
    irradiance: float = Field(default=20.0, gt=0.0, le=200.0)
    """Post-cure irradiance at the film (paper: ~20 mW/cm²)."""
    irradiance_tolerance: float = Field(default=0.10, gt=0.0, le=0.5)
    """Allowed relative deviation of the irradiance; outside it the post-cure is suspended."""
    irradiance_interval: float = Field(default=10.0, ge=1.0, le=60.0)
    """How often the irradiance is read during the post-cure."""
    scan: bool = True
    """Ask for the scan file after the post-cure."""
    exposure_pattern: Literal["design", "calibration"] = "design"
    """What the LCD exposes: the sample's design, or the printer's calibration pattern (a
    run chosen explicitly without a design)."""

    @model_validator(mode="after")
    def _check(self) -> Self:
        low, high = EXPOSURE_WINDOW
        if not low <= self.exposure <= high and self.exposure_override_reason is None:
            raise ValueError(
                f"exposure = {self.exposure:g} s is outside the paper's {low:g}–{high:g} s; "
                "give exposure_override_reason to use it anyway"
            )
        if self.swelling_max < self.swelling_min:
            raise ValueError(
                f"swelling_max = {self.swelling_max:g} s is shorter than swelling_min = "
                f"{self.swelling_min:g} s"
            )
        return self


def _params(ctx: StepContext) -> PMTParameters:
    assert isinstance(ctx.params, PMTParameters)
    return ctx.params


def _devices(ctx: StepContext) -> PMTDevices:
    return ctx.devices  # type: ignore[return-value]


#: The coupons as the technician knows them.
REGION_WORDS = {
    "irr": "irradiated coupon (rods)",
    "non": "unexposed coupon (membrane)",
}

#: Plausible ratios of a length to the same coupon's earlier length: (earlier step,
#: {region: (low, high)}, what the ratio is). Around the paper's Table 2 (swelling 1.70;
#: shrinkage 0.963 irradiated, 0.644 unexposed), wide enough for specimen scatter and
#: another formulation; outside, the reading is kept only with a reason.
PLAUSIBLE_RATIOS: dict[str, tuple[str, dict[str, tuple[float, float]], str]] = {
    "measure_swollen": (
        "measure_initial",
        {"irr": (1.3, 2.1), "non": (1.3, 2.1)},
        "the swelling ratio (swollen / initial)",
    ),
    "measure_dried": (
        "measure_swollen",
        {"irr": (0.88, 1.03), "non": (0.5, 0.8)},
        "the shrinkage ratio (dried / swollen)",
    ),
}

#: Longest the LCD may be confirmed dark after the planned exposure without a reason, s:
#: the printer exposes the job's stored time, the rest is the technician's confirmation.
EXPOSURE_CONFIRM_SLACK = 10.0
DRYING_CONFIRM_SLACK = 2 * 3600.0
"""s a timed drying's end may be confirmed after its countdown before the run asks why."""

#: Plausible ranges of hand measurements (mm).
LENGTH_RANGE = (5.0, 100.0)
THICKNESS_RANGE = (0.05, 5.0)


class MeasureStep(Step):
    """Ask for the coupon lengths (and thickness) of one Table 1 step."""

    def __init__(
        self,
        name: str,
        title: str,
        table1_step: int,
        readings: tuple[tuple[str, str], ...],
        prompt: str,
    ) -> None:
        self.name = name  # type: ignore[misc]
        self.title = title  # type: ignore[misc]
        self.table1_step = table1_step
        self.readings = readings
        self.prompt = prompt

    async def run(self, ctx: StepContext) -> None:
        """Ask for each reading not yet recorded; an implausible one needs a reason."""
        done: list[str] = list(ctx.data.get("done", []))
        values: dict[str, float] = dict(ctx.data.get("values", {}))
        for quantity, region in self.readings:
            key = f"measure/{self.name}/{quantity}/{region}"
            if key in done:
                continue
            low, high = THICKNESS_RANGE if quantity == "thickness" else LENGTH_RANGE
            text = f"{self.prompt}: {quantity} of the {REGION_WORDS.get(region, region)}, in mm"
            request = MeasurementRequest(key, text, quantity, "mm", low, high, region)
            while True:
                value = await ctx.ask(ctx.operator.measure(request), request)
                warning = self.implausible(ctx, quantity, region, value)
                if warning is None:
                    reason = ""
                    break
                choice = await ctx.choose(
                    f"{key}/check",
                    f"{warning}. Keep {value:g} mm (give a reason), or measure again?",
                    ("keep it, with a reason", "measure again"),
                )
                if choice == "keep it, with a reason":
                    reason = await ctx.enter_text(
                        f"{key}/reason", f"Why keep {value:g} mm? ({warning})"
                    )
                    break
            values[key] = value
            done.append(key)
            await ctx.record(
                MeasurementRecord(
                    self.table1_step,
                    quantity,
                    value,
                    "mm",
                    region,
                    "manual",
                    note=f"override: {reason}" if reason else "",
                ),
                kind="measurement",
                done=list(done),
                values=dict(values),
            )
            if reason:
                await ctx.event(
                    "measurement.override", key=key, value=value, warning=warning, reason=reason
                )

    def implausible(self, ctx: StepContext, quantity: str, region: str, value: float) -> str | None:
        """Why ``value`` does not fit the same coupon's earlier reading, or ``None``."""
        rule = PLAUSIBLE_RATIOS.get(self.name)
        if rule is None or quantity != "length":
            return None
        reference_step, bounds, what = rule
        earlier = ctx.data_of(reference_step).get("values", {})
        before = earlier.get(f"measure/{reference_step}/length/{region}")
        if not before or region not in bounds:
            return None  # a run recorded before readings were kept: nothing to compare
        ratio = value / float(before)
        low, high = bounds[region]
        if low <= ratio <= high:
            return None
        return (
            f"{what} of the {REGION_WORDS.get(region, region)} would be {ratio:.3f} "
            f"({value:g} / {float(before):g} mm); expected {low:g}–{high:g}"
        )


class SwellingStep(Step):
    """Immerse, then blot-and-weigh at an interval until the mass is constant."""

    name = "swelling"
    title = "Swelling in the second monomer"
    sample_status_while = "swelling"

    async def run(self, ctx: StepContext) -> None:
        """Weigh until constant (or the operator decides past the maximum)."""
        p = _params(ctx)
        criterion = MassConstancy(
            p.mass_epsilon, p.mass_consecutive, p.swelling_min, p.swelling_max
        )
        if "immersed_at" not in ctx.data:
            await ctx.confirm(
                "swelling/immerse",
                "Immerse the film in the MMA/TEGDMA monomer; confirm when it is in",
            )
            await ctx.checkpoint(immersed_at=ctx.clock.monotonic(), weighings=[])
        while True:
            weighings: list[list[float]] = ctx.data["weighings"]
            n = len(weighings)
            await ctx.wait(
                p.weigh_interval, label=f"until weighing {n + 1}", key=f"interval{n}", tick=60.0
            )
            await ctx.confirm(
                f"swelling/blot/{n}", "Take the film out, blot it dry and place it on the balance"
            )
            reading = await _devices(ctx).balance.weigh(timeout=p.balance_timeout)
            now = ctx.clock.monotonic()
            weighings = [*weighings, [now, reading.mass]]
            await ctx.record(
                MeasurementRecord(2, "mass", reading.mass, "g", None, "balance"),
                kind="weighing",
                weighings=weighings,
            )
            await ctx.confirm(f"swelling/return/{n}", "Put the film back into the monomer")
            verdict = criterion.evaluate([(t, m) for t, m in weighings], ctx.data["immersed_at"])
            await ctx.event(
                "mass_constancy",
                state=verdict.state,
                reason=verdict.reason,
                weighings=len(weighings),
                elapsed_h=round(verdict.elapsed / HOUR, 3),
            )
            if verdict.state == "constant":
                return
            if verdict.state == "overdue":
                choice = await ctx.choose(
                    f"swelling/overdue/{n}",
                    f"{verdict.reason}. What now?",
                    ("keep swelling", "accept as constant", "abort"),
                )
                if choice == "accept as constant":
                    await ctx.enter_text(f"swelling/accept/{n}", "Why accept it as constant?")
                    return
                if choice == "abort":
                    raise RunAborted(f"swelling not constant: {verdict.reason}")


class ExposureStep(Step):
    """Deliver the job, then time the operator-started exposure on the station clock."""

    name = "exposure"
    title = "LCD exposure (405 nm)"
    repeatable = False
    sample_status_after = "exposed"
    hazard = "UV (printer LCD)"

    async def run(self, ctx: StepContext) -> None:
        """Deliver, confirm start, count down, confirm end, record."""
        p = _params(ctx)
        if p.exposure_override_reason is not None:
            await ctx.event(
                "exposure.override", exposure=p.exposure, reason=p.exposure_override_reason
            )
        if "delivery" not in ctx.data:
            delivery = await _devices(ctx).printer.deliver_job(p.exposure)
            await ctx.checkpoint(delivery=delivery.__dict__)
            await ctx.event("job.delivered", **delivery.__dict__)
        delivery_info = ctx.data["delivery"]
        await ctx.confirm(
            "exposure/start",
            f"On the printer, select {delivery_info['filename']} and press Print. "
            "Confirm the moment the LCD lights up.",
        )
        started = ctx.clock.monotonic()
        await ctx.mark_irreversible("LCD exposure started")
        await ctx.checkpoint(started_at=started, started_wall=ctx.clock.now().isoformat())
        cut = {"at": started}

        async def lcd_off(ask: bool) -> dict[str, object]:
            cut["at"] = ctx.clock.monotonic()
            if await _devices(ctx).printer.stop_exposure():
                return {"printer_stopped": True, "lcd_dark_confirmed": True}
            if not ask:  # stopped or aborted: the face warns (the LCD may still be lit)
                return {"printer_stopped": False, "lcd_dark_confirmed": False}
            # a printer started from its touchscreen is stopped there: the person says so
            try:
                await ctx.confirm_now(
                    "exposure/stop",
                    "STOP THE PRINT on the printer's touchscreen now (the station cannot "
                    "stop it); confirm once the LCD is dark.",
                )
            except OperatorDeclined:
                return {"printer_stopped": False, "lcd_dark_confirmed": False}
            return {
                "printer_stopped": False,
                "lcd_dark_confirmed": True,
                "dark_confirmed_after_s": round(ctx.clock.monotonic() - started, 3),
            }

        def exposed() -> tuple[dict[str, object], MeasurementRecord]:
            seconds = cut["at"] - started
            return (
                {"exposed_s": round(seconds, 3), "planned_s": p.exposure},
                MeasurementRecord(4, "exposure", seconds, "s", "irr", delivery_info["printer"]),
            )

        async with ctx.uv_phase("LCD exposure", source_off=lcd_off, dose=exposed):
            await ctx.wait(p.exposure, label="exposure", key="exposed_s", tick=1.0, pausable=False)
            await ctx.confirm(
                "exposure/end",
                f"{p.exposure:g} s have passed. Confirm when the printer's LCD is dark.",
            )
        measured = ctx.clock.monotonic() - started
        note = ""
        if "measured_exposure" not in ctx.data and not (
            p.exposure - 1.0 <= measured <= p.exposure + EXPOSURE_CONFIRM_SLACK
        ):
            # the printer exposes what the job says; a late "dark" is worth a word
            reason = await ctx.enter_text(
                "exposure/late",
                f"The LCD was confirmed dark {measured:.1f} s after the start, "
                f"{p.exposure:g} s planned (allowed up to {p.exposure + EXPOSURE_CONFIRM_SLACK:g}"
                " s). What happened? (both times are kept)",
            )
            note = f"override: {reason}"
            await ctx.event(
                "exposure.flagged", planned=p.exposure, measured=round(measured, 3), reason=reason
            )
        await ctx.record(
            MeasurementRecord(
                4, "exposure", measured, "s", "irr", delivery_info["printer"], note=note
            ),
            kind="exposure.recorded",
            measured_exposure=measured,
        )
        await ctx.event(
            "exposure.record",
            planned=p.exposure,
            measured=round(measured, 3),
            file_sha256=delivery_info["sha256"],
            filename=delivery_info["filename"],
            pixel_pitch_x=delivery_info["pixel_pitch_x"],
            pixel_pitch_y=delivery_info["pixel_pitch_y"],
            started=ctx.data["started_wall"],
            ended=ctx.clock.now().isoformat(),
        )


class TimedStep(Step):
    """Start something, wait a fixed time, confirm its end (acetone wash, timed drying)."""

    def __init__(
        self,
        name: str,
        title: str,
        start: str,
        end: str,
        seconds_of: str,
        sample_status_after: str | None = None,
    ) -> None:
        self.name = name  # type: ignore[misc]
        self.title = title  # type: ignore[misc]
        self.sample_status_after = sample_status_after  # type: ignore[misc]
        self.start = start
        self.end = end
        self.seconds_of = seconds_of

    async def run(self, ctx: StepContext) -> None:
        """Confirm start, wait, confirm end."""
        seconds = float(getattr(_params(ctx), self.seconds_of))
        if not ctx.data.get("started"):
            await ctx.confirm(f"{self.name}/start", self.start)
            await ctx.checkpoint(started=True)
        await ctx.wait(seconds, label=self.title, key="waited_s", tick=10.0)
        await ctx.confirm(f"{self.name}/end", self.end)


class DryingStep(Step):
    """Dry for a fixed time, or weigh at an interval until the mass is constant."""

    name = "drying"
    title = "Drying"
    sample_status_after = "dried"

    async def run(self, ctx: StepContext) -> None:
        """Dry as the parameters say."""
        p = _params(ctx)
        if not ctx.data.get("started"):
            await ctx.confirm("drying/start", "Lay the film out to dry")
            await ctx.checkpoint(started=True, started_at=ctx.clock.monotonic(), weighings=[])
        if p.drying_mode == "timed":
            await ctx.wait(p.drying, label="drying", key="waited_s", tick=60.0)
            await ctx.confirm("drying/end", "Drying time is over: check that the film is dry")
            await _late_drying(ctx, p)
            return
        criterion = MassConstancy(p.mass_epsilon, p.mass_consecutive, 0.0, p.drying)
        while True:
            weighings: list[list[float]] = ctx.data["weighings"]
            n = len(weighings)
            await ctx.wait(
                p.weigh_interval, label=f"until weighing {n + 1}", key=f"interval{n}", tick=60.0
            )
            await ctx.confirm(f"drying/weigh/{n}", "Place the drying film on the balance")
            reading = await _devices(ctx).balance.weigh(timeout=p.balance_timeout)
            weighings = [*weighings, [ctx.clock.monotonic(), reading.mass]]
            await ctx.record(
                MeasurementRecord(6, "mass", reading.mass, "g", None, "balance"),
                kind="weighing",
                weighings=weighings,
            )
            verdict = criterion.evaluate([(t, m) for t, m in weighings], ctx.data["started_at"])
            await ctx.event(
                "mass_constancy",
                state=verdict.state,
                reason=verdict.reason,
                weighings=len(weighings),
            )
            if verdict.state == "constant":
                return
            if verdict.state == "overdue":
                choice = await ctx.choose(
                    f"drying/overdue/{n}",
                    f"{verdict.reason}. What now?",
                    ("keep drying", "accept as dry"),
                )
                if choice == "accept as dry":
                    return


async def _late_drying(ctx: StepContext, p: PMTParameters) -> None:
    """A dry film confirmed long after its countdown dried longer than planned: ask what
    happened and keep both times with the reason (``drying.flagged``), as for a late
    exposure."""
    started = ctx.data.get("started_at")
    if started is None:
        return  # a checkpoint from before the start time was kept
    measured = ctx.clock.monotonic() - float(started)
    if measured <= p.drying + DRYING_CONFIRM_SLACK:
        return
    reason = await ctx.enter_text(
        "drying/late",
        f"The film was confirmed dry {measured / 3600:.1f} h after drying started, "
        f"{p.drying / 3600:g} h planned (allowed up to "
        f"{(p.drying + DRYING_CONFIRM_SLACK) / 3600:g} h). What happened? (both times are kept)",
    )
    await ctx.event("drying.flagged", planned=p.drying, measured=round(measured, 3), reason=reason)


class IrradianceInTolerance:
    """Suspender: the lamp's irradiance at the film is outside target ± tolerance."""

    name = "irradiance"

    def __init__(self, devices: PMTDevices, target: float, tolerance: float) -> None:
        self.devices = devices
        self.target = target
        self.tolerance = tolerance
        self.last: float | None = None

    async def check(self) -> str | None:
        """Read the radiometer; return why not, or ``None``."""
        self.last = await self.devices.radiometer.irradiance()
        low, high = self.target * (1 - self.tolerance), self.target * (1 + self.tolerance)
        if low <= self.last <= high:
            return None
        return (
            f"irradiance {self.last:.1f} mW/cm² outside {low:.1f}–{high:.1f} mW/cm² "
            "(lamp warming up or drifting?)"
        )


class PostCureStep(Step):
    """Lamp on, irradiance checked, dose integrated over the cure, lamp off verified."""

    name = "postcure"
    title = "Post-cure (405 nm flood lamp)"
    repeatable = False
    sample_status_after = "cured"
    hazard = "UV (flood lamp)"

    async def run(self, ctx: StepContext) -> None:
        """Cure for ``postcure`` s of in-tolerance irradiance and record the dose."""
        p = _params(ctx)
        devices = _devices(ctx)
        await ctx.confirm(
            "postcure/place",
            "Place the dried film under the lamp, then close "
            "the shield; confirm to switch the lamp on",
        )
        guard = IrradianceInTolerance(devices, p.irradiance, p.irradiance_tolerance)
        dose = float(ctx.data.get("dose_mj", 0.0))
        samples: list[float] = list(ctx.data.get("irradiance_samples", []))
        await ctx.mark_irreversible("lamp on")
        lit = {"since": ctx.clock.monotonic(), "value": 0.0, "off_at": ctx.clock.monotonic()}

        async def lamp_off(ask: bool) -> dict[str, object]:
            await devices.lamp.switch_off()  # read back from the controller, or raises
            lit["off_at"] = ctx.clock.monotonic()
            return {"lamp_off_verified": True}

        def delivered() -> tuple[dict[str, object], MeasurementRecord]:
            # the light since the last stored reading counts too (at that reading's value)
            since = max(0.0, lit["off_at"] - lit["since"])
            value = lit["value"] or guard.last or 0.0
            total = float(ctx.data.get("dose_mj", 0.0)) + value * since
            ctx.data["dose_j"] = total / 1000.0  # kept with this attempt should it be repeated
            return (
                {"cured_s": float(ctx.data.get("cured_s", 0.0)), "dose_j": total / 1000.0},
                MeasurementRecord(6, "dose", total / 1000.0, "J/cm²", None, "radiometer"),
            )

        try:
            await devices.lamp.switch_on()
            await ctx.event("lamp.on", target=p.irradiance)
            async with ctx.uv_phase("post-cure lamp", source_off=lamp_off, dose=delivered):
                while float(ctx.data.get("cured_s", 0.0)) < p.postcure:
                    held = await ctx.hold_while(guard)
                    value = (
                        guard.last
                        if guard.last is not None
                        else await devices.radiometer.irradiance()
                    )
                    lit["value"] = value
                    step = min(
                        p.irradiance_interval, p.postcure - float(ctx.data.get("cured_s", 0.0))
                    )
                    await ctx.clock.sleep(step)
                    dose += value * (step + held)  # the lamp was on while suspended too
                    samples.append(value)
                    cured = float(ctx.data.get("cured_s", 0.0)) + step
                    ctx.progress(cured, p.postcure, "post-cure")
                    lit["since"] = ctx.clock.monotonic()  # dose accounted up to here
                    await ctx.record(
                        MeasurementRecord(6, "irradiance", value, "mW/cm²", None, "radiometer"),
                        kind="irradiance",
                        cured_s=cured,
                        dose_mj=dose,
                        irradiance_samples=samples,
                    )
        finally:
            await devices.lamp.switch_off()
        await ctx.event("lamp.off", verified=True)
        # A repeated post-cure: the film took every attempt's light, not only this one's.
        attempts_j = [*_earlier_doses_j(ctx.state.earlier), dose / 1000.0]
        note = ""
        if len(attempts_j) > 1:
            note = (
                f"attempt {len(attempts_j)}; {sum(attempts_j):.3f} J/cm² over "
                f"{len(attempts_j)} attempts"
            )
        await ctx.record(
            MeasurementRecord(6, "dose", dose / 1000.0, "J/cm²", None, "radiometer", note=note),
            kind="dose",
            dose_j=dose / 1000.0,
            attempt_doses_j=attempts_j,
            total_dose_j=sum(attempts_j),
        )
        if len(attempts_j) > 1:
            await ctx.event(
                "postcure.total", attempt_doses_j=attempts_j, total_dose_j=sum(attempts_j)
            )


def _earlier_doses_j(earlier: list[dict[str, Any]]) -> list[float]:
    """The dose (J/cm²) of each abandoned post-cure attempt, from its step data: the
    interrupted dose when it was recorded, else the dose up to the last reading."""
    return [
        float(d["dose_j"]) if "dose_j" in d else float(d.get("dose_mj", 0.0)) / 1000.0
        for d in earlier
    ]


def _is_file(path: str) -> bool:
    return Path(path).expanduser().is_file()


class ScanStep(Step):
    """Ask for the scan (STL) of the cured film and evaluate it against the target."""

    name = "scan"
    title = "Scan and evaluation"
    sample_status_after = "scanned"

    async def run(self, ctx: StepContext) -> None:
        """Record the scan file, then (when the station can) its deviation from the target."""
        if not _params(ctx).scan:
            await ctx.event("scan.skipped", reason="scan disabled for this run")
            return
        evaluator = _devices(ctx).evaluator
        if "scan_file" not in ctx.data:
            tried = str(ctx.data.get("scan_file_tried", ""))
            path = await ctx.enter_text(
                "scan/file", "Scan the film and give the STL file's path", value=tried, kind="file"
            )
            if evaluator is not None and not await asyncio.to_thread(_is_file, path):
                # a retry asks again, the path given kept to be corrected
                await ctx.checkpoint(scan_file_tried=path)
                raise FileNotFoundError(f"scan file {path} does not exist")
            await ctx.checkpoint(scan_file=path)
            await ctx.event("scan.named", file=path)
        if evaluator is None:
            await ctx.event("evaluation.skipped", reason="no target to compare the scan with")
            return
        path = str(ctx.data["scan_file"])
        try:
            async with ctx.busy("evaluating the scan against the target"):
                summary = await evaluator.evaluate_scan(path)
        except Exception:
            # not a mesh, not this film…: the retry asks for the file again, pre-filled
            ctx.data.pop("scan_file", None)
            await ctx.checkpoint(scan_file_tried=path)
            raise
        keys = (
            "evaluation_id",
            "diagonal_mm",
            "mean_deviation_mm",
            "mean_deviation_pct",
            "max_deviation_mm",
            "max_deviation_pct",
            "rms_deviation_mm",
        )
        await ctx.event("scan.evaluated", **{k: summary.get(k) for k in keys})


def build_steps(params: BaseModel) -> list[Step]:
    """Return the PMT protocol's steps (the same for every parameter set)."""
    return [
        MeasureStep(
            "measure_initial",
            "Measure the parent film",
            1,
            (("thickness", "non"), ("length", "irr"), ("length", "non")),
            "Cut 2 × 2 cm coupons and measure",
        ),
        SwellingStep(),
        MeasureStep(
            "measure_swollen",
            "Measure the swollen film",
            2,
            (("length", "irr"), ("length", "non")),
            "After swelling, measure",
        ),
        MeasureStep(
            "sandwich",
            "PET sandwich on the LCD",
            3,
            (("length", "irr"),),
            "Sandwich the film between PET films on the LCD and measure",
        ),
        ExposureStep(),
        MeasureStep(
            "measure_exposed",
            "Measure after UV",
            4,
            (("length", "irr"),),
            "Take the film out of the sandwich and measure",
        ),
        TimedStep(
            "wash",
            "Acetone wash",
            "Put the film into acetone",
            "Take the film out of the acetone",
            "wash",
            sample_status_after="washed",
        ),
        MeasureStep(
            "measure_washed",
            "Measure after the wash",
            5,
            (("length", "irr"), ("length", "non")),
            "After the wash, measure",
        ),
        DryingStep(),
        MeasureStep(
            "measure_dried",
            "Measure after drying",
            6,
            (("length", "irr"), ("length", "non")),
            "After drying, measure",
        ),
        PostCureStep(),
        ScanStep(),
    ]


PMT_PROTOCOL = ProtocolDefinition("pmt", "1", PMTParameters, build_steps)
PROTOCOLS = {PMT_PROTOCOL.name: PMT_PROTOCOL}
