"""Allow ``python -m pmt_lab``."""

from pmt_lab.cli import main

raise SystemExit(main())
