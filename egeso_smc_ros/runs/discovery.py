"""DDS discovery kept on this computer unless the user opens it on purpose.

An arm's loop should not find, or be found by, every ROS node on the network: the entry points
that start nodes (the node executables, ``composed``, bringup, compare, the launch file) set
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` where the user set neither it nor the older
``ROS_LOCALHOST_ONLY``, and say so once. ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` (ROS's own
default) opens it to the network; ``ROS_STATIC_PEERS`` adds given hosts to either.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
HOW_TO_OPEN = f"export {RANGE}=SUBNET for the network, or ROS_STATIC_PEERS=host1;host2 for given hosts"


def keep_discovery_local(environ: MutableMapping[str, str] | None = None) -> str:
    """Set ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in ``environ`` (default ``os.environ``)
    unless the user chose a range; the one line saying which range is in force."""
    env = os.environ if environ is None else environ
    peers = env.get("ROS_STATIC_PEERS", "")
    with_peers = f", static peers {peers}" if peers else ""
    if env.get(RANGE):
        return f"discovery: {RANGE}={env[RANGE]} (as set){with_peers}"
    if env.get("ROS_LOCALHOST_ONLY"):
        return f"discovery: ROS_LOCALHOST_ONLY={env['ROS_LOCALHOST_ONLY']} (as set){with_peers}"
    env[RANGE] = "LOCALHOST"
    return f"discovery: this computer only ({RANGE}=LOCALHOST){with_peers}; {HOW_TO_OPEN}"
