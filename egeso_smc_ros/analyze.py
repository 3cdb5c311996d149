"""Analyse closed-loop bags: the paper's indices per bag, a comparison table, figures.

Usage::

    python -m egeso_smc_ros.analyze BAG [BAG ...] [--scenario S] [--baseline KEY]
        [--json FILE] [--csv FILE] [--markdown FILE] [--plots DIR]

Reads bags of the recorder and of a real ``ros2 bag record`` of the same topics, on header
stamps (sim time in lockstep), never receive times. Per bag: IAE, ISE, ITAE, ITSE, control ITAE,
overshoot, settling time, peak |alpha|, peak |u| and, where the true state was recorded, the RMS
estimation error of each estimated state and of d. Several bags (one per controller): a table
in the paper's layout with ratios to a baseline. Exit status: 0 all analysed, 1 some bags or the
table could not be done (the rest is printed), 2 nothing could be computed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .core.errors import ConfigurationError
from .runs.analysis import (
    AnalysisError,
    BagRun,
    analyze_bag,
    comparison,
    describe,
    run_report,
    table_csv,
    table_text,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="analyze", description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", type=Path, help="bag folders (or .mcap/.db3 files)")
    parser.add_argument("--scenario", help="scenario of the bags (default: what the bag recorded)")
    parser.add_argument(
        "--baseline", help="controller key (or bag name) of the ratio column (default: first)"
    )
    parser.add_argument("--json", type=Path, help="write indices per bag and the table")
    parser.add_argument("--csv", type=Path, help="write the comparison table as CSV")
    parser.add_argument("--markdown", type=Path, help="write the comparison table as Markdown")
    parser.add_argument("--plots", type=Path, help="write the figures (PNG) into this folder")
    args = parser.parse_args(argv)
    runs: list[BagRun] = []
    failed = 0
    for path in args.bags:
        try:
            run = analyze_bag(path, args.scenario)
        except ConfigurationError as exc:  # BagError, AnalysisError, a bad scenario
            print(f"analyze: {exc}", file=sys.stderr)
            failed += 1
            continue
        runs.append(run)
        print(describe(run))
    if not runs:
        return 2
    report: dict[str, Any] = {"bags": {str(r.path): run_report(r) for r in runs}}
    if len(runs) > 1:
        try:
            rows, base = comparison(runs, args.baseline)
        except AnalysisError as exc:
            print(f"analyze: {exc}", file=sys.stderr)
            failed += 1
        else:
            print()
            print(table_text(rows, base))
            report["table"] = {"baseline": base, "rows": rows}
            if args.markdown:
                _write(args.markdown, table_text(rows, base, markdown=True) + "\n")
            if args.csv:
                _write(args.csv, table_csv(rows))
    elif args.csv or args.markdown:
        rows, base = comparison(runs)
        if args.csv:
            _write(args.csv, table_csv(rows))
        if args.markdown:
            _write(args.markdown, table_text(rows, base, markdown=True) + "\n")
    if args.plots:
        from .figures.bag_figures import write_figures

        for path in write_figures(runs, args.plots):
            print(f"figure: {path}")
    if args.json:
        _write(args.json, json.dumps(report, indent=2, default=float))
    return 1 if failed else 0


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


if __name__ == "__main__":
    sys.exit(main())
