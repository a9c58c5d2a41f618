"""One set of network options for every ROS command (launch, replay, monitor).

    --domain-id N          ROS_DOMAIN_ID (0-101 on Linux; default: the environment's, else 0)
    --network local        ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: this machine only (default)
    --network subnet       ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: discover peers on the local subnet
    --peer ADDRESS         ROS_STATIC_PEERS (repeatable): also reach these hosts by unicast,
                           which works with --network local (TOOLCHAIN: LOCALHOST + static peers)

The options are applied to the environment before rclpy starts, and the node processes a
command spawns inherit them.  Without options the environment's settings are kept, and
ROS_AUTOMATIC_DISCOVERY_RANGE defaults to LOCALHOST so that a run stays on this machine unless
told otherwise.
"""

from __future__ import annotations

import argparse
import ipaddress
import os

RANGES = {"local": "LOCALHOST", "subnet": "SUBNET"}
DEFAULT_RANGE = "LOCALHOST"
MAX_DOMAIN_ID = 232   # DDS limit; Linux port ranges allow 0-101 and 215-232


def add_network_options(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("network", "where the ROS graph is discovered (see README: watching from another machine)")
    g.add_argument("--domain-id", type=int, metavar="N", help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)")
    g.add_argument("--network", choices=tuple(RANGES), help="discovery range: local (this machine, default) or subnet")
    g.add_argument("--peer", action="append", default=[], metavar="ADDRESS",
                   help="static peer address (repeatable): ROS_STATIC_PEERS")


def apply_network_options(args: argparse.Namespace, environ: dict | None = None) -> dict:
    """Set ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_STATIC_PEERS from ``args``
    in ``environ`` (default ``os.environ``); returns the values in force.

    Raises ValueError naming the option for an out-of-range domain or a bad peer address.
    """
    env = os.environ if environ is None else environ
    if args.domain_id is not None:
        if not 0 <= args.domain_id <= MAX_DOMAIN_ID:
            raise ValueError(f"--domain-id must be in 0..{MAX_DOMAIN_ID}, got {args.domain_id}")
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    if args.network is not None:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = RANGES[args.network]
    else:
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", DEFAULT_RANGE)
    peers = []
    for peer in args.peer or []:
        host = peer.strip()
        try:
            ipaddress.ip_address(host)
        except ValueError:
            if not host or any(c.isspace() or c == ";" for c in host):
                raise ValueError(f"--peer {peer!r} is not an IP address or host name") from None
        peers.append(host)
    if peers:
        env["ROS_STATIC_PEERS"] = ";".join(peers)
    return {k: env.get(k) for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS")}
