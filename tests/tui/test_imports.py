"""The app never imports a simulator: import it in a fresh interpreter and look."""

from __future__ import annotations

import subprocess
import sys


def test_importing_the_app_loads_no_simulator() -> None:
    probe = (
        "import sys\n"
        "import pmt_lab.tui.app\n"
        "bad = sorted(m for m in sys.modules if m.startswith('pmt_lab.simulators'))\n"
        "print(','.join(bad))\n"
    )
    result = subprocess.run(
        [sys.executable, "-P", "-c", probe], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == ""
