"""`plant_sim`: the EHA plant simulator node. A hardware driver publishing the same topics replaces it.

Publishes sample k (one header stamp per sample, README "Topics"):
    /eha/sensors/position        sensor_msgs/JointState ['piston'] position [m]           SENSOR_QOS
    /eha/sensors/{p1,p_head,p_rod} sensor_msgs/FluidPressure [Pa], variance = noise std^2  SENSOR_QOS
    /eha/truth/state             sensor_msgs/JointState labelled topics.TRUTH_NAMES        RELIABLE_QOS
    /eha/plant/applied_input     sensor_msgs/JointState ['pump_motor', 'valve_hold'] effort [V, 0/1]: the input
                                 applied over [t_{k-1}, t_k] (after the guard; 0 V + 1 in the safe state), one per
                                 stepped sample, stamped t_k                                               SENSOR_QOS
    /clock                       rosgraph_msgs/Clock = t_k (lockstep only)                 CLOCK_QOS
    /diagnostics                 diagnostic_msgs/DiagnosticArray, every diagnostics_period (wall)
Subscribes:
    /eha/command                 sensor_msgs/JointState ['pump_motor'] effort[0] [V], stamp = t_k answered

Clock modes (`clock_mode`, read-only):
    lockstep  the node owns sim time: sample k is stamped k dt and /clock = t_k; the command stamped t_k
              advances the plant to k + 1 (other stamps are ignored and counted); without it for
              `republish_timeout` wall seconds sample k is published again. Deterministic at any CPU speed.
    realtime  every dt the plant steps with the latest command held (ZOH) -- on a loop paced to absolute
              deadlines when run by `main` (eha_common.paced_loop), else on a wall-clock timer; stamps are
              t0 + k dt with t0 the system time at start. Missed deadlines, late commands and overruns
              (samples computed but not published because the timer fell behind) are counted.
Commands: non-finite rejected (last valid held), beyond +-model.command_limit clamped (or rejected, per
`command.out_of_range`), all counted in /diagnostics and logged once per burst.

Safe state (docs/safety.md): in realtime the plant holds (0 V, all four valves closed) until the first valid
command, and again whenever no valid command answering a newer sample has arrived for
`watchdog.command_timeout` (/diagnostics ERROR); it resumes only on a fresh valid command (one answering the
trip sample or a later one). In lockstep sim time waits for the command (nothing moves); waiting longer than
`watchdog.lockstep_stall_timeout` is reported as ERROR.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger

from eha_common import messages, topics, wire
from eha_common.command_guard import CommandGuard, CommandStatus
from eha_common.input_guard import InputGuard
from eha_common.matched import matched_subscriptions
from eha_common.ros_main import spin_node
from eha_common.ros_params import NodeParameters
from eha_common.schema import default_params
from eha_common.watchdog import Watchdog
from eha_plant_sim import plant_schema
from eha_plant_sim.errors import IntegrationError
from eha_plant_sim.faults import NAMES_KEY, specs_from_params
from eha_plant_sim.sensors import SensorNoise
from eha_plant_sim.simulator import PlantSimulator, SensorSample, SimulatorConfig

_NS = 1_000_000_000
_WATCHDOG_PERIOD = 0.005  # s (wall): resolution of the lockstep republish timeout
_HARDWARE_ID = "eha_plant_sim"
_PRESSURE_FRAMES = ("eha_p1", "eha_p_head", "eha_p_rod")


def _stamp_ns(t: Time) -> int:
    return int(t.sec) * _NS + int(t.nanosec)


def _plain(value: Any) -> Any:
    return value.tolist() if hasattr(value, "tolist") else value


class PlantSimNode(Node):
    """The plant simulator node; keyword arguments go to rclpy's Node (context, parameter_overrides, ...)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(plant_schema.NODE_NAME, **node_kwargs)
        overrides = self._normalised_overrides()
        params = default_params(plant_schema.NODE_NAME)
        params.update(overrides)
        # Fault entries extend the schema; typos and stray fault keys are rejected here, by name.
        schema, filled = plant_schema.prepare(params)
        schema.validate(filled)  # unknown names get a "did you mean" before rclpy sees them
        self._params = NodeParameters(self, schema, filled, check=self._check, on_change=self._on_change)
        values = self._params.values
        self._config = SimulatorConfig.from_values(values)
        self._sim = PlantSimulator(self._config)
        self._guard = CommandGuard(self._config.plant.command_limit, self._config.command_policy)
        self._lockstep = values["clock_mode"] == "lockstep"
        self._republish_timeout = float(values["republish_timeout"])
        stop_time = float(values["stop_time"])
        self._stop_k: int | None = round(stop_time / self._config.sample_period) if stop_time > 0 else None
        self._finished = False
        self._finish_reason = "stop_time reached"
        # start_mode on_request: sample 0 is offered (and re-offered) but not stepped from until ~/start,
        # so a runner can make sure its recorder listens to every topic before anything happens.
        self._started = values["start_mode"] == "immediate"
        self._variances = self._config.noise.variances()
        # Safe state (realtime): hold until the first valid command, and after `command_timeout` without one.
        self._watchdog = Watchdog(float(values["watchdog.command_timeout"]))
        self._stall_timeout = float(values["watchdog.lockstep_stall_timeout"])
        self._hold_reason: str | None = None if self._lockstep else "waiting for the first valid command"
        self._stalled = False  # lockstep: waiting longer than the stall timeout for a command
        self._trip_k: int | None = None  # sample at which the last watchdog trip put the plant in hold
        self._trip_lag = math.nan  # s (wall) the tick that found the last trip ran after the trip sample's time
        self._stop_delay = math.nan  # s, last valid command -> first held sample of the last trip
        self._max_stop_delay = 0.0
        self._hold_samples = 0  # samples stepped in hold (realtime)
        self._stale_after_trip = 0  # valid commands ignored in hold (answering samples before the trip)
        self._repeated = 0  # realtime: valid commands re-answering the sample already held
        self._last_status: CommandStatus | None = None
        self._last_step_wall = time.monotonic()  # lockstep: when the plant last advanced

        # Input guard (docs/security.md): source pinning, stamp discipline, exception boundary; tagged outputs.
        guard = self.input_guard = InputGuard(
            self, values, (topics.COMMAND,), dt=self._config.sample_period, lockstep=self._lockstep
        )
        self._pub_position = guard.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        self._pub_pressures = tuple(
            guard.create_publisher(FluidPressure, name, topics.SENSOR_QOS) for name in topics.PRESSURES
        )
        self._pub_truth = guard.create_publisher(JointState, topics.TRUTH, topics.RELIABLE_QOS)
        self._pub_applied = guard.create_publisher(JointState, topics.APPLIED_INPUT, topics.SENSOR_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.RELIABLE_QOS)
        self._pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, topics.CLOCK_QOS) if self._lockstep else None
        if self._pub_clock is not None:
            wire.publish_encoded(self._pub_clock)  # CDR encoded here, as the tagged publishers' (eha_common.wire)
        guard.subscribe(JointState, topics.COMMAND, self._on_command, topics.RELIABLE_QOS)
        self.create_service(Trigger, "~/start", self._on_start)
        self.create_service(Trigger, "~/stop", self._on_stop)

        # Counters reported in /diagnostics (command outcomes live in the guard).
        self._malformed = 0
        self._ignored_stamp = 0
        self._republishes = 0
        self._missed_deadlines = 0
        self._late_commands = 0
        self._overruns = 0
        self._published = 0
        self._last_diag_totals: tuple[int, ...] = self._totals()
        self._bursts: dict[str, int] = {}
        self._failed: str | None = None
        self._held_stamp: int | None = None  # realtime: stamp of the command being held

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._system = Clock(clock_type=ClockType.SYSTEM_TIME)
        self._t0_ns = 0 if self._lockstep else self._system.now().nanoseconds
        self._mono0 = time.monotonic()  # realtime: monotonic time of sample 0 (watchdog times are monotonic)
        self._last_publish_wall = time.monotonic()
        self._published_k = -1
        self._last_sample: SensorSample | None = None
        if self._started:  # on_request: nothing is published before ~/start (every subscriber is then in place)
            self._publish(self._sim.measure(0))
        self._tick_timer: Any = None
        if self._lockstep:
            self.create_timer(_WATCHDOG_PERIOD, guard.protect("watchdog", self._on_watchdog), clock=self._steady)
        else:
            self._tick_timer = self.create_timer(self._sim.dt, guard.protect("tick", self._on_tick), clock=self._steady)
        self.create_timer(float(values["diagnostics_period"]), self._on_diagnostics, clock=self._steady)
        self.get_logger().info(
            f"plant_sim ready: {values['clock_mode']}, dt = {self._sim.dt:g} s, "
            f"{self._config.substeps} substeps, seed {self._config.seed}, "
            f"faults: {[f.name + ':' + f.kind for f in self._config.faults] or 'none'}"
        )

    # -- parameters -----------------------------------------------------------------------------------

    def _normalised_overrides(self) -> dict[str, Any]:
        # An empty YAML list reaches rclpy untyped (NOT_SET); for faults.names it means "no faults".
        ov = self._parameter_overrides
        names = ov.get(NAMES_KEY)
        if names is not None and names.type_ == Parameter.Type.NOT_SET:
            ov[NAMES_KEY] = Parameter(NAMES_KEY, Parameter.Type.STRING_ARRAY, [])
        return {name: _plain(p.value) for name, p in ov.items() if name != "use_sim_time"}

    def _check(self, values: Mapping[str, Any]) -> None:
        SimulatorConfig.from_values(values)  # raises ParameterError / FaultSpecError naming the problem

    def _on_change(self, values: Mapping[str, Any]) -> None:
        noise = SensorNoise(
            position_std=float(values["sensors.position_std"]),
            p1_std=float(values["sensors.p1_std"]),
            p_head_std=float(values["sensors.p_head_std"]),
            p_rod_std=float(values["sensors.p_rod_std"]),
        )
        self._sim.set_noise(noise)
        self._variances = noise.variances()
        self._sim.set_faults(specs_from_params(values))
        self._guard.set_policy(str(values["command.out_of_range"]))
        self._republish_timeout = float(values["republish_timeout"])

    # -- publishing -----------------------------------------------------------------------------------

    def _publish(self, sample: SensorSample) -> None:
        # Bookkeeping first: a publish refused by a reader that does not keep up (eha_common.paced_loop goes on)
        # must not leave the sample counted as unpublished (the overrun count would grow every tick).
        self._last_publish_wall = time.monotonic()
        self._published_k = sample.k
        self._last_sample = sample
        self._published += 1
        stamp_ns = self._sample_stamp_ns(sample.k)
        # A command answers a published sample: one stamped later is no answer (eha_common.stamp_gate horizon).
        self.input_guard.gate.bound(topics.COMMAND, stamp_ns)
        # The ring's inputs first (the observer starts on the last of them), /clock and the truth after.
        if sample.valid[0]:
            self._pub_position.publish(
                messages.joint_state(messages.header(stamp_ns), [topics.PISTON], (sample.position,))
            )
        readings = (sample.p1, sample.p_head, sample.p_rod)
        for i in range(3):
            if sample.valid[i + 1]:
                header = messages.header(stamp_ns, _PRESSURE_FRAMES[i])
                variance = float(self._variances[i + 1])
                self._pub_pressures[i].publish(messages.fluid_pressure(header, readings[i], variance))
        truth = messages.joint_state(
            messages.header(stamp_ns),
            list(topics.TRUTH_NAMES),
            [*sample.truth.tolist(), sample.position_fault],
        )
        if self._pub_clock is not None:
            self._pub_clock.publish(messages.clock(stamp_ns))
        self._pub_truth.publish(truth)

    def _publish_applied(self) -> None:
        """The input that drove the plant into its current sample k, stamped t_k (docs/safety.md driver contract).

        Published for every stepped sample, also those a late realtime tick steps without publishing their
        sensor readings (overruns), so an observer can predict over every interval with what was applied.
        """
        volts, hold = self._sim.applied_input
        header = messages.header(self._sample_stamp_ns(self._sim.k))
        effort = (float(volts), 1.0 if hold else 0.0)
        self._pub_applied.publish(messages.joint_state(header, list(topics.APPLIED_NAMES), effort=effort))

    def _advance(self, voltage: float, hold: bool = False) -> bool:
        """Step the plant one period (`hold`: 0 V, all valves closed); False (and stop) on an integration failure."""
        try:
            self._sim.step(0.0 if hold else voltage, hold=hold)
        except IntegrationError as exc:
            self._failed = str(exc)
            self.get_logger().error(f"plant integration failed, simulation stopped: {exc}")
            return False
        self._publish_applied()
        return True

    # -- commands ---------------------------------------------------------------------------------------

    def _read_voltage(self, msg: JointState) -> float | None:
        names = list(msg.name)
        if names:
            if topics.PUMP_MOTOR not in names:
                return None
            i = names.index(topics.PUMP_MOTOR)
        else:
            i = 0
        effort = msg.effort
        if len(effort) <= i:
            return None
        return float(effort[i])

    def _note_burst(self, kind: str, text: str) -> None:
        if kind not in self._bursts:
            self._bursts[kind] = 0
            self.get_logger().warning(f"{text} (further {kind} commands are counted, not logged, until a valid one)")
        self._bursts[kind] += 1

    def _end_bursts(self) -> None:
        for kind, n in self._bursts.items():
            self.get_logger().info(f"{n} {kind} command(s) in the last burst; commands valid again")
        self._bursts.clear()

    def _filter(self, msg: JointState) -> float:
        """Voltage to apply for a command message (guarded; bad ones hold the last valid voltage)."""
        raw = self._read_voltage(msg)
        self._last_status = None
        if raw is None:
            self._malformed += 1
            self._note_burst(
                "malformed",
                f"command without effort for '{topics.PUMP_MOTOR}' (names {list(msg.name)}, "
                f"{len(msg.effort)} efforts); holding {self._guard.last_valid:g} V",
            )
            return self._guard.last_valid
        applied, status = self._guard.filter(raw)
        self._last_status = status
        if status is CommandStatus.OK:
            if self._bursts:
                self._end_bursts()
        elif status is CommandStatus.NONFINITE:
            self._note_burst("non-finite", f"rejected non-finite command {raw!r} V; holding {applied:g} V")
        elif status is CommandStatus.CLAMPED:
            self._note_burst("out-of-range", f"command {raw!r} V clamped to {applied:g} V")
        else:
            self._note_burst("out-of-range", f"rejected out-of-range command {raw!r} V; holding {applied:g} V")
        return applied

    def _on_command(self, msg: JointState) -> None:
        stamp = _stamp_ns(msg.header.stamp)
        k = self._sim.k
        expected = self._sample_stamp_ns(k)
        if self._lockstep:
            if stamp != expected or self._failed is not None:
                self._ignored_stamp += 1  # an answer to another sample (duplicate, late or from the future)
                return
            if not self._started:
                self._ignored_stamp += 1  # nothing was offered yet: a command before ~/start answers nothing
                return
            if self._finished:
                self._ignored_stamp += 1  # stopped on request: nothing more is stepped
                return
            if self._stop_k is not None and k >= self._stop_k:
                self._finished = True  # the last sample is answered: the run is complete
                return
            if not self._advance(self._filter(msg)):
                return
            self._last_step_wall = time.monotonic()
            self._publish(self._sim.measure())
            return
        # realtime: hold the newest command; its stamp only feeds the deadline accounting
        if stamp > expected or (self._held_stamp is not None and stamp < self._held_stamp):
            self._ignored_stamp += 1
            return
        if stamp < expected:
            self._late_commands += 1
        repeated = self._held_stamp is not None and stamp == self._held_stamp
        self._held_stamp = stamp
        if self._hold_reason is not None and self._trip_k is not None and stamp < self._sample_stamp_ns(self._trip_k):
            # An answer to a sample before the trip, still in flight: it neither resumes stepping nor becomes
            # the voltage held after a resume (the trip set that to 0 V).
            self._stale_after_trip += 1
            return
        self._filter(msg)
        if self._last_status not in (CommandStatus.OK, CommandStatus.CLAMPED):
            return  # a rejected or malformed command never feeds the watchdog
        if repeated:
            self._repeated += 1  # a re-sent answer does not show that the loop is alive
            return
        self._feed_watchdog(stamp)

    def _feed_watchdog(self, stamp: int) -> None:
        """A valid command answering a newer sample arrived (realtime)."""
        now = time.monotonic()
        if self._hold_reason is None:
            self._watchdog.feed(now)
            return
        # In hold: this command answers the trip sample or a later one (`_on_command` drops older ones).
        if self._trip_k is None:
            self._watchdog.arm(now)
            self.get_logger().info(f"first valid command ({self._guard.last_valid:g} V): leaving the hold state")
        else:
            self._watchdog.rearm(now)
            self.get_logger().warning(
                f"fresh valid command ({self._guard.last_valid:g} V, stamp {stamp / _NS:.3f} s) after "
                f"{self._hold_samples} samples in hold: stepping resumes"
            )
        self._hold_reason = None

    # -- timers -----------------------------------------------------------------------------------------

    @property
    def finished(self) -> bool:
        """True once the sample at `stop_time` has been answered (lockstep) or reached (realtime)."""
        return self._finished

    def start(self) -> bool:
        """Start stepping (start_mode on_request): publish sample 0. False if it was running already."""
        if self._started:
            return False
        self._started = True
        if not self._lockstep:
            self._t0_ns = self._system.now().nanoseconds  # realtime: t = 0 is the start request
            self._mono0 = time.monotonic()
        self._publish(self._sim.measure())  # sample 0, now that every subscriber is in place
        self.get_logger().info("start requested: stepping")
        return True

    def _on_start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        response.success = True
        response.message = "started" if self.start() else "already running"
        return response

    def stop(self) -> int | None:
        """Stop stepping now, as if `stop_time` were reached; the stamp (ns) of the last sample published, or None.

        A runner calls it (`~/stop`) at the end of a run so the graph falls quiet and its recorder can take what
        is still in flight before the nodes exit (what a publisher had not delivered is lost with its process).
        """
        if not self._finished:
            self._finished = True
            self._finish_reason = "stop requested"
            self.get_logger().info(f"stop requested: stepping ends after sample {self._published_k}")
        return self._sample_stamp_ns(self._published_k) if self._published_k >= 0 else None

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        stamp = self.stop()
        response.success = True
        # Machine-readable tail: the runner waits for this sample to reach its recorder.
        response.message = f"stopped after sample {self._published_k}; last_stamp_ns={'' if stamp is None else stamp}"
        return response

    def _on_watchdog(self) -> None:
        if self._finished or not self._started:
            return
        now = time.monotonic()
        commanded = self._guard.counters.received + self._malformed > 0
        stalled = commanded and now - self._last_step_wall > self._stall_timeout
        if stalled and not self._stalled:
            self.get_logger().error(
                f"no command for sample {self._sim.k} for {now - self._last_step_wall:.2f} s (wall): sim time "
                "stands still (the simulated cylinder does not move) until it arrives"
            )
        elif self._stalled and not stalled:
            self.get_logger().info(f"command for sample {self._sim.k - 1} arrived: sim time runs again")
        self._stalled = stalled
        if now - self._last_publish_wall >= self._republish_timeout:
            self._republishes += 1
            self._publish(self._sim.measure())

    def _on_tick(self) -> None:
        if self._failed is not None or not self._started or self._finished:
            return
        now = self._system.now().nanoseconds
        due = (now - self._t0_ns) // self._sim.dt_ns
        if due <= self._sim.k:
            return
        if self._stop_k is not None:
            due = min(due, self._stop_k)
            if self._sim.k >= self._stop_k:
                self._finished = True
                return
        while self._sim.k < due:
            # Judged at each sample's own time, so a late tick (busy CPU) still holds exactly the right samples;
            # and at the END of the interval: the pump never runs on a command older than the timeout.
            start = self._mono0 + self._sim.k * self._sim.dt
            if self._hold_reason is None and self._watchdog.check(start + self._sim.dt):
                self._trip(start - self._watchdog.last_feed)
            hold = self._hold_reason is not None
            if hold:
                self._hold_samples += 1
            elif self._held_stamp != self._sample_stamp_ns(self._sim.k):
                self._missed_deadlines += 1
            if not self._advance(self._guard.last_valid, hold=hold):
                return
        self._overruns += max(0, due - self._published_k - 1)
        self._publish(self._sim.measure())

    # -- external pacing (eha_common.paced_loop, eha_bringup.graph.composed) -------------------------------

    def take_tick(self) -> Callable[[], None]:
        """Realtime: cancel the node's own tick timer and return the tick, for a loop paced to absolute deadlines
        (sample_epoch_ns + k dt). The tick steps every sample due by the system clock, as the timer did."""
        if self._lockstep:
            raise RuntimeError("take_tick: lockstep has no tick (sim time advances on each command)")
        if self._tick_timer is not None:
            self.destroy_timer(self._tick_timer)
            self._tick_timer = None
        return self._on_tick

    @property
    def started(self) -> bool:
        return self._started

    @property
    def lockstep(self) -> bool:
        return self._lockstep

    @property
    def sample_epoch_ns(self) -> int:
        """Stamp (system time, ns) of sample 0 (realtime: the start); sample k is due at this + k dt."""
        return self._t0_ns

    @property
    def sample_period_ns(self) -> int:
        return self._sim.dt_ns

    @property
    def step_index(self) -> int:
        return self._sim.k

    def _trip(self, stop_delay: float) -> None:
        """Realtime watchdog trip: pump command 0 V, all valves closed, from the current sample on.

        `stop_delay`: s from the last valid command to the start of this sample (the pump's stop), in
        (timeout - dt, timeout].
        """
        dog = self._watchdog
        self._trip_k = self._sim.k
        self._stop_delay = stop_delay
        self._max_stop_delay = max(self._max_stop_delay, stop_delay)
        self._trip_lag = time.monotonic() - (self._mono0 + self._sim.k * self._sim.dt)  # how late the tick ran
        self._guard.last_valid = 0.0  # a rejected command after the resume must not bring the old voltage back
        self._hold_reason = f"watchdog: no valid command for {stop_delay * 1e3:.1f} ms (limit {dog.timeout * 1e3:g} ms)"
        self.get_logger().error(
            f"{self._hold_reason}: pump stopped (0 V), all valves closed from sample {self._sim.k} "
            f"(t = {self._sim.t:.3f} s); waiting for a fresh valid command"
        )

    def _sample_stamp_ns(self, k: int) -> int:
        """Header stamp (ns) of sample k: k dt in lockstep, t0 + k dt in realtime."""
        return self._t0_ns + self._sim.stamp_ns(k)

    @property
    def in_hold(self) -> bool:
        """Realtime: the plant steps in the safe state (0 V, all valves closed)."""
        return self._hold_reason is not None

    def _totals(self) -> tuple[int, ...]:
        c = self._guard.counters
        return (
            c.nonfinite,
            c.out_of_range,
            c.clamped,
            self._malformed,
            self._ignored_stamp,
            self._missed_deadlines,
            self._late_commands,
            self._overruns,
        )

    def diagnostics(self) -> dict[str, str]:
        """The key/values of the /diagnostics status (also used by tests)."""
        c = self._guard.counters
        return {
            "clock_mode": "lockstep" if self._lockstep else "realtime",
            "step_index": str(self._sim.k),
            "sim_time": f"{self._sim.t:.9f}",
            "finished": str(self._finished).lower(),
            "started": str(self._started).lower(),
            "samples_published": str(self._published),
            "commands_received": str(c.received + self._malformed),
            "commands_rejected_nonfinite": str(c.nonfinite),
            "commands_rejected_out_of_range": str(c.out_of_range),
            "commands_clamped": str(c.clamped),
            "commands_malformed": str(self._malformed),
            "commands_ignored_stamp": str(self._ignored_stamp),
            "commands_late": str(self._late_commands),
            "missed_deadlines": str(self._missed_deadlines),
            "overruns": str(self._overruns),
            "republishes": str(self._republishes),
            "last_voltage": f"{self._guard.last_valid:g}",
            "applied_voltage": f"{0.0 if self._hold_reason is not None else self._guard.last_valid:g}",
            "safe_state": self._hold_reason or ("stalled" if self._stalled else "no"),
            "watchdog_timeout_ms": f"{self._watchdog.timeout * 1e3:g}",
            "watchdog_trips": str(self._watchdog.trips),
            "watchdog_trip_delay_ms": f"{self._stop_delay * 1e3:.2f}",
            "watchdog_max_trip_delay_ms": f"{self._max_stop_delay * 1e3:.2f}",
            "watchdog_detection_lag_ms": f"{self._trip_lag * 1e3:.2f}",
            "watchdog_trip_stamp_ns": str(self._sample_stamp_ns(self._trip_k)) if self._trip_k is not None else "",
            "hold_samples": str(self._hold_samples),
            "commands_stale_after_trip": str(self._stale_after_trip),
            "commands_repeated": str(self._repeated),
            "command_publishers": str(self.input_guard.publisher_count(topics.COMMAND)),
            "active_faults": ",".join(self._last_sample.active_faults) if self._last_sample else "",
        }

    def _on_diagnostics(self) -> None:
        totals = self._totals()
        worse = totals != self._last_diag_totals
        self._last_diag_totals = totals
        status = DiagnosticStatus()
        status.name = "plant_sim: simulator"
        status.hardware_id = _HARDWARE_ID
        if self._failed is not None:
            status.level = DiagnosticStatus.ERROR
            status.message = f"integration failed: {self._failed}"
        elif self._finished:
            status.level = DiagnosticStatus.OK
            status.message = f"finished: {self._finish_reason}"
        elif self._hold_reason is not None and self._trip_k is not None:
            status.level = DiagnosticStatus.ERROR
            status.message = f"safe state (0 V, valves closed): {self._hold_reason}"
        elif self._stalled:
            status.level = DiagnosticStatus.ERROR
            status.message = f"no command for sample {self._sim.k}: sim time stands still"
        elif (publishers := self.input_guard.publisher_count(topics.COMMAND)) > 1:
            status.level = DiagnosticStatus.ERROR
            status.message = f"{publishers} publishers on {topics.COMMAND}: commands from several sources"
        elif self._hold_reason is not None:
            status.level = DiagnosticStatus.OK
            status.message = f"{self._hold_reason} (holding: 0 V, valves closed)"
        elif worse:
            status.level = DiagnosticStatus.WARN
            status.message = "bad, clamped, late or missing commands since the last report"
        elif self._lockstep and self._guard.counters.received + self._malformed == 0:
            status.level = DiagnosticStatus.OK
            status.message = "waiting for the first command"
        else:
            status.level = DiagnosticStatus.OK
            status.message = "running"
        status.values = messages.key_values(self.diagnostics())
        status.values.append(matched_subscriptions(self))
        arr = DiagnosticArray()
        stamp_ns = self._sample_stamp_ns(self._sim.k) if self._lockstep else self._system.now().nanoseconds
        arr.header.stamp = messages.stamp(stamp_ns)
        arr.status = [status, self.input_guard.status()]
        self._pub_diag.publish(arr)


def _run_paced(executor: Any, node: Node) -> None:
    """Realtime: step on a loop paced to absolute deadlines instead of the executor timer (eha_common.paced_loop)."""
    import rclpy

    from eha_common.paced_loop import PacedLoop

    plant = node
    assert isinstance(plant, PlantSimNode)
    if plant.lockstep:
        return
    loop = PacedLoop(executor, plant, plant.take_tick(), plant.sample_period_ns)
    loop.prepare()  # before the start: its gc.collect() must not delay the first ticks
    while rclpy.ok() and not plant.started:
        executor.spin_once(timeout_sec=0.01)
    if not rclpy.ok():
        return
    try:
        loop.run(plant.sample_epoch_ns, plant.step_index + 1, lambda: plant.finished or not rclpy.ok())
    except RuntimeError:
        if rclpy.ok():  # the EventsExecutor race at SIGTERM (see spin_node) is a clean stop; anything else is not
            raise


def main(args: Sequence[str] | None = None) -> int:
    """Entry point `plant_sim` (ros2 run eha_plant_sim plant_sim --ros-args --params-file ...)."""
    return spin_node(PlantSimNode, args, run=_run_paced)


if __name__ == "__main__":
    raise SystemExit(main())
