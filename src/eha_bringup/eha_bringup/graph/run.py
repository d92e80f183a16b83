"""Run one scenario variant through the ROS 2 graph: four node processes (or one composed process), the
recorder in this process, a clean stop at the scenario's end, on Ctrl-C / SIGTERM, or when a node dies.

Lockstep: the plant owns sim time (`stop_time` = the scenario duration); the run is complete when the plant's
last sample (its truth message, from the plant's own writer) and the controller's command answering it have
been seen; samples of any other publisher on those topics are dropped and counted (eha_common.input_guard),
so a forged command stamp cannot end a run. Realtime: the run
lasts `duration` wall seconds after the plant's first sample. At every end (also after a node died or on
Ctrl-C) the runner stops the plant stepping (`/plant_sim/stop`) and waits until its recorder holds the
plant's last sample and the command answering it before the nodes exit: a recorder lagging behind on a
loaded machine would otherwise lose what the publishers had not yet delivered when their processes end.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import yaml

from eha_bringup.errors import CommandError
from eha_bringup.graph.identity import RunMembership, new_run_id, run_node_name
from eha_bringup.graph.launcher import GraphLauncher, NodeProcess
from eha_bringup.scenario.definition import NODES, Scenario, graph_params, write_params_file

_GRACE_S = 0.3  # wait after the last command for in-flight messages to reach the recorder
_CATCH_UP_S = 60.0  # ceiling on waiting for the recorder to take the run's last sample (10 s after Ctrl-C)
_QUIET_S = 0.5  # ... or until neither that sample nor its answer has come closer for this long (a dead node)
_START_TIMEOUT_S = 300.0  # node start-up ceiling (a cold numba cache compiles in every node process at once)
_STALL_TIMEOUT_S = 30.0  # lockstep: no progress of sim time for this long = the ring is stuck
_SETTLE_S = 0.3  # all endpoints discovered -> wait this long for matching before sample 0


@dataclass
class GraphRunResult:
    """Outcome of one graph run."""

    name: str
    bag: Path
    mode: str
    composed: bool
    sim_time_s: float
    wall_time_s: float
    messages: int
    exit_codes: dict[str, int]
    dead_node: str | None = None
    death_sim_time_s: float | None = None  # sim time (lockstep; realtime: run time) when the death was seen
    death_exit_code: int | None = None  # the dead node's exit code (negative: killed by that signal)
    interrupted: bool = False
    stalled: bool = False
    catch_up_s: float = 0.0  # wall s the recorder needed at the end to take the plant's last sample
    logs: dict[str, str] = field(default_factory=dict)
    # Samples from foreign publishers on ring topics seen during the run (dropped), by topic: the most any
    # one receiver (a node's input guard, this runner, its recorder) counted (docs/security.md).
    foreign_messages: dict[str, int] = field(default_factory=dict)
    run_id: str = ""
    # Writers of another run (the expected node name, a process that is not one of this run's) seen on ring
    # topics: topic -> descriptions. Any makes the run fail (graph/identity.py, docs/recording.md).
    foreign_run_writers: dict[str, list[str]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.dead_node is None and not self.interrupted and not self.stalled and not self.foreign_run_writers

    @property
    def cycles_per_s(self) -> float:
        return self.sim_time_s / 1e-3 / self.wall_time_s if self.wall_time_s > 0 else 0.0


def expected_topics() -> tuple[str, ...]:
    """Every topic of the graph a complete run records (the plant starts only when all are subscribed)."""
    from eha_common import topics

    return (
        topics.POSITION,
        *topics.PRESSURES,
        topics.TRUTH,
        topics.APPLIED_INPUT,
        topics.COMMAND,
        topics.ESTIMATE,
        topics.ESTIMATE_PRESSURES,
        topics.FAULT_ESTIMATE,
        topics.FAULT_FLAG,
        topics.ISOLATION,
        topics.ISOLATED_SENSORS,
        topics.FEEDBACK,
        topics.FEEDBACK_SOURCE,
        topics.CONTROLLER_SIGNALS,
        topics.DIAGNOSTICS,
    )


class _StopFlag:
    """Set by SIGINT / SIGTERM; the run loop polls it (rclpy's own handlers are disabled)."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.signal: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        self.signal = signum
        self.event.set()

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)


def dds_profile_path() -> Path:
    """The project's Fast DDS profile (config/dds/fastdds_eha.xml: larger shared-memory queues, 50 ms heartbeat)."""
    from eha_common.schema import config_dir

    return config_dir() / "dds" / "fastdds_eha.xml"


def apply_dds_profile() -> None:
    """Use the project's Fast DDS profile in this process and its children unless the user chose one.

    Fast DDS reads the file when a process creates its first participant, so call this before rclpy.init.
    """
    profile = dds_profile_path()
    if profile.is_file() and "FASTRTPS_DEFAULT_PROFILES_FILE" not in os.environ:
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)


AFTER_DEATH_S = 2.0  # s (wall) the surviving nodes keep running after a node died
MAX_DOMAIN_ID = 232  # the largest ROS_DOMAIN_ID ROS 2 allows


def graph_env(domain_id: int | None = None, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Environment of the graph's processes: localhost-only discovery unless the caller's environment sets
    ROS_AUTOMATIC_DISCOVERY_RANGE, and ROS_DOMAIN_ID = `domain_id` (default: the environment's, or 0).

    Raises CommandError for a domain id outside 0..232 (ROS 2 allows 0..232; with FastDDS on Linux 0..101
    keep the participant ports clear of the ephemeral port range, docs/security.md).
    """
    env = dict(os.environ if base is None else base)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    raw = env.get("ROS_DOMAIN_ID", "") or "0"
    try:
        domain = int(raw)
    except ValueError:
        raise CommandError(f"ROS_DOMAIN_ID = {raw!r} is not an integer (0..{MAX_DOMAIN_ID})") from None
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise CommandError(f"ROS domain id {domain} is outside 0..{MAX_DOMAIN_ID}")
    env["ROS_DOMAIN_ID"] = str(domain)
    return env


def run_graph(
    scenario: Scenario,
    variant: str,
    bag_dir: Path,
    *,
    mode: str = "lockstep",
    composed: bool = False,
    duration: float | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    progress: Callable[[float], None] | None = None,
    kill_at: Mapping[str, float] | None = None,
    domain_id: int | None = None,
    after_death: float = AFTER_DEATH_S,
    run_id: str | None = None,
) -> GraphRunResult:
    """Run `variant` of `scenario` through the graph and record it to `bag_dir` (must not exist).

    `kill_at` (node -> sim time s) SIGKILLs a node mid-run, for the fault-injection tests of the graph.
    When a node dies (killed or not) the others keep running for `after_death` wall seconds, so the bag
    shows how the rest of the graph reacts (switch fallback, controller and plant watchdogs), then the run
    stops; the result names the node, its exit code and the time of death (docs/safety.md).
    `domain_id` sets ROS_DOMAIN_ID for the nodes and the recorder (default: the environment's, or 0).
    Peers are discovered on localhost only unless ROS_AUTOMATIC_DISCOVERY_RANGE says otherwise.
    `run_id` (default: a new one) names the runner's node `eha_run_<run_id>` and is stored in the bag's
    `eha.run_id`. A writer of another run on a ring topic (graph/identity.py) fails the run; the recorder
    does not write its samples.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.logging import LoggingSeverity
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from eha_bringup.recording.recorder import BagRecorder
    from eha_common import topics
    from eha_common.input_guard import InputGuard

    if mode not in ("lockstep", "realtime"):
        raise CommandError(f"mode must be 'lockstep' or 'realtime', got {mode!r}")
    duration = scenario.duration if duration is None else float(duration)
    if not duration > 0:
        raise CommandError(f"duration must be positive, got {duration}")
    name = bag_dir.name
    params = graph_params(scenario, variant, mode, duration, overrides)
    stop_ns = round(duration * 1e9)
    apply_dds_profile()
    env = graph_env(domain_id)
    # The recorder's context in this process reads the discovery range from os.environ at rclpy.init.
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = env["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    domain = int(env["ROS_DOMAIN_ID"])
    run_id = run_id or new_run_id()
    membership = RunMembership(run_id)

    # The stop flag from the first moment: a Ctrl-C while the graph is being set up (a cold start under load
    # takes seconds) is the same clean stop as one mid-run, never a KeyboardInterrupt out of a half-made graph.
    with _StopFlag() as stop, tempfile.TemporaryDirectory(prefix=f"eha-{name}-") as tmp:
        params_file = write_params_file(params, Path(tmp) / "params.yaml")
        log_dir = bag_dir.parent / f".{name}.logs"
        custom = {
            "eha.scenario": scenario.name,
            "eha.variant": variant,
            "eha.mode": mode,
            "eha.composed": str(composed).lower(),
            "eha.duration": repr(duration),
            "eha.run_id": run_id,
            "eha.params": yaml.safe_dump({n: dict(v) for n, v in params.items()}, sort_keys=True),
        }
        if composed:
            # The recorder runs inside the composed process, on the ring's executor (eha_bringup.graph.composed).
            custom_file = Path(tmp) / "custom_data.json"
            custom_file.write_text(json.dumps(custom))
            launcher = _composed_launcher(params_file, log_dir, env, bag_dir, custom_file)
        else:
            # No use_sim_time: the nodes match samples by header stamp; /clock would only stamp their diagnostics
            # and costs every node a delivery (and a TimeSource callback) per cycle (docs/performance.md).
            launcher = GraphLauncher(params_file, log_dir, env)

        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
        executor = EventsExecutor(context=ctx)
        recorder: BagRecorder | None = None
        if not composed:
            # The MCAP writing in a child process: this process only takes the messages, so it keeps up.
            recorder = BagRecorder(
                bag_dir,
                context=ctx,
                use_sim_time=False,
                custom_data=custom,
                writer_process=True,
                sources=_guard_values(params),
                membership=membership,
            )
            recorder.node.get_logger().set_level(LoggingSeverity.WARN)
            executor.add_node(recorder.node)
        last_cmd_ns = [-1]
        last_truth_ns = [-1]
        first_sample_wall = [0.0]

        def on_command(msg: JointState) -> None:
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            last_cmd_ns[0] = max(last_cmd_ns[0], ns)

        def on_diagnostics(msg: DiagnosticArray) -> None:
            matched.on_diagnostics(msg)
            if composed:  # progress from the plant's step count (10 Hz): no 1 kHz topic leaves the process
                for st in msg.status:
                    if st.name.startswith("plant_sim"):  # not "paced loop: plant_sim"
                        kv = {v.key: v.value for v in st.values}
                        k = int(kv.get("step_index", "0") or 0)
                        if k > 0 and kv.get("started") == "true":
                            first_sample_wall[0] = first_sample_wall[0] or time.monotonic()
                            last_cmd_ns[0] = max(last_cmd_ns[0], round(float(kv.get("sim_time", "0")) * 1e9))

        def on_truth(msg: JointState) -> None:
            ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            last_truth_ns[0] = max(last_truth_ns[0], ns)

        watch = rclpy.create_node(run_node_name(run_id), context=ctx, start_parameter_services=False)
        other_runs = _OtherRunWriters(watch, membership, _guard_values(params))
        # Pinned like the nodes' inputs: only the controller's commands and the plant's own samples count.
        guard = InputGuard(
            watch, _guard_values(params), (topics.COMMAND, topics.TRUTH), dt=1e-3, lockstep=mode == "lockstep"
        )
        if not composed:
            # Composed: a reliable reader outside the process that falls behind would block the loop's publisher.
            guard.subscribe(JointState, topics.COMMAND, on_command, topics.RELIABLE_QOS)
            guard.subscribe(JointState, topics.TRUTH, on_truth, topics.RELIABLE_QOS)
        matched = _MatchedReports()
        watch.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diagnostics, topics.RELIABLE_QOS)
        executor.add_node(watch)
        start_client = watch.create_client(Trigger, "/plant_sim/start")
        stop_client = watch.create_client(Trigger, "/plant_sim/stop")

        result = GraphRunResult(name, bag_dir, mode, composed, 0.0, 0.0, 0, {}, run_id=run_id)
        t0 = time.monotonic()
        killed: set[str] = set()
        death_wall: float | None = None
        loop_end: float | None = None  # wall time the run itself ended (before the recorder's catch-up)
        if not stop.event.is_set():  # a stop before the nodes started: none is started
            launcher.start()
        for proc in launcher.processes.values():
            membership.add(proc.popen.pid if proc.popen is not None else None)
        try:
            if recorder is not None:
                _start_when_recording(
                    executor, recorder, start_client, launcher, stop.event, result, matched, other_runs
                )
                first_sample_wall[0] = time.monotonic()  # t = 0 of the run (realtime too: the start request)
            last_progress_ns, last_progress_wall, last_report = -1, time.monotonic(), 0.0
            while True:
                executor.spin_once(timeout_sec=0.02)
                now = time.monotonic()
                sim_ns = max(last_cmd_ns[0], 0)
                if stop.event.is_set():
                    result.interrupted = True
                    break
                if other_runs.seen:
                    break  # another run's writer on a ring topic: this run's data cannot be trusted; it fails
                dead = launcher.dead()
                if composed and dead == [("composed", 0)]:
                    break  # the composed process finished the run and closed its bag
                if dead and death_wall is None:
                    death_wall = now
                    result.dead_node, result.death_exit_code = dead[0]
                    run_s = sim_ns / 1e9 if mode == "lockstep" else now - (first_sample_wall[0] or now)
                    result.death_sim_time_s = run_s
                    how = "killed by kill_at" if result.dead_node in killed else "died"
                    print(
                        f"eha run: node '{result.dead_node}' {how} (exit code {result.death_exit_code}) at "
                        f"t = {run_s:.3f} s; the other nodes run on for {after_death:g} s, then the run stops",
                        file=sys.stderr,
                    )
                if death_wall is not None and now - death_wall >= after_death:
                    break
                # Run time of the kill: sim time in lockstep; wall time since the start request in realtime
                # (realtime stamps are wall-clock epochs, not run times).
                run_ns = sim_ns if mode == "lockstep" else (now - (first_sample_wall[0] or now)) * 1e9
                for node, at in (kill_at or {}).items():
                    if node not in killed and run_ns >= at * 1e9:
                        launcher.kill(node)
                        killed.add(node)
                if mode == "lockstep":
                    # The plant's own last sample and its answer (composed: ends when its process exits).
                    if min(last_truth_ns[0], last_cmd_ns[0]) >= stop_ns and not composed:
                        break
                    if sim_ns != last_progress_ns:
                        last_progress_ns, last_progress_wall = sim_ns, now
                    limit = _START_TIMEOUT_S if last_cmd_ns[0] < 0 else _STALL_TIMEOUT_S
                    if now - last_progress_wall > limit:
                        result.stalled = True
                        break
                else:
                    # composed: its plant stops at `duration` and the process exits after closing its bag
                    # (the `dead` check above); this is only its ceiling.
                    limit = duration + (_STALL_TIMEOUT_S if composed else 0.0)
                    if first_sample_wall[0] and now - first_sample_wall[0] >= limit:
                        result.stalled = composed
                        break
                    if not first_sample_wall[0] and now - t0 > _START_TIMEOUT_S:
                        result.stalled = True
                        break
                if progress is not None and now - last_report > 1.0:
                    last_report = now
                    progress(sim_ns / 1e9 if mode == "lockstep" else now - (first_sample_wall[0] or now))
            loop_end = time.monotonic()
            if recorder is not None:
                result.catch_up_s = _catch_up(
                    executor,
                    recorder,
                    stop_client,
                    launcher,
                    last_cmd_ns,
                    10.0 if result.interrupted else _CATCH_UP_S,
                )
            grace_end = time.monotonic() + _GRACE_S
            while time.monotonic() < grace_end:
                executor.spin_once(timeout_sec=0.02)
        finally:
            end = time.monotonic()
            result.wall_time_s = (end - first_sample_wall[0]) if first_sample_wall[0] else 0.0
            # Realtime: the run's own length (the plant's 1 kHz from the start request to the stop), not the
            # wait for a recorder that fell behind (`catch_up_s`; up to a minute for 4 processes here).
            run_end = end if loop_end is None else loop_end
            run_wall = (run_end - first_sample_wall[0]) if first_sample_wall[0] else 0.0
            result.sim_time_s = max(last_cmd_ns[0], 0) / 1e9 if mode == "lockstep" else run_wall
            result.exit_codes = launcher.stop()
            # Messages still queued after the nodes stopped belong to the run too.
            drain_end = time.monotonic() + 0.2
            while time.monotonic() < drain_end:
                executor.spin_once(timeout_sec=0.02)
            other_runs.sweep()
            result.foreign_run_writers = other_runs.report()
            result.foreign_messages = _merge_counts(guard.counters.foreign, *matched.foreign.values())
            if recorder is not None:
                result.foreign_messages = _merge_counts(result.foreign_messages, recorder.foreign)
            executor.remove_node(watch)
            if recorder is not None:
                executor.remove_node(recorder.node)
                result.messages = recorder.close().written
                recorder.destroy()
            else:
                result.messages = _bag_message_count(bag_dir)
                _composed_times(bag_dir, result)
            watch.destroy_node()
            executor.shutdown()
            rclpy.try_shutdown(context=ctx)
            result.logs = {n: p.log_tail() for n, p in launcher.processes.items()}
        if result.dead_node is not None and result.dead_node not in killed:
            rc = result.exit_codes.get(result.dead_node)
            print(
                f"eha run: node '{result.dead_node}' died (exit code {rc}); log tail:\n"
                f"{result.logs.get(result.dead_node, '')}",
                file=sys.stderr,
            )
    return result


# Subscriptions the ring needs before sample 0 (node -> topic), on top of the recorder's one per topic.
def _required_subscribers() -> dict[str, int]:
    from eha_common import topics

    return {
        topics.POSITION: 3,  # observer, ftc_switch, recorder
        **dict.fromkeys(topics.PRESSURES, 2),  # observer, recorder
        topics.COMMAND: 4,  # plant, observer, recorder, this runner
        topics.APPLIED_INPUT: 2,  # observer, recorder
        topics.ESTIMATE: 2,  # ftc_switch, recorder
        topics.FAULT_ESTIMATE: 2,  # ftc_switch, recorder
        topics.FEEDBACK: 2,  # controller, recorder
    }


class _OtherRunWriters:
    """Writers of another run on the ring topics: the expected node name (`sources.*`), but a GUID naming a
    process this run did not start (graph/identity.py). Polled on the runner's node, one ring topic per tick
    (a graph query each), and once more over every topic at the end (`sweep`)."""

    PERIOD_S = 0.05

    def __init__(self, node: Any, membership: RunMembership, values: Mapping[str, Any]) -> None:
        from eha_common.sources import RING_SOURCES, expected_sources

        self._node = node
        self._membership = membership
        self._expected = expected_sources(values, RING_SOURCES)
        self._topics = tuple(self._expected)
        self._next = 0
        self.seen: dict[str, dict[str, str]] = {}  # topic -> GID hex -> description
        self._timer = node.create_timer(self.PERIOD_S, self._tick)

    def _tick(self) -> None:
        self._check(self._topics[self._next % len(self._topics)])
        self._next += 1

    def sweep(self) -> None:
        for topic in self._topics:
            self._check(topic)

    def _check(self, topic: str) -> None:
        from eha_bringup.graph.identity import gid_bytes, writer_pid16

        expected = self._expected[topic]
        for info in self._node.get_publishers_info_by_topic(topic):
            fqn = (
                (info.node_namespace.rstrip("/") + "/" + info.node_name)
                if info.node_namespace != "/"
                else ("/" + info.node_name)
            )
            if fqn != expected or self._membership.owns(info.endpoint_gid) is not False:
                continue
            gid = gid_bytes(info.endpoint_gid).hex()
            if gid in self.seen.get(topic, {}):
                continue
            pid16 = writer_pid16(info.endpoint_gid)
            what = f"{fqn} (writer #{gid}, process id ending 0x{pid16:04x}: not one of this run's processes)"
            self.seen.setdefault(topic, {})[gid] = what
            print(
                f"eha run: another run's writer publishes {topic}: {what}; this run fails and its recorder does "
                "not write that writer's samples. Another eha graph is live on this domain: stop it, or give each "
                "graph a domain of its own (--domain-id N)",
                file=sys.stderr,
                flush=True,
            )

    def report(self) -> dict[str, list[str]]:
        return {t: sorted(w.values()) for t, w in sorted(self.seen.items())}


class _MatchedReports:
    """The latest `matched_subscriptions` of each node, from its /diagnostics (eha_common.matched)."""

    def __init__(self) -> None:
        self.by_node: dict[str, dict[str, int]] = {}
        self.foreign: dict[str, dict[str, int]] = {}  # status name -> its input guard's foreign_messages

    def on_diagnostics(self, msg: Any) -> None:
        from eha_common.input_guard import parse_counts
        from eha_common.matched import KEY, parse_matched

        for status in msg.status:
            if status.name.startswith("input guard: "):
                for kv in status.values:
                    if kv.key == "foreign_messages":
                        self.foreign[status.name] = parse_counts(kv.value)
                continue
            node = status.name.split(":", 1)[0].strip()
            for kv in status.values:
                if kv.key != KEY:
                    continue
                try:
                    self.by_node[node] = parse_matched(kv.value)
                except ValueError:  # not an eha node's report (same key, other format): it proves nothing
                    self.by_node.pop(node, None)

    def short(self, nodes: tuple[str, ...], want: set[str], needed: Mapping[str, int]) -> dict[str, str]:
        """What is not yet matched from the writers' side: node -> reason ({} = all matched)."""
        out: dict[str, str] = {}
        published: set[str] = set()
        for node in nodes:
            report = self.by_node.get(node)
            if report is None:
                out[node] = "no diagnostics yet"
                continue
            published |= set(report)
            low = {t: n for t, n in report.items() if t in want and n < needed.get(t, 1)}
            if low:
                out[node] = ", ".join(f"{t} {n}/{needed.get(t, 1)}" for t, n in sorted(low.items()))
        unseen = {t for t in want if t.startswith("/eha/")} - published
        if not out and unseen:
            out["(no publisher reported)"] = ", ".join(sorted(unseen))
        return out


def _start_when_recording(
    executor: Any,
    recorder: Any,
    client: Any,
    launcher: GraphLauncher,
    stop: Any,
    result: GraphRunResult,
    matched: _MatchedReports,
    other_runs: _OtherRunWriters | None = None,
) -> None:
    """Wait until every node's subscriptions are discovered, the recorder listens to every expected topic and
    has matched its publishers, and every node's writers report their readers matched (the recorder's among
    them: a volatile writer sends nothing to a reader it has not matched), then call the plant's ~/start:
    sample 0 is then the first message of the run and nothing is missed."""
    want = set(expected_topics())
    needed = _required_subscribers()
    node = recorder.node  # graph queries through the recorder's node
    nodes = tuple(n for n in NODES if n in launcher.processes)
    deadline = time.monotonic() + _START_TIMEOUT_S
    ready_since: float | None = None
    while time.monotonic() < deadline and not stop.is_set() and not launcher.dead():
        executor.spin_once(timeout_sec=0.02)
        if other_runs is not None and other_runs.seen:
            return  # the run fails (GraphRunResult.foreign_run_writers): no sample 0
        ready = (
            want <= set(recorder.topics)
            and client.service_is_ready()
            and all(node.count_subscribers(t) >= n for t, n in needed.items())
            and all(recorder.matched_publishers(t) >= 1 for t in want)
            and not matched.short(nodes, want, needed)
        )
        if not ready:
            ready_since = None
            continue
        ready_since = ready_since or time.monotonic()
        if time.monotonic() - ready_since < _SETTLE_S:
            continue  # discovery is seen before the endpoints are matched: give matching a moment
        future = client.call_async(client.srv_type.Request())
        while not future.done() and time.monotonic() < deadline and not launcher.dead():
            executor.spin_once(timeout_sec=0.02)
        return
    missing = sorted(want - set(recorder.topics))
    short = {t: (node.count_subscribers(t), n) for t, n in needed.items() if node.count_subscribers(t) < n}
    unmatched = sorted(t for t in want if t in recorder.topics and recorder.matched_publishers(t) < 1)
    if not stop.is_set() and not launcher.dead() and not (other_runs is not None and other_runs.seen):
        result.stalled = True
        print(
            f"eha run: graph not up within {_START_TIMEOUT_S:.0f} s; topics not recorded: {missing}; "
            f"subscribers (have, need): {short}; recorder not matched on: {unmatched}; "
            f"writers not matched: {matched.short(nodes, want, needed)}",
            file=sys.stderr,
        )


def _catch_up(
    executor: Any, recorder: Any, client: Any, launcher: GraphLauncher, last_cmd_ns: list[int], max_s: float
) -> float:
    """Stop the plant stepping and spin until the recorder holds the plant's last sample (on the truth topic)
    and the runner has seen the command answering it, or neither came closer for `_QUIET_S` (a dead node,
    a broken ring), or `max_s` passed. Returns the wall seconds it took (the recorder's lag at the end)."""
    from eha_common import topics

    def plant_alive() -> bool:
        return "plant_sim" not in dict(launcher.dead())

    t0 = time.monotonic()
    deadline = t0 + max_s
    if not plant_alive() or not client.service_is_ready():
        return 0.0
    future = client.call_async(client.srv_type.Request())
    while not future.done() and time.monotonic() < deadline and plant_alive():
        executor.spin_once(timeout_sec=0.02)
    found = re.search(r"last_stamp_ns=(\d+)", future.result().message) if future.done() else None
    if found is None:
        return time.monotonic() - t0
    last = int(found.group(1))
    seen: tuple[int, int] = (-1, -1)
    seen_wall = time.monotonic()
    while time.monotonic() < deadline:
        truth = recorder.last_stamp_ns(topics.TRUTH)
        now_seen = (-1 if truth is None else truth, last_cmd_ns[0])  # (lockstep sample 0 is stamped 0)
        if min(now_seen) >= last:
            break
        now = time.monotonic()
        if now_seen != seen:
            seen, seen_wall = now_seen, now
        elif now - seen_wall > _QUIET_S:
            break
        executor.spin_once(timeout_sec=0.02)
    return time.monotonic() - t0


def _composed_times(bag_dir: Path, result: GraphRunResult) -> None:
    """Sim and wall time of a composed run from its own loop record (bag metadata custom_data `eha.loop`)."""
    meta = bag_dir / "metadata.yaml"
    if not meta.is_file():
        return
    info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
    try:
        loop = json.loads((info.get("custom_data") or {}).get("eha.loop", "{}"))
    except ValueError:
        return  # no usable record: keep the runner's own estimate
    if "loop_wall_s" in loop and "sim_time_s" in loop:
        result.wall_time_s = float(loop["loop_wall_s"])
        result.sim_time_s = float(loop["sim_time_s"]) if result.mode == "lockstep" else result.wall_time_s


def _guard_values(params: Mapping[str, Mapping[str, Any]]) -> dict[str, Any]:
    """The runner's input-guard settings: the expected sources as the nodes of this run are configured."""
    values: dict[str, Any] = {"stamps.tolerance": 1.0}
    for key in ("sources.plant", "sources.controller"):
        for node in ("observer", "ftc_switch", "controller", "plant_sim"):
            if key in params.get(node, {}):
                values[key] = params[node][key]
                break
    return values


def _merge_counts(*counts: Mapping[str, int]) -> dict[str, int]:
    """Per topic, the largest of several receivers' counts (each receiver sees the same foreign stream)."""
    out: dict[str, int] = {}
    for c in counts:
        for topic, n in c.items():
            out[topic] = max(out.get(topic, 0), n)
    return dict(sorted(out.items()))


def _bag_message_count(bag_dir: Path) -> int:
    meta = bag_dir / "metadata.yaml"
    if not meta.is_file():
        return 0
    info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
    return int(info.get("message_count", 0))


def _composed_launcher(
    params_file: Path, log_dir: Path, env: Mapping[str, str], bag_dir: Path, custom_file: Path
) -> GraphLauncher:
    """All four nodes and the recorder in one process on one executor (`python -m eha_bringup.graph.composed`)."""
    launcher = GraphLauncher(params_file, log_dir, env, nodes=())
    argv = [
        sys.executable,
        "-m",
        "eha_bringup.graph.composed",
        "--record",
        str(bag_dir),
        "--custom-data",
        str(custom_file),
    ]
    launcher.processes["composed"] = NodeProcess(
        "composed", [*argv, "--ros-args", "--params-file", str(params_file)], log_dir / "composed.log"
    )
    return launcher
