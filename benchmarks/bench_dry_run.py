"""The simulated dry run as a person waits for it: ``pmt-lab dry-run`` as its own process.

Three runs on one fresh database, as after ``make run`` (which installs, compiles numba's
kernels into its cache, then runs the dry run once):

1. **first run**: nothing stored yet — design, the film's forward model (in its child
   process, from the end of the exposure), scan, evaluation;
2. **warm, same target**: the design and the dried film are found again by their content
   keys (``design_cache``, ``film_cache``); the protocol, scan and evaluation run as ever;
3. **warm, new specimen** (``--seed 1``): the design is reused, the film is a new one.

Each is timed by wall clock and by CPU time (user + system of the process and its
children: the film's child process included). The load average before and after says
how busy the shared machine was. Goal (issue 21): warm ≤ 10 s, first run ≤ 20 s.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _run(arguments: list[str]) -> tuple[float, float, dict[str, object]]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(arguments, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
    return wall, cpu, json.loads(done.stdout)


def main() -> list[tuple[str, float, str]]:
    """Return (what, value, unit) rows."""
    rows: list[tuple[str, float, str]] = [("load average (1 min) at start", os.getloadavg()[0], "")]
    pmt_lab = str(Path(sys.executable).parent / "pmt-lab")
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite'}"
        cases: tuple[tuple[str, list[str]], ...] = (
            ("first run (nothing stored)", []),
            ("warm, same target", []),
            ("warm, new specimen (--seed 1)", ["--seed", "1"]),
        )
        for label, extra in cases:
            wall, cpu, out = _run([pmt_lab, "dry-run", "--db", url, "--json", *extra])
            assert out["status"] == "completed", out["status"]
            evaluation = out["evaluation"]
            assert isinstance(evaluation, dict)
            rows.append((f"[{label}] wall", wall, "s"))
            rows.append((f"[{label}] CPU (with the film's process)", cpu, "s"))
            rows.append((f"[{label}] scan mean deviation", evaluation["mean_deviation_pct"], "%"))
            rows.append((f"[{label}] load average (1 min) after", os.getloadavg()[0], ""))
    return rows
