"""Trivial stand-ins for the four nodes, for the ceilings of `eha bench graph`.

Two sets, run as processes (`python -m eha_bringup.bench.null_nodes NODE`) or all in one process
(`... composed` / `... ring_composed`), like the real graph:

- null nodes (plant_sim, observer, ftc_switch, controller): the same topics, types, QoS and stamp
  matching as the real graph, no math: the ring's cycles per second when the nodes only pass the full
  message set on (13 messages, 27 deliveries a cycle with every reader);
- the minimal ring (ring_plant, ring_observer, ring_switch, ring_controller): ONE reused JointState per
  hop (position -> estimate -> feedback -> command), nothing else: the middleware's own ceiling. In
  lockstep the plant answers each command with the next sample; in realtime (`--realtime`) ring_plant
  publishes on a 1 kHz loop paced to absolute deadlines (eha_common.paced_loop, like the real plant) and
  counts a missed deadline when the command answering the previous sample is not in at the next tick
  (reported on /diagnostics as plant_sim's `missed_deadlines` / `step_index`, the real plant's keys).
"""

from __future__ import annotations

import sys
import time
from collections import defaultdict

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from eha_common import topics
from eha_common.ros_main import Spinner

_NS = 1_000_000_000
DT_NS = 1_000_000


def _ns(stamp) -> int:  # type: ignore[no-untyped-def]
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def _joint(stamp_ns: int, names: list[str], values: list[float]) -> JointState:
    m = JointState()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, _NS)
    m.name = names
    m.position = values
    return m


class NullPlant(Node):
    """Publishes sample k (position, 3 pressures, truth, clock) when the command stamped t_{k-1} arrives."""

    def __init__(self) -> None:
        super().__init__("plant_sim")
        self.k = 0
        self.started = False
        self.pos = self.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        self.pres = [self.create_publisher(FluidPressure, t, topics.SENSOR_QOS) for t in topics.PRESSURES]
        self.truth = self.create_publisher(JointState, topics.TRUTH, topics.RELIABLE_QOS)
        self.clock = self.create_publisher(Clock, topics.CLOCK, topics.CLOCK_QOS)
        self.create_subscription(JointState, topics.COMMAND, self._on_command, topics.RELIABLE_QOS)
        self.create_service(Trigger, "~/start", self._on_start)
        self.diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.RELIABLE_QOS)
        self.create_timer(0.1, self._on_diag)  # step_index, as the real plant reports it (the bench's rate)

    def _on_start(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if not self.started:
            self.started = True
            self._publish()
        resp.success = True
        return resp

    def _on_diag(self) -> None:
        st = DiagnosticStatus(name="plant_sim: null nodes", values=[KeyValue(key="step_index", value=str(self.k))])
        self.diag.publish(DiagnosticArray(status=[st]))

    def _publish(self) -> None:
        ns = self.k * DT_NS
        self.clock.publish(Clock(clock=_joint(ns, [], []).header.stamp))
        self.pos.publish(_joint(ns, [topics.PISTON], [0.25]))
        for p in self.pres:
            m = FluidPressure()
            m.header.stamp = _joint(ns, [], []).header.stamp
            m.fluid_pressure = 1e5
            p.publish(m)
        self.truth.publish(_joint(ns, list(topics.TRUTH_NAMES), [0.0] * len(topics.TRUTH_NAMES)))

    def _on_command(self, msg: JointState) -> None:
        if self.started and _ns(msg.header.stamp) == self.k * DT_NS:
            self.k += 1
            self._publish()


class NullObserver(Node):
    """Outputs for sample k once its four sensor messages and the command of k-1 are in."""

    def __init__(self) -> None:
        super().__init__("observer")
        self.parts: defaultdict[int, int] = defaultdict(int)
        self.commands: set[int] = set()
        self.est = self.create_publisher(JointState, topics.ESTIMATE, topics.RELIABLE_QOS)
        self.pres = self.create_publisher(JointState, topics.ESTIMATE_PRESSURES, topics.RELIABLE_QOS)
        self.fault = self.create_publisher(JointState, topics.FAULT_ESTIMATE, topics.RELIABLE_QOS)
        self.flag = self.create_publisher(Bool, topics.FAULT_FLAG, topics.LATCHED_QOS)
        qos = topics.SENSOR_QOS
        self.create_subscription(JointState, topics.POSITION, lambda m: self._part(_ns(m.header.stamp)), qos)
        for t in topics.PRESSURES:
            self.create_subscription(FluidPressure, t, lambda m: self._part(_ns(m.header.stamp)), qos)
        self.create_subscription(JointState, topics.COMMAND, self._on_command, topics.RELIABLE_QOS)

    def _on_command(self, msg: JointState) -> None:
        ns = _ns(msg.header.stamp)
        self.commands.add(ns)
        self._try(ns + DT_NS)

    def _part(self, ns: int) -> None:
        self.parts[ns] += 1
        self._try(ns)

    def _try(self, ns: int) -> None:
        if self.parts.get(ns, 0) >= 4 and (ns == 0 or ns - DT_NS in self.commands):
            del self.parts[ns]
            self.commands.discard(ns - DT_NS)
            self.est.publish(_joint(ns, [topics.PISTON], [0.25]))
            self.pres.publish(_joint(ns, ["p1", "p_head", "p_rod"], [1e5, 1e5, 0.0]))
            self.fault.publish(_joint(ns, ["sensor_fault", "fault_flag", "nis"], [0.0, 0.0, 4.0]))
            self.flag.publish(Bool(data=False))


class NullSwitch(Node):
    """Feedback for sample k once position, estimate and fault message of k are in."""

    def __init__(self) -> None:
        super().__init__("ftc_switch")
        self.parts: defaultdict[int, int] = defaultdict(int)
        self.fb = self.create_publisher(JointState, topics.FEEDBACK, topics.RELIABLE_QOS)
        self.create_subscription(JointState, topics.POSITION, self._on, topics.SENSOR_QOS)
        self.create_subscription(JointState, topics.ESTIMATE, self._on, topics.RELIABLE_QOS)
        self.create_subscription(JointState, topics.FAULT_ESTIMATE, self._on, topics.RELIABLE_QOS)

    def _on(self, msg: JointState) -> None:
        ns = _ns(msg.header.stamp)
        self.parts[ns] += 1
        if self.parts[ns] == 3:
            del self.parts[ns]
            self.fb.publish(_joint(ns, [topics.PISTON], [0.25]))


class NullController(Node):
    """Command (and signals) stamped like each feedback sample."""

    def __init__(self) -> None:
        super().__init__("controller")
        self.cmd = self.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        self.sig = self.create_publisher(JointState, topics.CONTROLLER_SIGNALS, topics.RELIABLE_QOS)
        self.create_subscription(JointState, topics.FEEDBACK, self._on, topics.RELIABLE_QOS)

    def _on(self, msg: JointState) -> None:
        ns = _ns(msg.header.stamp)
        c = _joint(ns, [topics.PUMP_MOTOR], [])
        c.effort = [0.0]
        self.cmd.publish(c)
        self.sig.publish(_joint(ns, ["reference", "error", "command"], [0.25, 0.0, 0.0]))


def _reused(names: list[str]) -> JointState:
    m = JointState()
    m.name = names
    m.position = [0.25]
    return m


def _set_stamp(m: JointState, ns: int) -> None:
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, _NS)


class RingPlant(Node):
    """Minimal ring, hop 0: sample k on POSITION (lockstep: on the command of k-1; realtime: every 1 ms)."""

    def __init__(self, realtime: bool = False) -> None:
        super().__init__("plant_sim")
        self.k = 0
        self.started = False
        self.finished = False
        self.realtime = realtime
        self.t0_ns = 0
        self.answered = -1  # newest sample answered by a command
        self.missed = 0
        self.msg = _reused([topics.PISTON])
        self.pos = self.create_publisher(JointState, topics.POSITION, topics.RELIABLE_QOS)
        self.diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.RELIABLE_QOS)
        self.create_subscription(JointState, topics.COMMAND, self._on_command, topics.RELIABLE_QOS)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_timer(0.1, self._on_diag)
        self._last_step = time.monotonic()
        if not realtime:  # lockstep: re-offer a sample lost before its reader matched (as the real plant does)
            self.create_timer(0.05, self._republish)

    def _on_start(self, _req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if not self.started:
            self.started = True
            self.t0_ns = time.time_ns() if self.realtime else 0
            self._publish()
        resp.success = True
        return resp

    def _publish(self) -> None:
        _set_stamp(self.msg, self.t0_ns + self.k * DT_NS)
        self.pos.publish(self.msg)

    def _republish(self) -> None:
        if self.started and time.monotonic() - self._last_step > 0.05:
            self._last_step = time.monotonic()
            self._publish()

    def tick(self) -> None:
        """Realtime: the next sample; a miss when the previous one was not answered in time."""
        if self.answered < self.k:
            self.missed += 1
        self.k += 1
        self._publish()

    def _on_command(self, msg: JointState) -> None:
        k = (_ns(msg.header.stamp) - self.t0_ns) // DT_NS
        if self.realtime:
            self.answered = max(self.answered, k)
        elif self.started and k == self.k:
            self.k += 1
            self._last_step = time.monotonic()
            self._publish()

    def _on_diag(self) -> None:
        st = DiagnosticStatus(name="plant_sim: minimal ring")
        st.values = [
            KeyValue(key="step_index", value=str(self.k)),
            KeyValue(key="missed_deadlines", value=str(self.missed)),
        ]
        self.diag.publish(DiagnosticArray(status=[st]))


class _RingHop(Node):
    """Minimal ring, hops 1-3: pass the stamp on in one reused JointState."""

    def __init__(self, name: str, inp: str, out: str) -> None:
        super().__init__(name)
        self.msg = _reused([topics.PISTON])
        self.pub = self.create_publisher(JointState, out, topics.RELIABLE_QOS)
        self.create_subscription(JointState, inp, self._on, topics.RELIABLE_QOS)

    def _on(self, msg: JointState) -> None:
        self.msg.header.stamp = msg.header.stamp
        self.pub.publish(self.msg)


class RingObserver(_RingHop):
    def __init__(self) -> None:
        super().__init__("observer", topics.POSITION, topics.ESTIMATE)


class RingSwitch(_RingHop):
    def __init__(self) -> None:
        super().__init__("ftc_switch", topics.ESTIMATE, topics.FEEDBACK)


class RingController(_RingHop):
    def __init__(self) -> None:
        super().__init__("controller", topics.FEEDBACK, topics.COMMAND)


RING_NODES: dict[str, type[Node]] = {
    "ring_plant": RingPlant,
    "ring_observer": RingObserver,
    "ring_switch": RingSwitch,
    "ring_controller": RingController,
}


NODES: dict[str, type[Node]] = {
    "plant_sim": NullPlant,
    "observer": NullObserver,
    "ftc_switch": NullSwitch,
    "controller": NullController,
}


def _classes(which: str) -> list[type[Node]] | None:
    if which == "composed":
        return list(NODES.values())
    if which == "ring_composed":
        return list(RING_NODES.values())
    for table in (NODES, RING_NODES):
        if which in table:
            return [table[which]]
    return None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv if argv is None else argv)
    realtime = "--realtime" in argv
    argv = [a for a in argv if a != "--realtime"]
    which = argv[1] if len(argv) > 1 else ""
    classes = _classes(which)
    if classes is None:
        names = "|".join([*NODES, "composed", *RING_NODES, "ring_composed"])
        print(f"usage: python -m eha_bringup.bench.null_nodes {{{names}}} [--realtime]", file=sys.stderr)
        return 2
    rclpy.init(args=argv)
    nodes: list[Node] = []
    try:
        ex = EventsExecutor()
        for cls in reversed(classes):  # consumers first
            nodes.append(cls(realtime=realtime) if cls is RingPlant else cls())  # type: ignore[call-arg]
            ex.add_node(nodes[-1])
        plant = nodes[-1]
        if realtime and isinstance(plant, RingPlant):
            from eha_common.paced_loop import PacedLoop

            while rclpy.ok() and not plant.started:
                ex.spin_once(timeout_sec=0.01)
            PacedLoop(ex, plant, plant.tick, DT_NS).run(plant.t0_ns, 1, lambda: not rclpy.ok())
        spinner = Spinner(ex)  # as the real nodes spin (eha_common.ros_main)
        while rclpy.ok():
            spinner.spin_for()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
