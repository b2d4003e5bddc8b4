"""``pmt-lab sweep SPEC.toml``: a design study, one Dask task per point.

Each point of the spec (a grid or a seeded random sample over design parameters and
material-model fields) is designed, morphed and evaluated as a Dask task: on a local
cluster sized to the machine by default, on an existing cluster with ``--scheduler`` (or
``sweep.scheduler`` in the config). Finished points are kept by content key in the point
cache as they arrive (``sweep.cache_dir``, default ``sweep-points`` in the data folder)
and their files in the station's file store, so an interrupted sweep resumes where it
stopped and sweeps share points. Writes the results table (Parquet and CSV, sorted by
predicted mean deviation), plots and ``sweep.json`` into the output folder.

Needs the ``sweep`` extra (``pip install 'pmt-lab[sweep]'``): dask, distributed, pandas,
pyarrow, bokeh. docs/sweeps.md has the spec's keys and running on a cluster.
"""

from __future__ import annotations

import argparse
import json
import sys

from pmt_lab.commands.common import add_json_option


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sweep`` command."""
    parser = subparsers.add_parser(
        "sweep",
        help="parameter sweep of design + forward model, one Dask task per point",
        description=(
            "Run a design study: every point of SPEC.toml (a grid or a seeded random sample "
            "over design and material-model parameters) is designed, morphed and evaluated "
            "as a Dask task. Finished points are kept by content key, so a rerun resumes."
        ),
    )
    parser.add_argument("spec", help="sweep specification (TOML; see docs/sweeps.md)")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="Dask scheduler of an existing cluster, e.g. tcp://HOST:8786 (default: "
        "sweep.scheduler in the config, else a local cluster)",
    )
    parser.add_argument(
        "--workers", type=int, metavar="N", help="local cluster: worker processes (default: cores)"
    )
    parser.add_argument(
        "--dashboard",
        default="127.0.0.1:0",
        metavar="ADDRESS",
        help="local cluster: dashboard address (default: a free loopback port; 'none': off)",
    )
    parser.add_argument("--out", metavar="DIR", help="output folder (default: the spec's out)")
    parser.add_argument(
        "--cache", metavar="DIR", help="point cache folder (default: sweep.cache_dir)"
    )
    parser.add_argument(
        "--serial", action="store_true", help="compute in this process, without Dask"
    )
    parser.add_argument(
        "--retry-failed", action="store_true", help="compute again the points that failed"
    )
    add_json_option(parser)
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep and print its summary."""
    from pmt_lab.errors import BadInputError

    if args.workers is not None and args.workers < 1:
        raise BadInputError(f"--workers must be at least 1, got {args.workers}")
    from pmt_lab.sweeps import missing_extra

    missing = missing_extra()
    if missing:
        raise BadInputError(
            f"pmt-lab sweep needs the 'sweep' extra ({', '.join(missing)} not installed): "
            "pip install 'pmt-lab[sweep]'"
        )
    from pmt_lab.commands.common import load_from_args
    from pmt_lab.sweeps.command import run_command

    settings = load_from_args(args).settings

    def progress(message: str) -> None:
        sys.stderr.write(f"sweep: {message}\n")
        sys.stderr.flush()

    summary, lines = run_command(args, settings, progress)
    if args.json:
        print(json.dumps(summary))
    else:
        print("\n".join(lines))
    # every point failed: the work failed (the table says why, point by point)
    return 0 if summary["done"] else 1
