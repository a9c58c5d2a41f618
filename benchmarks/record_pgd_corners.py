"""Lateral PGD of the bundled records against the Ormsby low-cut corners (docs/records.md).

    .venv/bin/python benchmarks/record_pgd_corners.py          # ~2 s
    .venv/bin/python benchmarks/record_pgd_corners.py --pga 80

For each bundled record (elcentro, northridge, tcu068, tap012) and each low-cut pair
(f1, f2) = (0.02, 0.05), (0.05, 0.1) [default], (0.1, 0.2), (0.2, 0.5) Hz, with f3, f4 = 25,
30 Hz and the other processing settings at their defaults (baseline order 1, pad 60 s,
dt 0.005 s): the lateral peak ground displacement [mm] of the motion scaled to the requested
lateral PGA.  Not a timing script: it regenerates the PGD table of docs/records.md, which
tests/engine/test_motion.py checks against the engine.

Prints the Markdown table, then one JSON line with every figure.
"""

from __future__ import annotations

import argparse
import json

from vrbi_ros.engine.motion import AXIS, process_record
from vrbi_ros.engine.records import load_record, processing_config

RECORDS = ("elcentro", "northridge", "tcu068", "tap012")
LOW_CUTS = ((0.02, 0.05), (0.05, 0.1), (0.1, 0.2), (0.2, 0.5))  # (f1, f2) [Hz]
HIGH_CUT = (25.0, 30.0)  # (f3, f4) [Hz]
GAL = 0.01  # [m/s^2]


def pgd_table(pga_gal: float = 80.0) -> dict[str, list[float]]:
    """{record: [lateral PGD [mm] for each (f1, f2) of LOW_CUTS]} at lateral PGA ``pga_gal`` [gal]."""
    table = {}
    for name in RECORDS:
        record = load_record(name)
        table[name] = [1000.0 * process_record(record, pga=pga_gal * GAL, config=processing_config(
            name, corners=(*low, *HIGH_CUT))).pgd[AXIS["lateral"]] for low in LOW_CUTS]
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pga", type=float, default=80.0, help="lateral PGA [gal] (default 80)")
    args = parser.parse_args()
    table = pgd_table(args.pga)
    labels = [f"{f1:g} / {f2:g}" + (" (default)" if (f1, f2) == (0.05, 0.1) else "") for f1, f2 in LOW_CUTS]
    print(f"| record | {' | '.join(labels)} |")
    print("|---|" + "---:|" * len(LOW_CUTS))
    for name, row in table.items():
        print(f"| `{name}` | {' | '.join(f'{v:.1f}' for v in row)} |")
    print(json.dumps({"pga_gal": args.pga, "f3_f4_hz": HIGH_CUT, "f1_f2_hz": LOW_CUTS, "lateral_pgd_mm": table}))


if __name__ == "__main__":
    main()
