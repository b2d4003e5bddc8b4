"""Child process that computes one design for the TUI (``python -P -m pmt_lab.tui.design_worker``).

The design pipeline is seconds of numpy and Python; run in the app's process, even on a
thread, it holds the GIL long enough to stall the event loop. So the Designs screen starts
this module as a subprocess: arguments TARGET PERIMETER PRINTER OUT_DIR, one JSON object
on stdout (``files``, ``target``, ``iterations``), errors on stderr with exit code 1.
It never touches the database; the app stores the files it wrote.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import os
import sys
from typing import Any

logger = logging.getLogger(__name__)

TARGETS = ("dome", "saddle", "gyroid")
PERIMETERS = ("none", "partial", "full")


def compute_design(target_name: str, perimeter: str, printer: str, out_dir: str) -> dict[str, Any]:
    """Design a built-in target and write its files into ``out_dir``; return their paths."""
    from pathlib import Path

    from pmt_lab.design.exports import write_all
    from pmt_lab.design.pipeline import DesignParameters, design
    from pmt_lab.design.targets import builtin_target
    from pmt_lab.errors import BadInputError
    from pmt_lab.records import mesh_ply_bytes

    if target_name not in TARGETS:
        raise BadInputError(f"target {target_name!r}: use {', '.join(TARGETS)}")
    if perimeter not in PERIMETERS:
        raise BadInputError(f"perimeter {perimeter!r}: use {', '.join(PERIMETERS)}")
    params = DesignParameters(perimeter=perimeter, printer=printer)  # type: ignore[arg-type]
    result = design(builtin_target(target_name), params)
    files = write_all(result, Path(out_dir))
    target_ply = Path(out_dir) / f"{result.target.name}-target.ply"
    target_ply.write_bytes(mesh_ply_bytes(result.target.vertices, result.target.faces))
    return {
        "files": {role: str(path) for role, path in files.items() if path},
        "target": result.target.name,
        "target_mesh": str(target_ply),
        "iterations": result.solution.iterations,
    }


async def compute_in_child(
    target_name: str, perimeter: str, printer: str, out_dir: str
) -> dict[str, Any]:
    """Run :func:`compute_design` in a child process; await its JSON answer."""
    proc = await asyncio.create_subprocess_exec(
        sys.executable,
        "-P",
        "-m",
        "pmt_lab.tui.design_worker",
        target_name,
        perimeter,
        printer,
        out_dir,
        stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE,
    )
    out, err = await proc.communicate()
    if proc.returncode != 0:
        lines = err.decode(errors="replace").strip().splitlines()
        raise RuntimeError(lines[-1] if lines else f"design worker exited {proc.returncode}")
    answer: dict[str, Any] = json.loads(out)
    return answer


def main(argv: list[str]) -> int:
    """Compute the design named by ``argv`` and write its JSON to stdout."""
    # Yield the CPU to the app the technician is looking at.
    with contextlib.suppress(OSError, AttributeError):
        os.nice(10)
    try:
        answer = compute_design(*argv)
    except Exception as exc:
        sys.stderr.write(f"{type(exc).__name__}: {exc}\n")
        return 1
    sys.stdout.write(json.dumps(answer) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
