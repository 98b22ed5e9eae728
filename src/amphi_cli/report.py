"""``amphi report BAG``: a recorded run's metrics table (the same as ``simulate``/``run``) and its PNG plots.

The run is rebuilt from the bag alone by ``amphi_cli.bagrun.load_run``; metrics come from
``amphi_formation.assembly.summarize_run``, the table from ``amphi_formation.metrics.format_table``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from amphi_cli.outputs import output_dir, output_file


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser("report", help="metrics table and PNG plots of a recorded run (a bag)",
                              description="Rebuild a run from its bag (scenario from the custom data), print the "
                                          "metrics table of simulate/run and write the PNG plots.")
    p.add_argument("bag", help="bag directory (amphi run --record / amphi record)")
    p.add_argument("--out", metavar="DIR", help="directory for the PNG plots (default: BAG/report)")
    p.add_argument("--json", metavar="FILE", help="also write the summary as JSON")
    p.add_argument("--no-plots", action="store_true", help="only the table")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from amphi_cli.bag import bag_dir
    from amphi_cli.bagrun import load_run  # imported here: `amphi report --help` loads no numpy or yaml
    from amphi_formation.metrics import format_table

    bag = bag_dir(args.bag)  # first: a run directory is no bag, and no repair makes it one
    output_file(args.json, "--json")
    out = None if args.no_plots else output_dir(args.out, "--out")
    result = load_run(bag)
    for note in result.notes:
        print(f"amphi: note: {note}", file=sys.stderr)
    summary = result.summary
    print(format_table(summary))
    if args.json:
        Path(args.json).write_text(summary.to_json())
    if not args.no_plots:
        from amphi_cli.plots import write_all  # matplotlib only when plotting

        for path in write_all(result, out or bag / "report"):
            print(f"wrote {path}", file=sys.stderr)
    return 0
