"""``dalek limits``: the counting experiment and its upper limit (paper, "Likelihood Analysis").

    dalek limits --paper [--json] [--cl 0.95] [--model gaussian|poisson] [--brazil FIG.png]
    dalek limits [--warehouse PATH] [--json] [--cl 0.95] [--model ...] [--brazil FIG.png]

``--paper`` runs the chain on the paper's own inputs (N^obs 502,015, N_flag 81,873, N_s^obs 144,
recall 0.63, eps 0.80 +- 0.20) and shows each printed value beside the recomputed one; without
it the inputs come from the warehouse (``census.counts.warehouse_inputs``). Every intermediate
and limit is printed with its name as the paper writes it.
The lead wires it: ``p = sub.add_parser("limits"); limits_cli.add_arguments(p)``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from dalek_assets.census.limits import PAPER_PRINTED, compute_limits, paper_inputs
from dalek_assets.textfmt import format_table, jsonable

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from dalek_assets.paths import default_warehouse

    parser.add_argument("--paper", action="store_true",
                        help="the paper's own inputs instead of the warehouse's")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.add_argument("--warehouse", default=str(default_warehouse()))
    parser.add_argument("--cl", type=float, default=0.95, help="confidence level (0.95)")
    parser.add_argument("--model", choices=["gaussian", "poisson"], default="gaussian",
                        help="gaussian: the unfolded N_s and N_b as Gaussian measurements "
                        "(reproduces the paper); poisson: hepstats' counting example, "
                        "Poisson(n | N_s + N_b) with Gaussian constraints")
    parser.add_argument("--brazil", metavar="PNG", help="write fig:brazil to this file")
    parser.set_defaults(func=run)


def _fmt(v) -> str:
    if v is None:
        return ""
    v = float(v)
    if math.isnan(v):
        return "n/a"
    if v == int(v) and abs(v) >= 1:
        return f"{int(v):,}"
    return f"{v:,.2f}" if abs(v) >= 100 else f"{v:.6g}"


def run(args: argparse.Namespace) -> int:
    if args.paper:
        inputs = paper_inputs()
    else:
        from dalek_assets.census.counts import warehouse_inputs
        from dalek_assets.warehouse.store import Warehouse

        try:
            inputs = warehouse_inputs(Warehouse(args.warehouse))
        except ValueError as exc:  # e.g. nothing flagged yet: no counting experiment
            print(f"dalek limits: {exc}")
            return 2
    result = compute_limits(inputs, cl=args.cl, model=args.model)
    if args.brazil:
        from dalek_assets.census.brazil import brazil_png

        Path(args.brazil).write_bytes(brazil_png(result))
    if args.json:
        out = result.to_dict()
        out["hepstats_upperlimit"] = result.hepstats_upperlimit
        if args.brazil:
            out["brazil"] = str(args.brazil)
        print(json.dumps(_nan_to_none(out), indent=2, default=jsonable, allow_nan=False))
        return 0
    paper = args.paper
    names = ["name", "value", "uncertainty", *(["paper"] if paper else []), "note"]
    rows = []
    for name, value, unc, note in result.quantities():
        row = [name, _fmt(value), _fmt(unc)]
        if paper:
            # the paper's limit is at 95 % CL: no comparison at another --cl
            same_cl = not name.startswith("observed limit") or math.isclose(result.cl, 0.95)
            row.append(_fmt(PAPER_PRINTED.get(name)) if same_cl else "")
        rows.append([*row, note])
    print(f"dalek limits ({inputs.source} inputs, {result.model} model, "
          f"{result.cl:.0%} CL, asymptotic)")
    print(format_table(names, rows, max_width=80))
    if args.brazil:
        print(f"fig:brazil -> {args.brazil}")
    return 0


def _nan_to_none(obj):
    """JSON has no NaN: a band without a limit is null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _nan_to_none(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_nan_to_none(v) for v in obj]
    return obj
