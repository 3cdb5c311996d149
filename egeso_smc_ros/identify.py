"""Identify your arm's model from a recorded run, and write a scenario for it.

Usage::

    python -m egeso_smc_ros.identify BAG [--model slfm|state_space] [--free 'A[2,1]' ...]
        [--out my_arm.yaml] [--base SCENARIO] [--theta-only] [--holdout 0.3] [--validate BAG ...]
        [--json FILE]

Fits the model to what the bag recorded (the voltage applied, theta, and alpha where measured;
``core/identification.py``): ``slfm`` the four entries of eq. 42 (a32, a33, a42, b3),
``state_space`` the entries of A and Bu given with ``--free`` (0-based, as ``A[2,1]``), the others
kept from the base scenario's plant, which is also the starting point. Prints each estimate with
its standard error and the NRMSE fit on the held-out end of the run, and writes the base scenario
(default: the one the bag's run used) with the identified plant and the base's controllers,
then those controllers' margins on it (``python -m egeso_smc_ros.margins``). ``--validate``: the NRMSE
of other runs predicted from their voltage. A bag that cannot identify the model gets one line
saying what is missing, exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .core.errors import ConfigurationError
from .core.identification import (
    MAX_RELATIVE_SE,
    MODELS,
    free_entries_structure,
    identify,
    slfm_structure,
    validation_fit,
)
from .runs.identified import (
    identified_scenario,
    print_margins,
    read_record,
    report,
    summary,
    write_scenario,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", type=Path, help="the bag of an identification run (a folder or .mcap)")
    parser.add_argument("--model", choices=MODELS, default="slfm", help="model structure (default: slfm)")
    parser.add_argument(
        "--free", action="append", default=[], help="state_space: an entry to fit, e.g. 'A[2,1]' (repeat)"
    )
    parser.add_argument("--out", type=Path, help="write the identified scenario here (default: none)")
    parser.add_argument("--base", help="scenario whose plant starts the fit and whose controllers are kept")
    parser.add_argument("--theta-only", action="store_true", help="fit theta alone (ignore a recorded alpha)")
    parser.add_argument("--holdout", type=float, default=0.3, help="fraction held out at the end (0.3)")
    parser.add_argument("--max-nfev", type=int, default=200, help="evaluations allowed per pass (200)")
    parser.add_argument(
        "--max-relative-se",
        type=float,
        default=MAX_RELATIVE_SE,
        help=f"refuse an estimate whose standard error exceeds this fraction of it ({MAX_RELATIVE_SE})",
    )
    parser.add_argument(
        "--validate", type=Path, action="append", default=[], help="a bag of another run to predict (repeat)"
    )
    parser.add_argument("--json", type=Path, help="write estimates, standard errors and the fit here")
    args = parser.parse_args(argv)
    try:
        run = read_record(args.bag, args.base, use_alpha=not args.theta_only)
        plant = run.base.plant
        if args.model == "slfm":
            if args.free:
                raise ConfigurationError("--free: for --model state_space (slfm fits a32, a33, a42, b3)")
            structure = slfm_structure(plant)
        else:
            structure = free_entries_structure(plant, args.free)
        fit = identify(structure, run.record, args.holdout, args.max_nfev, args.max_relative_se)
        validation = {}
        for path in args.validate:
            other = read_record(path, run.base.source, use_alpha=not args.theta_only)
            validation[str(other.path)] = validation_fit(fit, other.record)
    except ConfigurationError as exc:  # BagError and IdentificationError are ConfigurationErrors
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    lines = report(run, fit)
    for path, fits in validation.items():
        lines.append(f"validation {path}: " + ", ".join(f"{n} {v:.2f} %" for n, v in fits.items()))
    print("\n".join(lines))
    if args.out is not None:
        data = identified_scenario(run.base, fit, args.out.stem, run.path)
        write_scenario(args.out, data, [f"identify {run.path}", *lines])
        print(f"wrote {args.out}: the identified plant with the controllers of {run.base.name}")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary(run, fit, validation), indent=2))
    if args.out is not None:
        print_margins(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
