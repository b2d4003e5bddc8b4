"""What the Run screen shows, kept by the app and updated from engine events.

The app owns one :class:`RunModel`; the protocol listener and the app's handlers update
it, and screens read it when the app says it changed (attributes down).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

from pmt_lab.protocols.engine import EngineEvent, ProtocolRun

logger = logging.getLogger(__name__)


def nominal_durations(params: object) -> dict[str, float]:
    """The PMT protocol's timed steps and their nominal time in s (swelling: its minimum;
    drying to constant mass: its longest); empty for parameters of another protocol."""
    names = {
        "swelling": "swelling_min",
        "exposure": "exposure",
        "wash": "wash",
        "drying": "drying",
        "postcure": "postcure",
    }
    return {
        step: float(getattr(params, field_name))
        for step, field_name in names.items()
        if isinstance(getattr(params, field_name, None), int | float)
    }


#: How each engine event changes a step's state on screen.
_STEP_STATE = {
    "step.started": "running",
    "step.resumed": "running",
    "step.completed": "done",
    "step.fault": "fault",
    "step.interrupted": "interrupted",
    "step.repeat": "pending",
}


@dataclass
class Progress:
    """The newest countdown progress of a timed phase."""

    step: str
    label: str
    done: float
    total: float


@dataclass
class RunModel:
    """The run on screen: steps and their states, the current step, readings, hazard."""

    run_id: int | None = None
    sample: str = ""
    status: str = "no run"
    message: str = ""
    steps: list[tuple[str, str, str | None]] = field(default_factory=list)
    """(name, title, hazard) in protocol order."""
    states: dict[str, str] = field(default_factory=dict)
    attempts: dict[str, int] = field(default_factory=dict)
    current: str | None = None
    prompt: str = ""
    prompt_text: str = ""
    """What the open prompt asks the technician (empty when none is open)."""
    progress: Progress | None = None
    masses: list[float] = field(default_factory=list)
    """Blot-and-weigh masses of the current weighing series, g."""
    constancy: str = ""
    last_reading: str = ""
    irradiance: float | None = None
    protocol_time: float = 0.0
    printer_uv: bool = False
    lamp_uv: bool = False
    log: list[str] = field(default_factory=list)
    busy: str = ""
    """What the run (or the simulated bench) is working on now, empty when nothing."""
    busy_since: float | None = None
    """Wall time (``time.monotonic``) the work began (the app sets it)."""
    nominal: dict[str, float] = field(default_factory=dict)
    """Timed steps' nominal durations in s (swelling: its minimum), from the parameters."""
    started: dict[str, float] = field(default_factory=dict)
    """Protocol time each step's current attempt started."""
    result: str = ""
    """The run's result once the scan is evaluated (mean and max deviation)."""

    @classmethod
    def of(cls, run: ProtocolRun, sample: str) -> RunModel:
        """The model of ``run`` as it stands (a resumed run shows its finished steps)."""
        model = cls(run.run_id, sample, run.status, run.state.message)
        model.steps = [(s.name, s.title or s.name, s.hazard) for s in run.steps]
        for name, _, _ in model.steps:
            state = run.state.steps.get(name)
            model.states[name] = state.status if state is not None else "pending"
            model.attempts[name] = state.attempts if state is not None else 0
        model.protocol_time = run.state.protocol_time
        model.nominal = nominal_durations(run.params)
        for name, state in run.state.steps.items():
            if state.started_at is not None:
                model.started[name] = state.started_at
        return model

    def time_left(self) -> float:
        """Protocol time (s) the timed steps still need: the current one's countdown (the
        swelling's minimum, for the swelling) and every pending timed step in full.
        Prompts and weighings come on top."""
        left = 0.0
        for name, _, _ in self.steps:
            state = self.states.get(name, "pending")
            if state == "done" or name not in self.nominal:
                continue
            total = self.nominal[name]
            if state == "pending":
                left += total
                continue
            since = self.protocol_time - self.started.get(name, self.protocol_time)
            part = max(0.0, total - since) if name == "swelling" else total
            if self.progress is not None and self.progress.step == name and name != "swelling":
                part = max(0.0, self.progress.total - self.progress.done)
            left += part
        return left

    @property
    def uv(self) -> str:
        """The hazard banner's text, empty when no UV is on."""
        parts = []
        if self.printer_uv:
            parts.append("PRINTER UV ON — the LCD is exposing; do not open the cover")
        if self.lamp_uv:
            parts.append("LAMP UV ON — 405 nm flood lamp; keep the shield closed")
        return "   |   ".join(parts)

    def apply(self, event: EngineEvent) -> None:
        """Update from one engine event."""
        self.protocol_time = event.protocol_time
        kind, step, payload = event.kind, event.step, event.payload
        if kind in _STEP_STATE and step is not None:
            self.states[step] = _STEP_STATE[kind]
            self.current = step
            if kind in ("step.started", "step.resumed") and step not in self.started:
                self.started[step] = event.protocol_time
            if kind == "step.repeat":
                self.started.pop(step, None)
            if kind == "step.started":
                self.started[step] = event.protocol_time
                self.attempts[step] = int(payload.get("attempt", 1))
                self.progress = None
                self.masses = []
                self.constancy = ""
            if kind == "step.completed":
                self.prompt = ""
                self.prompt_text = ""
                if self.progress is not None and self.progress.step == step:
                    self.progress = None
        elif kind == "status":
            self.status = str(payload.get("status", self.status))
            self.message = str(payload.get("message", ""))
        elif kind == "prompt":
            self.current = step or self.current
            self.prompt_text = str(payload.get("text", ""))
        elif kind == "progress" and step is not None:
            self.progress = Progress(
                step, str(payload.get("label", "")), float(payload["done"]), float(payload["total"])
            )
        elif kind == "weighing":
            self.masses.append(float(payload["value"]))
            self.last_reading = f"{payload['value']:.4f} g (balance, stable)"
        elif kind == "mass_constancy":
            self.constancy = f"{payload.get('state', '')}: {payload.get('reason', '')}"
        elif kind == "irradiance":
            self.irradiance = float(payload["value"])
            self.last_reading = f"{self.irradiance:.1f} mW/cm² (radiometer)"
        elif kind in ("measurement", "reading"):
            region = f" {payload['region']}" if payload.get("region") else ""
            self.last_reading = (
                f"{payload['quantity']}{region}: {payload['value']:g} {payload['unit']}"
            )
        elif kind == "step.irreversible" and step == "exposure":
            self.printer_uv = True
        elif kind == "operator.confirmed" and payload.get("key") == "exposure/end":
            self.printer_uv = False
        elif kind == "lamp.on":
            self.lamp_uv = True
        elif kind in ("lamp.off", "devices.safe"):
            self.lamp_uv = False
        elif kind == "busy":
            self.busy = str(payload.get("label", ""))
        elif kind == "scan.evaluated" and payload.get("mean_deviation_pct") is not None:
            mean, peak = payload["mean_deviation_pct"], payload.get("max_deviation_pct")
            self.result = f"mean deviation {float(mean):.2f} %" + (
                f", max {float(peak):.2f} %" if peak is not None else ""
            )
        elif kind == "uv.interrupted":
            if payload.get("lamp_off_verified"):
                self.lamp_uv = False
            if payload.get("lcd_dark_confirmed") or payload.get("printer_stopped"):
                self.printer_uv = False
            self.log.append(f"{kind} {step or ''} {payload.get('why', '')}".strip())
        if kind in ("operator.confirmed", "operator.chose", "operator.entered", "measurement"):
            self.prompt = ""
            self.prompt_text = ""
        if kind in ("step.fault", "run.aborted", "run.scrapped", "run.completed", "run.paused"):
            what = payload.get("error") or payload.get("reason") or ""
            self.log.append(f"{kind} {step or ''} {what}".strip())

    def live(self) -> dict[str, Any]:
        """What a watcher or a dashboard needs of this model, JSON-able."""
        titles = {name: title for name, title, _ in self.steps}
        countdown = None
        if self.progress is not None and self.progress.step == self.current:
            countdown = {
                "label": self.progress.label,
                "left_s": round(max(0.0, self.progress.total - self.progress.done), 1),
                "total_s": round(self.progress.total, 1),
            }
        return {
            "run_id": self.run_id,
            "sample": self.sample,
            "status": self.status,
            "message": self.message,
            "step": self.current,
            "step_title": titles.get(self.current or "", ""),
            "waiting_for": self.prompt_text or None,
            "countdown": countdown,
            "protocol_time_s": round(self.protocol_time, 1),
            "uv": self.uv,
        }
