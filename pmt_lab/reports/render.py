"""Rendering Table 1 and Table 2 as text for people, CSV for spreadsheets, JSON for scripts."""

from __future__ import annotations

import csv
import io
import json

from pmt_lab.reports.tables import Summary, Table1, Table2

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
