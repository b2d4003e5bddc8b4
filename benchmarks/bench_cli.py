"""Start-up time of the ``pmt-lab`` command: ``--version``, ``--help`` and ``status``.

Each command runs as its own process (the console script of this venv) several times; the
figures are the fastest and the median wall time, and the fastest CPU time (user + system of
the child), which a loaded machine inflates less than the wall time. The peer in the same
run is the bare interpreter start-up (``python -c pass``) and, for scale, the imports that
``pmt-lab`` used to do for every command (``import pmt_lab.cli`` of all command modules).

Goal: ``pmt-lab --version`` ≤ 0.3 s (also ``--help`` and ``status``).
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPEATS = int(os.environ.get("PMT_BENCH_CLI_REPEATS", "7"))


def _time(command: list[str], env: dict[str, str]) -> tuple[float, float, float]:
    """Run ``command`` REPEATS times; return (fastest wall, median wall, fastest CPU), s."""
    import time

    walls, cpus = [], []
    for _ in range(REPEATS):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
        walls.append(time.perf_counter() - start)
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
    return min(walls), statistics.median(walls), min(cpus)


def main() -> list[tuple[str, float, str]]:
    """Time the start-up of the CLI's quick commands."""
    bin_dir = Path(sys.executable).parent
    pmt_lab = str(bin_dir / "pmt-lab")
    with tempfile.TemporaryDirectory() as tmp:
        # A station config of its own, database in tmp (status does not open it).
        config = Path(tmp) / "station.toml"
        config.write_text(f'[station]\nname = "bench"\n[database]\ndata_dir = "{tmp}"\n')
        env = {**os.environ, "PMT_LAB_CONFIG": str(config)}
        cases = {
            "python -c pass (peer)": [sys.executable, "-c", "pass"],
            "pmt-lab --version": [pmt_lab, "--version"],
            "pmt-lab --help": [pmt_lab, "--help"],
            "pmt-lab status": [pmt_lab, "status"],
            "all command modules (old start-up)": [
                sys.executable,
                "-c",
                "from pmt_lab.cli import COMMANDS, command_module\n"
                "for name in COMMANDS: command_module(name)",
            ],
        }
        rows: list[tuple[str, float, str]] = [
            ("load average (1 min) before", os.getloadavg()[0], "")
        ]
        for what, command in cases.items():
            fastest, median, cpu = _time(command, env)
            rows += [
                (f"{what}: wall fastest", fastest, "s"),
                (f"{what}: wall median", median, "s"),
                (f"{what}: CPU fastest", cpu, "s"),
            ]
        rows.append(("load average (1 min) after", os.getloadavg()[0], ""))
    return rows
