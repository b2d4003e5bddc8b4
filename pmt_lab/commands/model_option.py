"""``--model auto|calibration|paper`` and ``--batch``: which material model a design or a
morph uses (the forward model's counterpart of ``design --ratios``).

``auto`` takes the newest coupon calibration (``pmt-lab calibrate model``) of the batch
— ``--batch``, else the batch of ``--sample`` where the command has one, else the newest
of any batch — when the configured database exists and holds one, else the paper's
values (for ``morph``: the model the design recorded); ``calibration`` insists on a
calibration; ``paper`` forces the paper's values.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from pmt_lab.commands.common import database_exists
from pmt_lab.errors import BadInputError

if TYPE_CHECKING:
    from pmt_lab.db import Database
    from pmt_lab.morph.material import MaterialModel

MODEL_SOURCES = ("auto", "calibration", "paper")


def add_model_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--model`` and ``--batch``."""
    parser.add_argument(
        "--model",
        choices=MODEL_SOURCES,
        default="auto",
        help="forward-model parameters: auto (the newest coupon calibration of the batch "
        "when the database has one, else the paper's), calibration (or fail), paper",
    )
    parser.add_argument(
        "--batch",
        metavar="LABEL",
        help="use this batch's newest coupon calibration (default: the sample's batch, else "
        "the newest of any batch)",
    )


def choose_material(
    args: argparse.Namespace, db: Database | None = None, batch: str | int | None = None
) -> tuple[MaterialModel | None, str]:
    """The material model to use and a note saying where it comes from.

    Returns None for the model when the caller's default applies (``auto`` without a
    calibration).
    """
    from pmt_lab.morph.material import MaterialModel

    if args.model == "paper":
        return MaterialModel(), "paper (forced with --model paper)"
    wanted = args.batch if args.batch is not None else batch
    own = db is None
    if own:
        exists, where = database_exists(args)
        if not exists:
            if args.model == "calibration":
                raise BadInputError(
                    f"--model calibration: there is no database at {where} to read one from"
                )
            return None, f"no database at {where}"
        from pmt_lab.commands.common import open_db_from_args

        db, _ = open_db_from_args(args)
    assert db is not None
    try:
        from pmt_lab.reports.model_calibration import newest_calibration

        found = newest_calibration(db, wanted)
    finally:
        if own:
            db.dispose()
    if found is None:
        scope = f"batch {wanted}" if wanted is not None else "any batch"
        if args.model == "calibration":
            raise BadInputError(
                f"--model calibration: no coupon calibration for {scope}; run "
                "`pmt-lab calibrate model --sample ID` or use --model auto|paper"
            )
        return None, f"no coupon calibration for {scope}"
    cal_id, material, label = found
    return material, f"calibration {cal_id} (batch {label})"
