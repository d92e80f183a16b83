"""`observer`: the EKBUIO state and sensor-fault observer node (thin ROS layer over eha_observer's core).

Subscribes  topics.POSITION        sensor_msgs/JointState ['piston'] position [m]          best effort
            topics.PRESSURES       sensor_msgs/FluidPressure [Pa] (P1, P_head, P_rod)      best effort
            topics.COMMAND         sensor_msgs/JointState ['pump_motor'] effort [V]        reliable
Publishes   topics.ESTIMATE            JointState ['piston'] position [m], velocity [m/s]  reliable
            topics.ESTIMATE_PRESSURES  JointState ['p1', 'p_head', 'p_rod'] position [Pa] reliable
            topics.FAULT_ESTIMATE      JointState ['sensor_fault', 'fault_flag', 'nis']
                                       position [d^s m, flag 0/1, NIS (NaN: predict-only)] reliable
            topics.FAULT_FLAG          std_msgs/Bool, every sample, LATCHED_QOS (transient local)
            topics.ISOLATION           JointState ['position', 'p1', 'p_head', 'p_rod'] position = isolated 0/1,
                                       velocity = residual, effort = statistic / threshold       reliable
            topics.ISOLATED_SENSORS    std_msgs/String, the isolated sensors ('' = none), LATCHED_QOS, on change
            /diagnostics               diagnostic_msgs/DiagnosticArray every diagnostics_period
Every output of sample k carries the stamp t_k of its sensor messages. Matching, dropouts, duplicates and
restarts follow eha_observer.sample_sync; the plant model is read from the plant's own parameter file
(`plant_params_file`, default config/plant_sim.yaml) so that observer and plant share one physics.
Failures (non-finite prediction, diverging covariance) reset the filter from the same sample's measurements
(eha_observer.supervisor); until the new calibration is over the estimate is published without a position
(not fit to be fed back) and /diagnostics says ERROR. Inputs silent for `health.input_timeout` and several
publishers on an input topic are reported on /diagnostics.
"""

from __future__ import annotations

import functools
import math
import time
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from scipy.stats import chi2
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool, String

from eha_common import messages, topics
from eha_common.command_guard import CommandGuard, CommandStatus
from eha_common.input_guard import InputGuard
from eha_common.matched import matched_subscriptions
from eha_common.ros_main import spin_node
from eha_common.ros_params import NodeParameters
from eha_common.schema import default_params
from eha_common.watchdog import StreamMonitor
from eha_observer.adaptation import AdaptationConfig
from eha_observer.config import NODE_NAME, SCHEMA, build_config, load_plant_params, plant_command_policy
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import Ekbuio, Estimate
from eha_observer.isolation import (
    REASON_NAMES,
    IsolatingObserver,
    IsolationConfig,
    IsolationOutput,
    SensorIsolator,
    make_adapter,
)
from eha_observer.sample_sync import CACHE, Process, Republish, SampleAssembler
from eha_observer.supervisor import SupervisedObserver

_NS = 1_000_000_000
PRESSURE_NAMES = ("p1", "p_head", "p_rod")
FAULT_NAMES = ("sensor_fault", "fault_flag", "nis")
HARDWARE_ID = "eha_observer"
# Online effective-parameter estimate (eha_observer.adaptation, docs/observer.md "Model mismatch"):
# sensor_msgs/JointState, name = the estimated factors, position = factor (1 = nominal model), velocity = its
# standard deviation, effort = the effective value of the group's first plant parameter (SI); reliable, at
# the diagnostics period, stamped with the latest sample.
MODEL_PARAMETERS = topics.MODEL_PARAMETERS
INPUTS = ("position", "p1", "p_head", "p_rod", "command")  # input streams watched for silence
INPUT_TOPICS = (topics.POSITION, *topics.PRESSURES, topics.COMMAND)
_POLL_MIN = 0.001  # s (wall): shortest period of the timeout poll


def _stamp_ns(t: Time) -> int:
    return int(t.sec) * _NS + int(t.nanosec)


def _joint_value(values: Any, names: Any, name: str) -> float:
    """Value of joint `name` (or of the only entry of an unlabelled message); NaN when absent."""
    names = list(names)
    if name in names:
        i = names.index(name)
    elif not names and len(values) == 1:
        i = 0
    else:
        return math.nan
    return float(values[i]) if i < len(values) else math.nan


class NisWindow:
    """Moving mean of the NIS over the last `size` updates and its two-sided chi-square band."""

    def __init__(self, size: int) -> None:
        self.resize(size)

    @property
    def size(self) -> int:
        return int(self._nis.size)

    def resize(self, size: int) -> None:
        self._nis = np.zeros(size)
        self._dof = np.zeros(size, dtype=np.int64)
        self._i = 0
        self._n = 0

    def add(self, nis: float, dof: int) -> None:
        if dof <= 0 or not math.isfinite(nis):
            return
        self._nis[self._i] = nis
        self._dof[self._i] = dof
        self._i = (self._i + 1) % self._nis.size
        self._n = min(self._n + 1, self._nis.size)

    @property
    def count(self) -> int:
        return self._n

    def mean(self) -> float:
        return float(self._nis[: self._n].mean()) if self._n else math.nan

    def band(self, coverage: float = 0.999) -> tuple[float, float]:
        """Band of the mean NIS under consistency: chi2(sum dof) quantiles / count."""
        if not self._n:
            return math.nan, math.nan
        lo, hi = _chi2_band(coverage, int(self._dof[: self._n].sum()))
        return lo / self._n, hi / self._n


@functools.lru_cache(maxsize=256)
def _chi2_band(coverage: float, dof: int) -> tuple[float, float]:
    """The two-sided `coverage` quantiles of chi2(dof). Cached: scipy's ppf costs ~0.1-0.4 ms, taken from the
    paced loop's period by every diagnostics report, and a full window's total dof rarely changes."""
    a = (1.0 - coverage) / 2.0
    lo, hi = chi2.ppf([a, 1.0 - a], dof)
    return float(lo), float(hi)


class ObserverNode(Node):
    """The observer node; keyword arguments go to rclpy's Node (context, parameter_overrides, ...)."""

    def __init__(self, **node_kwargs: Any) -> None:
        super().__init__(NODE_NAME, **node_kwargs)
        self._params = NodeParameters(
            self, SCHEMA, default_params(NODE_NAME), check=self._check, on_change=self._on_change
        )
        values = self._params.values
        cfg, dcfg = build_config(values)
        plant = load_plant_params(str(values["plant_params_file"]), cfg.sample_period)
        self.observer = Ekbuio(cfg, plant)
        # The plant's own command guard: predict with the voltage the plant applies (clamped, or the last
        # valid one for a rejected / non-finite command).
        self.guard = CommandGuard(plant.command_limit, plant_command_policy(str(values["plant_params_file"])))
        self.detector = FaultDetector(dcfg)
        self.supervisor = SupervisedObserver(self.observer, self.detector)
        self._init_isolation(values)
        self.inputs = StreamMonitor(INPUTS, float(values["health.input_timeout"]), start=time.monotonic())
        dt_ns = round(cfg.sample_period * 1e9)
        self._lockstep = values["clock_mode"] == "lockstep"
        self.sync = SampleAssembler(
            dt_ns,
            self._lockstep,
            float(values["sample_timeout"]),
            repeat_grace=float(values["sample_repeat_grace"]),
            command_timeout=float(values["lockstep_command_timeout"]),
        )
        self._nis = NisWindow(int(values["diagnostics.nis_window"]))
        self._withheld = 0  # estimates published without a position (re-calibrating after a failure)
        self._cache: OrderedDict[int, tuple[JointState, JointState, JointState, Bool]] = OrderedDict()
        self._last: Estimate | None = None
        self._flag = False
        self._processed = 0
        self._failures = 0
        self._init_skipped = 0
        self._bad_commands = 0
        self._republished = 0
        self._last_diag_bad = 0
        self._last_failure: str | None = None

        # Input guard (docs/security.md): source pinning, stamp discipline, exception boundary; tagged outputs.
        guard = self.input_guard = InputGuard(self, values, INPUT_TOPICS, dt=cfg.sample_period, lockstep=self._lockstep)
        self._pub_estimate = guard.create_publisher(JointState, topics.ESTIMATE, topics.RELIABLE_QOS)
        self._pub_pressures = guard.create_publisher(JointState, topics.ESTIMATE_PRESSURES, topics.RELIABLE_QOS)
        self._pub_fault = guard.create_publisher(JointState, topics.FAULT_ESTIMATE, topics.RELIABLE_QOS)
        self._pub_flag = guard.create_publisher(Bool, topics.FAULT_FLAG, topics.LATCHED_QOS)
        # The isolation outputs and the online estimate carry the writer's tag too (docs/security.md).
        self._pub_isolation = guard.create_publisher(JointState, topics.ISOLATION, topics.RELIABLE_QOS)
        self._pub_model = guard.create_publisher(JointState, MODEL_PARAMETERS, topics.RELIABLE_QOS)
        self._pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.RELIABLE_QOS)
        guard.subscribe(JointState, topics.POSITION, self._on_position, topics.SENSOR_READER_QOS)
        for ch, name in enumerate(topics.PRESSURES, start=1):
            guard.subscribe(FluidPressure, name, functools.partial(self._on_pressure, ch), topics.SENSOR_READER_QOS)
        guard.subscribe(JointState, topics.COMMAND, self._on_command, topics.RELIABLE_QOS)
        guard.subscribe(JointState, topics.APPLIED_INPUT, self._on_applied, topics.SENSOR_READER_QOS)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._poll_timer = self.create_timer(self._poll_period(), guard.protect("poll", self._on_poll), clock=steady)
        self.create_timer(float(values["diagnostics_period"]), self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"observer ready: {values['clock_mode']}, dt = {cfg.sample_period:g} s, {cfg.substeps} substeps, "
            f"tau_d = {cfg.fault_time_constant:g} s, kappa = {dcfg.kappa:g} m, "
            f"plant model from {values['plant_params_file'] or 'config/plant_sim.yaml'}"
        )

    # ---- parameters ---------------------------------------------------------------------------------
    def _poll_period(self) -> float:
        return max(self.sync.timeout / 2.0, _POLL_MIN)

    def _check(self, values: Mapping[str, Any]) -> None:
        build_config(values)  # cross-parameter checks (ranges min < max, ...) name the parameter
        IsolationConfig.from_params(values)

    def _on_change(self, values: Mapping[str, Any]) -> None:
        cfg, dcfg = build_config(values)
        self.observer.set_config(cfg)
        self.detector.set_config(dcfg)
        self.isolator.set_config(IsolationConfig.from_params(values))
        self.sync.timeout = float(values["sample_timeout"])
        self.sync.repeat_grace = float(values["sample_repeat_grace"])
        self.sync.command_timeout = float(values["lockstep_command_timeout"])
        self.inputs.timeout = float(values["health.input_timeout"])
        self.destroy_timer(self._poll_timer)
        self._poll_timer = self.create_timer(
            self._poll_period(),
            self.input_guard.protect("poll", self._on_poll),
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        window = int(values["diagnostics.nis_window"])
        if window != self._nis.size:
            self._nis.resize(window)
        self.get_logger().info(f"parameters changed: kappa = {dcfg.kappa:g} m, tau_d = {cfg.fault_time_constant:g} s")

    # ---- inputs -------------------------------------------------------------------------------------
    def _on_position(self, msg: JointState) -> None:
        self.inputs.seen("position", time.monotonic())
        value = _joint_value(msg.position, msg.name, topics.PISTON)
        self._run(self.sync.add_sensor(_stamp_ns(msg.header.stamp), 0, value, time.monotonic()))

    def _on_pressure(self, channel: int, msg: FluidPressure) -> None:
        self.inputs.seen(INPUTS[channel], time.monotonic())
        value = float(msg.fluid_pressure)
        self._run(self.sync.add_sensor(_stamp_ns(msg.header.stamp), channel, value, time.monotonic()))

    def _on_command(self, msg: JointState) -> None:
        self.inputs.seen("command", time.monotonic())
        raw = _joint_value(msg.effort, msg.name, topics.PUMP_MOTOR)
        volts, status = self.guard.filter(raw)
        if status is not CommandStatus.OK:
            self._bad_commands += 1
        self._run(self.sync.add_command(_stamp_ns(msg.header.stamp), volts, time.monotonic()))

    def _on_applied(self, msg: JointState) -> None:
        # The plant's applied input (realtime: the voltage it held and whether its valves were closed).
        volts = _joint_value(msg.effort, msg.name, topics.PUMP_MOTOR)
        hold = _joint_value(msg.effort, msg.name, topics.VALVE_HOLD)
        if not (math.isfinite(volts) and math.isfinite(hold)):
            return  # malformed: the sample falls back to the command (counted as applied_missing)
        self._run(self.sync.add_applied(_stamp_ns(msg.header.stamp), volts, hold >= 0.5, time.monotonic()))

    def _on_poll(self) -> None:
        self._run(self.sync.poll(time.monotonic()))

    # ---- processing ---------------------------------------------------------------------------------
    def _run(self, actions: Sequence[Process | Republish]) -> None:
        for a in actions:
            if isinstance(a, Republish):
                cached = self._cache.get(a.stamp_ns)
                if cached is not None:
                    self._republished += 1
                    self._send(cached)
                    self._finish_pending()  # the isolation of the sample may still be to do
                    self._resend_isolation(a.stamp_ns)
            else:
                self._process(a)

    def _process(self, a: Process) -> None:
        sup = self.supervisor
        # A stream that does not start with the plant finds the piston anywhere: it starts from the reading. In
        # lockstep the stamps are sim time, so only a stream starting at sim time 0 (the plant's start) takes the
        # known start-up position; a node started beside a running lockstep graph, or fed a recording that starts
        # in mid-motion (`eha play`), starts from the reading as `eha tune` does (tuning.sweep.segment_start). In
        # realtime (wall-clock stamps) the first stream is taken as the start with the plant (the configured
        # `initial.position_source`), a restart (a stalled observer, a time jump) as mid-run.
        if self._lockstep:
            mid_run = a.initialise and a.stamp_ns != 0
        else:
            mid_run = a.initialise and self.sync.counters.restarts > 0
        self._finish_pending()  # the previous sample's online-estimate and bank step, if it is still to do
        out = self.fdi.begin(a.y, a.valid, a.voltage, a.initialise, a.hold, from_sensor=mid_run)
        self._failures, self._init_skipped, self._last_failure = sup.failures, sup.init_skipped, sup.last_failure
        if out.failure is not None:
            self.get_logger().error(
                f"observer failed at sample {a.k}: {out.failure}; re-initialised from this sample's measurements, "
                "estimate withheld from the feedback until the new calibration is over"
            )
        est = out.estimate
        if est is None:
            return
        self._processed += 1
        self._last = est
        self._flag = out.flag
        self._nis.add(est.nis, est.dof)
        if not out.estimate_usable:
            self._withheld += 1
        if a.catch_up:  # realtime: a later sample is in already, nothing downstream could use these outputs
            iso = self.fdi.complete()
            if iso is not None:
                self._note_isolated(a.stamp_ns, iso)
            return
        msgs = self._messages(a.stamp_ns, est, self._flag, out.estimate_usable)
        self._cache[a.stamp_ns] = msgs
        while len(self._cache) > CACHE:
            self._cache.popitem(last=False)
        self._send(msgs)
        self._last_stamp_ns = a.stamp_ns
        # The online estimate and the bank act on the next sample only: their step comes after the estimate is
        # out, so the switch and the controller do not wait for it. In the composed layout it runs when the
        # ring's messages are delivered (the bus's deferred work: the command is out by then), else right away.
        self._pending_stamp = a.stamp_ns
        if self._defer is None:
            self._finish_pending()
        elif not self._deferred:
            self._deferred = True  # one entry at a time: the next sample's step finishes this one anyway
            self._defer(self._run_deferred)

    def set_deferral(self, defer: Callable[[Callable[[], None]], None] | None) -> None:
        """Where the online-estimate and bank step of a published sample runs: `defer(fn)` calls fn once the
        messages queued before it are delivered (eha_bringup.graph.intra_process.IntraProcessBus.defer); None:
        right after the sample's outputs are published. Either way before the next sample's step."""
        self._defer = defer

    def _run_deferred(self) -> None:
        self._deferred = False
        self._finish_pending()

    def _finish_pending(self) -> None:
        """The online-estimate and bank step of the last published sample (IsolatingObserver.complete), and its
        isolation outputs; nothing when it is done already."""
        if not self.fdi.pending:
            return
        iso = self.fdi.complete()
        if iso is not None:
            self._publish_isolation(self._pending_stamp, iso)

    def _messages(
        self, stamp_ns: int, est: Estimate, flag: bool, usable: bool = True
    ) -> tuple[JointState, JointState, JointState, Bool]:
        x = est.state
        # An unusable estimate goes out without values: "no estimate for this sample".
        position, velocity = ((float(x[1]),), (float(x[0]),)) if usable else ((), ())
        e = messages.joint_state(messages.header(stamp_ns), [topics.PISTON], position, velocity)
        pressures = (float(x[2]), float(x[3]), float(x[4]))
        pr = messages.joint_state(messages.header(stamp_ns), list(PRESSURE_NAMES), pressures)
        fault = (float(x[5]), 1.0 if flag else 0.0, float(est.nis))
        f = messages.joint_state(messages.header(stamp_ns), list(FAULT_NAMES), fault)
        return e, pr, f, messages.boolean(bool(flag))

    def _send(self, msgs: tuple[JointState, JointState, JointState, Bool]) -> None:
        # What the switch waits for first (estimate, then the fault estimate with the flag), the evaluation-only
        # pressures and the Bool flag after: in another process the switch starts while these go out.
        self._pub_estimate.publish(msgs[0])
        self._pub_fault.publish(msgs[2])
        self._pub_pressures.publish(msgs[1])
        self._pub_flag.publish(msgs[3])

    # ---- diagnostics --------------------------------------------------------------------------------
    def diagnostics(self) -> tuple[bytes, str, dict[str, str]]:
        """(level, message, key/values) of the current status."""
        ex = self.observer.exclusions
        c = self.sync.counters
        bad_total = ex.total_bad + c.dropouts + c.predict_only + c.commands_missing + self._failures
        recent_bad = bad_total > self._last_diag_bad
        self._last_diag_bad = bad_total
        kappa = self.detector.config.kappa
        lo, hi = self._nis.band()
        mean = self._nis.mean()
        est = self._last
        d = est.sensor_fault if est is not None else math.nan
        silent = self.inputs.silent(time.monotonic()) if self._processed else []
        publishers = [self.input_guard.publisher_count(t) for t in INPUT_TOPICS]
        values = {
            "sensor_fault [m]": f"{d:.6g}",
            "kappa [m]": f"{kappa:.6g}",
            "fault_flag": str(self._flag).lower(),
            "nis": f"{est.nis:.4g}" if est is not None else "nan",
            "nis_mean": f"{mean:.4g}",
            "nis_band_999": f"[{lo:.4g}, {hi:.4g}]",
            "nis_samples": str(self._nis.count),
            "calibrating": str(est.calibrating if est is not None else True).lower(),
            "position [m]": f"{est.position:.6g}" if est is not None else "nan",
            "samples_processed": str(self._processed),
            "predict_only_samples": str(c.predict_only),
            "catch_up_samples": str(c.catch_up),
            "dropped_parts": str(c.dropouts),
            "excluded_nonfinite [x,P1,Ph,Pr]": str(ex.nonfinite.tolist()),
            "excluded_out_of_range [x,P1,Ph,Pr]": str(ex.out_of_range.tolist()),
            "commands_missing": str(c.commands_missing),
            "applied_input_missing": str(c.applied_missing),
            "hold_samples": str(c.hold_samples),
            "commands_guarded (clamped, rejected, non-finite)": str(self._bad_commands),
            "duplicates": str(c.duplicates),
            "republished": str(self._republished),
            "stale_parts": str(c.stale),
            "restarts": str(c.restarts),
            "observer_failures": str(self._failures),
            "init_skipped": str(self._init_skipped),
            "covariance_trace_normalised": f"{self.observer.normalized_trace():.4g}" if est is not None else "nan",
            "covariance_trace_bound": f"{self.observer.config.max_covariance_trace:g}",
            "recovering": str(self.supervisor.recovering).lower(),
            "estimates_withheld": str(self._withheld),
            "silent_inputs": ",".join(silent),
            "input_stops": str(self.inputs.stops),
            "input_publishers": ",".join(str(n) for n in publishers),
        }
        if self.supervisor.recovering:
            return (
                DiagnosticStatus.ERROR,
                f"observer re-initialised ({self._last_failure}): estimate withheld until re-calibrated",
                values,
            )
        if max(publishers) > 1:
            return DiagnosticStatus.ERROR, "several publishers on an input topic: samples from several sources", values
        if self._flag:
            return (
                DiagnosticStatus.ERROR,
                f"position sensor fault: |d^s| = {abs(d):.4g} m > kappa = {kappa:.4g} m",
                values,
            )
        if self._failures and recent_bad:
            return DiagnosticStatus.ERROR, f"observer re-initialised: {self._last_failure}", values
        if est is None:
            return DiagnosticStatus.WARN, "waiting for sensor samples", values
        if est.calibrating:
            return DiagnosticStatus.WARN, "calibrating: position sensor assumed healthy", values
        if self._nis.count >= 10 and not lo <= mean <= hi:
            return (
                DiagnosticStatus.WARN,
                f"filter inconsistent: mean NIS {mean:.3g} outside [{lo:.3g}, {hi:.3g}]",
                values,
            )
        if silent:
            return DiagnosticStatus.WARN, f"inputs silent for > {self.inputs.timeout:g} s: {', '.join(silent)}", values
        if recent_bad:
            return DiagnosticStatus.WARN, "samples excluded, dropped or predicted over since the last report", values
        return DiagnosticStatus.OK, f"ok: d^s = {d:.4g} m", values

    def _publish_diagnostics(self) -> None:
        level, message, values = self.diagnostics()
        status = DiagnosticStatus()
        status.level = level
        status.name = f"{self.get_name()}: EKBUIO sensor-fault observer"
        status.hardware_id = HARDWARE_ID
        status.message = message
        status.values = messages.key_values(values)
        status.values.append(matched_subscriptions(self))
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [status, self.input_guard.status(), self._isolation_status(), self._model_status()]
        self._pub_diag.publish(arr)
        self._publish_model_parameters()

    # ---- online effective-parameter estimate (eha_observer.adaptation) ------------------------------
    def model_diagnostics(self) -> tuple[bytes, str, dict[str, str]]:
        """(level, message, key/values) of the online parameter estimate: factor, std, effective values."""
        ad = self.adapter
        if ad is None:
            return DiagnosticStatus.OK, "online parameter estimate off (nominal model)", {"enabled": "false"}
        values: dict[str, str] = {"enabled": "true", "updates": str(ad.updates), "frozen_samples": str(ad.frozen)}
        factors, std = ad.factors, ad.std
        for j, name in enumerate(ad.names):
            values[f"{name}.factor"] = f"{factors[j]:.4g}"
            values[f"{name}.std"] = f"{std[j]:.3g}"
        for pname, v in ad.effective_values().items():
            values[f"effective.{pname}"] = f"{v:.5g}"
        lo, hi = ad.config.factor_min, ad.config.factor_max
        at_bound = [n for j, n in enumerate(ad.names) if factors[j] <= lo or factors[j] >= hi]
        if at_bound:
            return DiagnosticStatus.WARN, f"factor at its plausible bound: {', '.join(at_bound)}", values
        msg = ", ".join(f"{n} x{factors[j]:.3f}" for j, n in enumerate(ad.names))
        return DiagnosticStatus.OK, f"effective model: {msg}", values

    def _model_status(self) -> DiagnosticStatus:
        level, message, values = self.model_diagnostics()
        st = DiagnosticStatus()
        st.level = level
        st.name = f"{self.get_name()}: online model-parameter estimate"
        st.hardware_id = HARDWARE_ID
        st.message = message
        st.values = messages.key_values(values)
        return st

    def _publish_model_parameters(self) -> None:
        """MODEL_PARAMETERS (module constant): the factors, their std and effective values."""
        ad = self.adapter
        if ad is None or self._last_stamp_ns == 0:
            return
        from eha_observer.adaptation import GROUPS

        eff = ad.effective_values()
        m = messages.joint_state(
            messages.header(self._last_stamp_ns),
            list(ad.names),
            [float(v) for v in ad.factors],
            [float(v) for v in ad.std],
            [eff[GROUPS[n][0]] for n in ad.names],
        )
        self._pub_model.publish(m)

    # ---- sensor-fault isolation (eha_observer.isolation) --------------------------------------------
    def _init_isolation(self, values: Mapping[str, Any]) -> None:
        self.isolator = SensorIsolator(IsolationConfig.from_params(values))
        self.adapter = make_adapter(AdaptationConfig.from_params(values), self.observer)
        self.fdi = IsolatingObserver(self.supervisor, self.isolator, self.adapter)
        self._last_stamp_ns = 0
        self._pending_stamp = 0  # stamp of the sample whose online-estimate and bank step is pending
        self._defer: Callable[[Callable[[], None]], None] | None = None
        self._deferred = False  # a deferred step is queued
        self._iso_cache: OrderedDict[int, JointState] = OrderedDict()
        self._isolated_names: str | None = None  # last value on ISOLATED_SENSORS (None: nothing sent yet)
        self._isolated_since: dict[str, float] = {}  # sensor -> sample time s of its isolation
        self._pub_isolated = self.create_publisher(String, topics.ISOLATED_SENSORS, topics.LATCHED_QOS)

    def _publish_isolation(self, stamp_ns: int, iso: IsolationOutput) -> None:
        """ISOLATION every sample (cached for re-publishing) and ISOLATED_SENSORS when the set changes."""
        m = messages.joint_state(
            messages.header(stamp_ns),
            list(topics.ISOLATION_NAMES),
            [1.0 if b else 0.0 for b in iso.isolated],
            [float(v) for v in iso.residual],
            [float(v) for v in iso.statistic],
        )
        self._iso_cache[stamp_ns] = m
        while len(self._iso_cache) > CACHE:
            self._iso_cache.popitem(last=False)
        self._pub_isolation.publish(m)
        self._note_isolated(stamp_ns, iso)

    def _note_isolated(self, stamp_ns: int, iso: IsolationOutput) -> None:
        """ISOLATED_SENSORS (latched) and the log when the isolated set changes at sample `stamp_ns`."""
        names = ",".join(iso.names)
        for n in iso.names:
            self._isolated_since.setdefault(n, stamp_ns / 1e9)
        for n in list(self._isolated_since):
            if n not in iso.names:
                del self._isolated_since[n]
        if names != self._isolated_names:
            self._isolated_names = names
            self._pub_isolated.publish(String(data=names))
            if iso.newly:
                self.get_logger().error(
                    f"sensor(s) {', '.join(topics.ISOLATION_NAMES[r] for r in iso.newly)} isolated at "
                    f"t = {stamp_ns / 1e9:.3f} s; the observer ignores them from the next sample on"
                )

    def _resend_isolation(self, stamp_ns: int) -> None:
        cached = self._iso_cache.get(stamp_ns)
        if cached is not None:
            self._pub_isolation.publish(cached)

    def isolation_diagnostics(self) -> tuple[bytes, str, dict[str, str]]:
        """(level, message, key/values) of the isolation: per sensor isolated, why, residual, statistic, threshold."""
        iso = self.fdi.last
        cfg = self.isolator.config
        kappa = self.detector.config.kappa
        values: dict[str, str] = {
            "enabled": str(cfg.enabled).lower(),
            "isolated_sensors": ",".join(iso.names) if iso is not None else "",
            "bank_member_failures": str(self.isolator.member_failures),
        }
        for i, name in enumerate(topics.ISOLATION_NAMES):
            unit = "m" if i == 0 else "sigma"
            values[f"{name}.isolated"] = str(bool(iso.isolated[i])).lower() if iso is not None else "false"
            values[f"{name}.reason"] = REASON_NAMES[int(iso.reason[i])] if iso is not None else ""
            values[f"{name}.residual [{unit}]"] = f"{iso.residual[i]:.4g}" if iso is not None else "nan"
            values[f"{name}.statistic / threshold"] = f"{iso.statistic[i]:.4g}" if iso is not None else "nan"
            values[f"{name}.threshold"] = (
                f"kappa = {kappa:g} m"
                if i == 0
                else f"h = {cfg.mean_threshold:g} (mean), {cfg.variance_threshold:g} (variance)"
            )
            if name in self._isolated_since:
                values[f"{name}.isolated_since [s]"] = f"{self._isolated_since[name]:.3f}"
        if iso is not None and iso.isolated.any():
            what = ", ".join(
                f"{n} ({REASON_NAMES[int(iso.reason[i])]})"
                for i, n in enumerate(topics.ISOLATION_NAMES)
                if iso.isolated[i]
            )
            return DiagnosticStatus.ERROR, f"sensor fault isolated: {what}", values
        if iso is None:
            return DiagnosticStatus.WARN, "waiting for sensor samples", values
        return DiagnosticStatus.OK, "no sensor isolated", values

    def _isolation_status(self) -> DiagnosticStatus:
        level, message, values = self.isolation_diagnostics()
        st = DiagnosticStatus()
        st.level = level
        st.name = f"{self.get_name()}: sensor-fault isolation (bank of EKBUIOs, GOS)"
        st.hardware_id = HARDWARE_ID
        st.message = message
        st.values = messages.key_values(values)
        return st


def main(args: Sequence[str] | None = None) -> int:
    """Entry point `observer` (ros2 run eha_observer observer --ros-args --params-file ...)."""
    return spin_node(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
