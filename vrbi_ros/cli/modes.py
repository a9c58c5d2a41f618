"""``vrbi modes``: natural frequencies of the track-bridge system or of the bare girder."""

from __future__ import annotations

import argparse

from .common import print_json


def add_parser(sub) -> None:
    p = sub.add_parser("modes", help="natural frequencies of the track-bridge system (or the bare girder)",
                       description="Natural frequencies and mode kinds (vertical, lateral, torsion, axial, track).")
    p.add_argument("--bridge-only", action="store_true", help="the bare girder without tracks and ballast")
    p.add_argument("--count", type=int, default=10, metavar="N", help="number of modes (default 10)")
    p.add_argument("--config", metavar="YAML", help="track-bridge configuration (default config/track_bridge.yaml)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vrbi_ros.engine.track_bridge import TrackBridgeSystem, load_track_bridge_config
    from vrbi_ros.engine.track_bridge.modes import natural_modes, simply_supported_frequencies

    if args.count < 1:
        raise ValueError(f"--count must be >= 1, got {args.count}")
    cfg = load_track_bridge_config(args.config)
    system = TrackBridgeSystem(cfg, bridge_only=args.bridge_only)
    modes = natural_modes(system, args.count)
    summary = {
        "system": "bridge_only" if args.bridge_only else "track_bridge",
        "dofs": system.ndof,
        "frequencies_hz": [m.frequency_hz for m in modes],
        "modes": [{"frequency_hz": m.frequency_hz, "kind": m.kind} for m in modes],
    }
    if args.bridge_only:
        summary["closed_form_first_hz"] = simply_supported_frequencies(system)
    if args.json:
        print_json(summary)
        return 0
    title = "bare girder" if args.bridge_only else "track-bridge system"
    print(f"Natural modes of the {title} ({system.ndof} DOFs):")
    print(f"{'mode':>4}  {'f [Hz]':>10}  kind")
    for i, m in enumerate(modes, 1):
        print(f"{i:>4}  {m.frequency_hz:>10.4f}  {m.kind}")
    if args.bridge_only:
        cf = summary["closed_form_first_hz"]
        print("closed form (simply supported beam, first mode): "
              + ", ".join(f"{k} {v:.4f} Hz" for k, v in cf.items()))
    return 0
