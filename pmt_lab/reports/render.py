"""Rendering Table 1 and Table 2 as text for people, CSV for spreadsheets, JSON for scripts."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict
from typing import TYPE_CHECKING

from pmt_lab.reports.deviations import SpecimenDeviation
from pmt_lab.reports.tables import Summary, Table1, Table2

if TYPE_CHECKING:
    from pmt_lab.evaluation.figures import DeviationRow

FORMATS = ("text", "csv", "json")


def _cell(summary: Summary, digits: int) -> str:
    if summary.n == 0 or summary.mean is None:
        return "—"
    sd = "—" if summary.sd is None else f"{summary.sd:.{digits}f}"
    return f"{summary.mean:.{digits}f} ± {sd} (n={summary.n})"


def table1_text(table: Table1) -> str:
    """Table 1 as an aligned text table with units."""
    head = f"Table 1 — {table.quantity} ({table.unit}), mean ± SD (n specimens)"
    rows = [("step", "irr (exposed)", "non (unexposed)")]
    rows += [
        (f"{r.step.number} {r.step.description}", _cell(r.irr, 2), _cell(r.non, 2))
        for r in table.rows
    ]
    return _align(head, rows)


def table2_text(table: Table2) -> str:
    """Table 2 as an aligned text table (ratios are dimensionless)."""
    head = "Table 2 — ratios per specimen, mean ± SD (n specimens)"
    rows = [("ratio", "irr (exposed)", "non (unexposed)")]
    rows.append(
        (
            "swelling ratio (step 2 / step 1)",
            _cell(table.swelling_ratio["irr"], 3),
            _cell(table.swelling_ratio["non"], 3),
        )
    )
    rows.append(
        (
            "shrinkage ratio (step 6 / step 2)",
            _cell(table.shrinkage_ratio["irr"], 3),
            _cell(table.shrinkage_ratio["non"], 3),
        )
    )
    rows.append(("strain differential (irr / non − 1)", _cell(table.strain_differential, 3), ""))
    return _align(head, rows)


def _align(head: str, rows: list[tuple[str, str, str]]) -> str:
    widths = [max(len(row[i]) for row in rows) for i in range(3)]
    lines = [head, ""]
    for index, row in enumerate(rows):
        lines.append("  ".join(cell.ljust(widths[i]) for i, cell in enumerate(row)).rstrip())
        if index == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _csv(rows: list[list[object]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerows(["" if v is None else v for v in row] for row in rows)
    return buffer.getvalue().rstrip("\n")


def table1_csv(table: Table1) -> str:
    """One line per step and region: step,name,region,mean,sd,n,unit."""
    rows: list[list[object]] = [["step", "name", "region", "mean", "sd", "n", "unit"]]
    for r in table.rows:
        for region, s in (("irr", r.irr), ("non", r.non)):
            rows.append([r.step.number, r.step.name, region, s.mean, s.sd, s.n, table.unit])
    return _csv(rows)


def table2_csv(table: Table2) -> str:
    """One line per ratio and region: ratio,region,mean,sd,n."""
    rows: list[list[object]] = [["ratio", "region", "mean", "sd", "n"]]
    for name, by_region in (
        ("swelling_ratio", table.swelling_ratio),
        ("shrinkage_ratio", table.shrinkage_ratio),
    ):
        for region, s in by_region.items():
            rows.append([name, region, s.mean, s.sd, s.n])
    s = table.strain_differential
    rows.append(["strain_differential", "", s.mean, s.sd, s.n])
    return _csv(rows)


def table1_json(table: Table1) -> str:
    """``{quantity, unit, steps: [{step, name, description, irr, non}]}``."""
    return json.dumps(
        {
            "quantity": table.quantity,
            "unit": table.unit,
            "steps": [
                {
                    "step": r.step.number,
                    "name": r.step.name,
                    "description": r.step.description,
                    "irr": r.irr.as_dict(),
                    "non": r.non.as_dict(),
                }
                for r in table.rows
            ],
        }
    )


def table2_json(table: Table2) -> str:
    """The CLI contract: swelling_ratio, shrinkage_ratio → {irr, non}; strain_differential."""
    return json.dumps(table.as_dict())


def _deviation_rows(rows: list[SpecimenDeviation]) -> list[DeviationRow]:
    from pmt_lab.evaluation.figures import DeviationRow

    return [
        DeviationRow(
            f"{r.sample} MIRRORED?" if r.mirrored else r.sample,
            r.target,
            r.perimeter,
            r.mean_mm,
            r.mean_pct,
            r.max_mm,
            r.max_pct,
            r.shells_pct,
        )
        for r in rows
    ]


def deviations_text(rows: list[SpecimenDeviation]) -> str:
    """The deviation table as aligned text (mm and % of the target's diagonal)."""
    from pmt_lab.evaluation.figures import deviation_table, format_table

    if not rows:
        return "no evaluated scans yet"
    return format_table(deviation_table(_deviation_rows(rows)))


def deviations_csv(rows: list[SpecimenDeviation]) -> str:
    """The deviation table as CSV (same columns as the text)."""
    from pmt_lab.evaluation.figures import deviation_table

    return _csv([list(r) for r in deviation_table(_deviation_rows(rows))])


def deviations_json(rows: list[SpecimenDeviation]) -> str:
    """``{"specimens": [{sample, target, perimeter, mean_mm, mean_pct, max_mm, max_pct,
    shells_pct, mirrored}]}``."""
    return json.dumps({"specimens": [asdict(r) for r in rows]})
