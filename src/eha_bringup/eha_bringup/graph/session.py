"""A short-lived, hidden CLI node on the live graph (eha topic / eha node), honouring ROS_DOMAIN_ID.

rclpy.init() reads ROS_DOMAIN_ID (and ROS_AUTOMATIC_DISCOVERY_RANGE) from the environment. The node's
name starts with '_' (hidden, like ros2cli's daemon-less nodes) and it has no /rosout publisher or
parameter services, so it does not clutter the graph it inspects.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from typing import Any

from eha_bringup.errors import CommandError


@dataclass
class GraphSession:
    node: Any
    executor: Any

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, max(deadline - time.monotonic(), 0.0)))

    def discover(self, max_s: float, settle_s: float = 0.5) -> None:
        """Spin until the graph (other nodes, topics) stopped changing for `settle_s`, at most `max_s`.

        Discovery of a new participant takes 0.2-2 s here; a fixed short spin misses nodes.
        """
        start = time.monotonic()
        last: tuple[Any, ...] = ()
        changed = start
        while (now := time.monotonic()) - start < max_s:
            snapshot = (
                tuple(sorted(self.node.get_node_names_and_namespaces())),
                tuple(sorted((t, tuple(ty)) for t, ty in self.node.get_topic_names_and_types())),
            )
            if snapshot != last:
                last, changed = snapshot, now
            elif len(snapshot[0]) > 1 and now - changed >= settle_s:
                return  # something besides ourselves was found and the picture is stable
            self.executor.spin_once(timeout_sec=0.05)

    def spin_until(self, condition: Callable[[], bool], timeout: float | None) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not condition():
            if deadline is not None and time.monotonic() >= deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def wait_for_publishers(self, topic: str, timeout: float | None) -> list[Any]:
        """Publisher endpoint infos of `topic` (other than ours), waiting up to `timeout` s (None: forever)."""
        found: list[Any] = []
        warned = False
        start = time.monotonic()

        def have() -> bool:
            nonlocal warned
            found[:] = [i for i in self.node.get_publishers_info_by_topic(topic) if i.node_name != self.node.get_name()]
            if not found and not warned and time.monotonic() - start > 1.0:
                warned = True
                print(f"waiting for a publisher on {topic} ...", file=sys.stderr, flush=True)
            return bool(found)

        if not self.spin_until(have, timeout):
            raise CommandError(f"no publisher on topic '{topic}' within {timeout:g} s")
        return found


@contextmanager
def graph_session(role: str) -> Iterator[GraphSession]:
    """rclpy context + hidden node `_eha_<role>_<pid>` + EventsExecutor; shut down on exit."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.experimental import EventsExecutor

    rclpy.init()
    node = None
    try:
        node = rclpy.create_node(f"_eha_{role}_{os.getpid()}", enable_rosout=False, start_parameter_services=False)
        executor = EventsExecutor()
        executor.add_node(node)
        with suppress(ExternalShutdownException):  # Ctrl-C: rclpy shut the context down
            yield GraphSession(node, executor)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
