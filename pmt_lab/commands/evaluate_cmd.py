"""``pmt-lab evaluate SCAN TARGET``: deviation of a scanned film from its target.

Prints the paper's numbers (mean/max deviation in mm and % of the target's bounding-box
diagonal, edge shells), writes the maps, and with ``--json`` prints the contract's one
JSON object. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pmt_lab.commands.bounds import whole
from pmt_lab.commands.common import (
    add_db_option,
    add_json_option,
    add_operator_option,
    open_db_from_args,
)
from pmt_lab.design.targets import BUILTIN_TARGETS

if TYPE_CHECKING:
    from pmt_lab.db import Database
    from pmt_lab.db.repository import Actor


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``evaluate`` command."""
    parser = subparsers.add_parser(
        "evaluate",
        help="scan-to-target deviation: registration, deviation map, edge shells",
        description=(
            "Align a scan (STL/PLY/OBJ, mm) to its target by principal axes, four sign "
            "hypotheses and ICP; report each scan vertex's distance to the target surface "
            "in mm and in %% of the target's bounding-box diagonal, the mean in 2 mm shells "
            "from the target's free edge, and write a coloured PLY, PNG maps and plots."
        ),
    )
    parser.add_argument("scan", help="scan mesh file (STL, PLY or OBJ), mm")
    parser.add_argument(
        "target", help="target mesh file (STL, PLY or OBJ), mm, or dome, saddle or gyroid"
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="folder for the maps and tables (default: ./<scan name>-evaluation)",
    )
    parser.add_argument(
        "--verify-pose",
        action="store_true",
        help="also check the pose by an independent global search (differential evolution)",
    )
    parser.add_argument(
        "--edge-metric",
        choices=("euclidean", "geodesic"),
        default="euclidean",
        help="distance from the free edge for the shells: straight line (default) or along "
        "the surface",
    )
    parser.add_argument(
        "--backend",
        choices=("auto", "numpy", "igl"),
        default="auto",
        help="closest-point backend (auto: libigl if installed, else numpy/scipy)",
    )
    parser.add_argument(
        "--seed", type=whole(0, 2**32 - 1), default=0, help="seed of the subsamples (default 0)"
    )
    parser.add_argument(
        "--allow-mismatch",
        action="store_true",
        help="report a scan that does not fit the target at all instead of rejecting it",
    )
    parser.add_argument(
        "--sample",
        metavar="ID",
        help="store the scan, the evaluation and its files with this sample (label or id) "
        "in the database",
    )
    add_db_option(parser)
    add_operator_option(parser)
    add_json_option(parser)
    parser.set_defaults(handler=run)


def _target(name: str) -> Any:
    """A mesh file's path, or the design module's built-in target (a mesh) of that name.

    A name that is neither an existing file nor a built-in is refused here, with the
    built-ins listed and the nearest one suggested (``dom`` -> ``dome``).
    """
    if name in BUILTIN_TARGETS and not Path(name).exists():
        from pmt_lab.design.targets import builtin_mesh

        return builtin_mesh(name)
    if not Path(name).exists():
        from pmt_lab.design.targets import unknown_target_error

        raise unknown_target_error(name)
    return name


def run(args: argparse.Namespace) -> int:
    """Evaluate one scan; print the summary (or the JSON object); store it if asked."""
    if args.sample is None:
        return _run(args, None)
    from pmt_lab.records import check_sample

    db, actor = open_db_from_args(args)
    try:
        sample_id, label = check_sample(db, args.sample)  # unknown: exit 2 before any work
        return _run(args, _Storage(db, actor, sample_id, label))
    finally:
        db.dispose()


@dataclass(frozen=True)
class _Storage:
    """Where ``--sample`` stores the result."""

    db: Database
    actor: Actor
    sample_id: int
    label: str


def _run(args: argparse.Namespace, storage: _Storage | None) -> int:
    from pmt_lab.evaluation import evaluate
    from pmt_lab.evaluation.maps import write_outputs

    target = _target(args.target)
    sys.stderr.write(f"pmt-lab: evaluating {args.scan} against {args.target} ...\n")
    result = evaluate(
        args.scan,
        target,
        verify=args.verify_pose,
        seed=args.seed,
        edge_metric=args.edge_metric,
        backend=args.backend,
        allow_mismatch=args.allow_mismatch,
    )
    out = Path(args.out) if args.out else Path.cwd() / f"{Path(args.scan).stem}-evaluation"
    sys.stderr.write(f"pmt-lab: writing maps to {out}\n")
    files = write_outputs(result, out, stem=Path(args.scan).stem)
    payload = result.as_dict(files)
    if storage is not None:
        from pmt_lab.records import store_evaluation

        stored = store_evaluation(
            storage.db,
            storage.actor,
            storage.sample_id,
            args.target,
            args.scan,
            result,
            files,
            event=True,
        )
        payload.update(
            sample=storage.label,
            evaluation_id=stored["evaluation_id"],
            scan_id=stored["scan_id"],
        )
        sys.stderr.write(
            f"pmt-lab: stored scan {stored['scan_id']} and evaluation "
            f"{stored['evaluation_id']} with sample {storage.label}\n"
        )
    if result.chirality is not None and result.chirality.mirrored:
        sys.stderr.write(f"pmt-lab: warning: {result.chirality.warning()}\n")
    if args.json:
        print(json.dumps(payload))
        return 0
    _print_summary(payload)
    return 0


def _print_summary(d: dict[str, Any]) -> None:
    s = d["stats"]
    reg = d["registration"]
    print(f"scan      {d['scan']['source']}  ({d['scan']['vertices']} vertices)")
    print(f"target    {d['target']['source']}  (bounding-box diagonal {d['diagonal_mm']:.2f} mm)")
    print(f"{'':10}{'mm':>10}{'%':>9}")
    for label, key in [
        ("mean", "mean"),
        ("median", "median"),
        ("RMS", "rms"),
        ("P95", "p95"),
        ("max", "max"),
    ]:
        print(f"{label:<10}{s[key + '_mm']:>10.3f}{s[key + '_pct']:>9.2f}")
    print(
        f"signed    mean {s['signed_mean_mm']:+.3f} mm, range {s['signed_min_mm']:+.3f} .. "
        f"{s['signed_max_mm']:+.3f} mm"
    )
    print("hypotheses (mean distance of all scan vertices after ICP):")
    for i, h in enumerate(reg["hypotheses"]):
        mark = "*" if i == reg["winner"] else " "
        bound = ">=" if h["score_is_lower_bound"] else "  "
        conv = "" if h["converged"] else "  (not converged)"
        signs = " ".join(f"{x:+.0f}" for x in h["signs"])
        print(
            f" {mark} [{signs}]  {bound}{h['score_mm']:.4f} mm  "
            f"{h['iterations']} ICP + {h['polish_iterations']} polish iterations{conv}"
        )
    check = d["pose_check"]
    if check is not None:
        verdict = "agrees" if check["agrees"] else "DISAGREES: ICP missed a better pose"
        print(
            f"pose check (differential evolution): {verdict}; {check['score_mm']:.4f} mm vs "
            f"ICP {check['icp_score_mm']:.4f} mm, poses {check['rotation_difference_deg']:.2f}°"
            f" / {check['translation_difference_mm']:.3f} mm apart"
        )
    mirror = d.get("chirality")
    if mirror is not None:
        verdict = "MIRRORED?" if mirror["mirrored"] else "not mirrored"
        print(
            f"mirror    {verdict}: the scan's mirror image fits with "
            f"{mirror['mirror_mean_deviation_mm']:.3f} mm mean deviation "
            f"(the scan: {mirror['direct_mean_deviation_mm']:.3f} mm)"
        )
    print(f"edge shells ({d['edge_metric']} distance from the free edge):")
    print(f"  {'from':>6} {'to':>6} {'n':>8} {'mean mm':>9} {'mean %':>8}")
    for sh in d["shells"]:
        mm = "-" if sh["mean_deviation_mm"] is None else f"{sh['mean_deviation_mm']:.3f}"
        pct = "-" if sh["mean_deviation_pct"] is None else f"{sh['mean_deviation_pct']:.2f}"
        print(f"  {sh['from_mm']:>6g} {sh['to_mm']:>6g} {sh['n']:>8} {mm:>9} {pct:>8}")
    for kind, path in d["files"].items():
        print(f"{kind:<12}{path}")
