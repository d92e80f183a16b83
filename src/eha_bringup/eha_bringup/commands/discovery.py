"""Waiting for graph discovery to settle before `eha topic list | info` and `eha node list` answer.

Without a ros2cli daemon, a fresh participant learns the graph from scratch: the other participants, then
their endpoints and node names, arrive over the first seconds (~3 s measured with four nodes here; longer
under load), in bursts with pauses between them. A tool that answered after 0.5 s without change printed two
nodes, then one, then all four. So the tools spin for `--spin-time` s first (default DEFAULT_SPIN_TIME) and
then until the picture (nodes, topics, each topic's publishers and subscriptions, with their node names) has
not changed for SETTLE_S and no endpoint is still unnamed (rmw's `_NODE_NAME_UNKNOWN_`), at most another
`--spin-time`. `--spin-time 0` answers at once from what the first spin saw.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Hashable
from typing import Any

DEFAULT_SPIN_TIME = 3.0  # s: at least this long (discovery of four nodes takes ~3 s here)
SETTLE_S = 1.0  # s without change after the spin time
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


def graph_picture(node: Any, topic: str | None = None) -> tuple[Hashable, bool]:
    """(a comparable picture of the graph as `node` sees it, whether an endpoint is still unnamed).

    `topic`: the picture covers that topic's endpoints only (plus the node names); else every topic's."""
    own = node.get_name()
    names = tuple(sorted(node.get_node_names_and_namespaces()))
    types = tuple(sorted((t, tuple(ty)) for t, ty in node.get_topic_names_and_types()))
    wanted = [topic] if topic is not None else [t for t, _ in types]
    endpoints = []
    unnamed = False
    for t in wanted:
        for kind, infos in (
            ("pub", node.get_publishers_info_by_topic(t)),
            ("sub", node.get_subscriptions_info_by_topic(t)),
        ):
            who = sorted((i.node_namespace, i.node_name) for i in infos if i.node_name != own)
            unnamed = unnamed or any(n == UNKNOWN_NODE for _, n in who)
            endpoints.append((t, kind, tuple(who)))
    return (names, types, tuple(endpoints)), unnamed


def settle(
    spin_once: Callable[[float], None],
    picture: Callable[[], tuple[Hashable, bool]],
    spin_time: float,
    settle_s: float = SETTLE_S,
    found: Callable[[], bool] | None = None,
) -> float:
    """Spin `spin_time` s, then until `picture()` is unchanged for `settle_s` and complete, at most
    `spin_time` more (module docstring); returns the seconds spent. `found`: what the caller asked for is
    on the graph; while it is not, a settled picture does not end the wait early (a named topic that
    discovery has not reached yet on a loaded machine), only the 2 x spin_time ceiling does."""
    if not spin_time >= 0:  # NaN too
        raise ValueError(f"--spin-time must be >= 0 s, got {spin_time}")
    start = time.monotonic()
    last, unnamed = picture()
    changed = start
    while True:
        now = time.monotonic()
        elapsed = now - start
        if elapsed >= 2 * spin_time:
            break
        if elapsed >= spin_time and now - changed >= settle_s and not unnamed and (found is None or found()):
            break
        if spin_time == 0:
            break
        spin_once(0.05)
        snap, unnamed = picture()
        if snap != last:
            last, changed = snap, time.monotonic()
    return time.monotonic() - start
