"""Helpers for tests that run nodes in-process: a private rclpy Context on a random domain, and NodeRig,
the node under test with a fake peer node on one executor.

Used by the node tests of every package (not by the nodes themselves).
"""

from __future__ import annotations

import os
import random
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from typing import Generic, TypeVar

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.context import Context
from rclpy.executors import Executor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher

from eha_common import topics


def random_domain_id() -> int:
    """A domain id in 1..101 (<= 101 keeps FastDDS ports valid), chosen per test run."""
    return random.SystemRandom().randint(1, 101)


@contextmanager
def private_context(domain_id: int | None = None) -> Iterator[Context]:
    """An initialised rclpy Context on its own domain, localhost discovery only; shut down on exit."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    ctx = Context()
    rclpy.init(context=ctx, domain_id=random_domain_id() if domain_id is None else domain_id)
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)


def make_executor(ctx: Context) -> Executor:
    """The executor the nodes use in production (EventsExecutor), bound to `ctx`."""
    return EventsExecutor(context=ctx)


def spin_until(executor: Executor, condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
    """Spin with short timeouts until `condition()` holds or `timeout_s` of wall time passed."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        executor.spin_once(timeout_sec=0.01)
    return condition()


NodeT = TypeVar("NodeT", bound=Node)


class NodeRig(Generic[NodeT]):
    """The node under test and a fake peer node on one executor (the production one), with every
    DiagnosticArray published on /diagnostics recorded.

    A test's rig subclasses this: it builds its node, calls `super().__init__(ctx, node, "<peer name>")`,
    creates the fake inputs and recorders on `self.peer`, and ends with `self.wait_connected(...)`.
    """

    def __init__(self, ctx: Context, node: NodeT, peer_name: str) -> None:
        self.node = node
        self.peer = rclpy.create_node(peer_name, context=ctx)
        guard = getattr(node, "input_guard", None)
        if guard is not None:  # the fake peer is the expected publisher of every ring input (source pinning)
            guard.trust(peer_name)
        self.exe = make_executor(ctx)
        self.exe.add_node(node)
        self.exe.add_node(self.peer)
        self.diagnostics: list[DiagnosticArray] = []
        self.peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self.diagnostics.append, topics.RELIABLE_QOS)

    @property
    def diag(self) -> list[DiagnosticStatus]:
        """The first status of every array received, oldest first (a node under test reports one status)."""
        return [a.status[0] for a in self.diagnostics]

    def wait_connected(self, publishers: Iterable[Publisher], node_topic: str, timeout_s: float = 10.0) -> None:
        """Spin until each of the peer's `publishers` has a subscriber and the node's publisher on `node_topic`
        has one (the peer's), so that nothing the test sends or waits for is lost to discovery.

        Raises TimeoutError naming what is not connected after `timeout_s` (for each of the two waits).
        """
        pubs = tuple(publishers)
        if not self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs), timeout_s):
            lonely = [p.topic_name for p in pubs if p.get_subscription_count() == 0]
            raise TimeoutError(f"no subscriber for the test's publishers on {lonely} within {timeout_s} s")
        if not self.spin_until(lambda: self.node.count_subscribers(node_topic) > 0, timeout_s):
            raise TimeoutError(f"the node sees no subscriber on {node_topic} within {timeout_s} s")

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        """`spin_until` on this rig's executor."""
        return spin_until(self.exe, condition, timeout_s)

    def diag_says(self, level: bytes, text: str, timeout_s: float = 5.0) -> bool:
        """Spin until a status received from now on has `level` and `text` in its message."""
        start = len(self.diagnostics)
        return self.spin_until(
            lambda: any(d.level == level and text in d.message for d in self.diag[start:]), timeout_s
        )

    def close(self) -> None:
        """Shut the executor down and destroy both nodes (the Context stays the caller's)."""
        self.exe.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()
