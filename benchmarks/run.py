"""Run every ``bench_*.py`` in this folder (or those named) and print their figures.

Usage: ``.venv/bin/python benchmarks/run.py [NAME ...]``. Each benchmark module has a
``main() -> list[tuple[str, float, str]]`` returning (what, value, unit) rows.
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _load(path: Path) -> object:
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main(names: list[str]) -> int:
    """Run the selected benchmarks; return a process exit code."""
    paths = sorted(HERE.glob("bench_*.py"))
    if names:
        paths = [p for p in paths if p.stem.removeprefix("bench_") in names or p.stem in names]
    if not paths:
        print("no benchmark matched", file=sys.stderr)
        return 2
    for path in paths:
        module = _load(path)
        start = time.perf_counter()
        rows = module.main()  # type: ignore[attr-defined]
        elapsed = time.perf_counter() - start
        print(f"== {path.stem} ({elapsed:.1f} s)")
        for what, value, unit in rows:
            print(f"  {what:<52} {value:>12.4g} {unit}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
