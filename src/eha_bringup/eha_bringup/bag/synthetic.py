"""Bags of in-process closed-loop runs (plant core + observer core) with the graph's topic, type and QoS contract.

For tests, `eha bench tune` and demonstrations until `eha run` records whole graphs. The closed loop is the
observer's test bench (eha_observer.testbench: plant simulator with seeded sensors and fault injector, P
position controller with velocity feed-forward); the observer node's core stack as configured (EKBUIO and
detector, online estimate, isolation bank: eha_observer.isolation.IsolatingObserver) then runs over the
recorded samples exactly as the observer node does in lockstep. Sample k is written in the
lockstep order of docs/architecture.md, each message stamped t_k = k dt (sim time) or t0 + k dt:

    /clock, /eha/sensors/position, p1, p_head, p_rod (unless dropped), /eha/truth/state,
    /eha/observer/estimate, pressures, sensor_fault, fault_flag, model_parameters (every diagnostics period,
    with the online estimate on), /eha/controller/reference, /eha/command

with the offered QoS of the real publishers (sensors best effort keep-last 5, /clock best effort, flag
transient local, the rest reliable) and log time = `log_start_ns` + k dt + 1 us per message of the step
(a recorder's receive times). Messages are CDR-encoded by eha_bringup.bag.cdr (equal to rosbags' serializer,
tested) and written with the recorder's writer (eha_bringup.bag.writer: MCAP, rosbag2 metadata v9).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_bringup.bag import cdr
from eha_bringup.bag import writer as bag_writer
from eha_common import topics
from eha_plant_sim.faults import FaultSpec

FloatArray = npt.NDArray[np.float64]

_PRESSURE_FRAMES = ("eha_p1", "eha_p_head", "eha_p_rod")
_FAULT_NAMES = ("sensor_fault", "fault_flag", "nis")
_PRESSURE_NAMES = ("p1", "p_head", "p_rod")


@dataclass(frozen=True)
class SyntheticBag:
    """What was written: the bag and the arrays it came from (one row per sample)."""

    path: Path
    t: FloatArray  # (n,) s
    measured: FloatArray  # (n, 4) NaN where dropped
    valid: npt.NDArray[np.bool_]  # (n, 4) published
    voltage: FloatArray  # (n,) command of sample k
    truth_fault: FloatArray  # (n,) injected position fault, m
    fault_estimate: FloatArray  # (n,) d^s of the observer's stack over these samples, m (NaN: no observer outputs)
    flags: npt.NDArray[np.bool_]  # (n,) detector flags (observer.yaml detector settings; False: no observer outputs)
    messages: int


def _qos(profile: Any) -> list[Any]:
    from eha_bringup.bag.qos import to_rosbags_qos

    return [to_rosbags_qos(profile)]


@dataclass(frozen=True)
class _ObserverOutputs:
    """What the observer node publishes for each sample of a run: X_(k|k) (n, 6), NIS (n,), the flag (n,)."""

    config: Any  # ObserverConfig
    state: FloatArray
    nis: FloatArray
    flag: npt.NDArray[np.bool_]
    # /eha/observer/model_parameters every `every` samples (the diagnostics period): names, and per sample
    # (n, len(names)) factor, std and effective value (NaN where not published); no names: the estimate is off
    factor_names: tuple[str, ...] = ()
    factors: FloatArray | None = None
    factor_std: FloatArray | None = None
    effective: FloatArray | None = None

    @property
    def sensor_fault(self) -> FloatArray:
        out: FloatArray = self.state[:, 5]
        return out


def _observer_outputs(run: Any, overrides: Mapping[str, Any] | None) -> _ObserverOutputs:
    """The observer node's core stack as configured (config/observer.yaml + overrides: EKBUIO and detector,
    online estimate, isolation bank; eha_observer.isolation.IsolatingObserver) over the run's samples, fed
    as the node feeds it in lockstep (the command of k-1, one stream from the plant's start)."""
    from eha_observer.adaptation import GROUPS, AdaptationConfig
    from eha_observer.config import DetectorConfig, ObserverConfig, load_params
    from eha_observer.detector import FaultDetector
    from eha_observer.ekbuio import make_observer
    from eha_observer.isolation import IsolatingObserver, IsolationConfig, SensorIsolator, make_adapter
    from eha_observer.supervisor import SupervisedObserver

    values = load_params(dict(overrides or {}))
    cfg = ObserverConfig.from_params(values)
    obs = make_observer(cfg)
    fdi = IsolatingObserver(
        SupervisedObserver(obs, FaultDetector(DetectorConfig.from_params(values))),
        SensorIsolator(IsolationConfig.from_params(values)),
        make_adapter(AdaptationConfig.from_params(values), obs),
    )
    n = run.t.shape[0]
    state = np.full((n, 6), np.nan)
    nis = np.full(n, np.nan)
    flag = np.zeros(n, dtype=np.bool_)
    adapter = fdi.adapter
    names = adapter.names if adapter is not None else ()
    factors, std, effective = (np.full((n, len(names)), np.nan) for _ in range(3))
    every = max(1, round(float(values["diagnostics_period"]) / cfg.sample_period))
    for k in range(n):
        out, _iso = fdi.process(run.measured[k], run.valid[k], float(run.u_prev[k]), initialise=k == 0)
        if out.estimate is not None:
            state[k] = out.estimate.state
            nis[k] = out.estimate.nis
            flag[k] = out.flag
        if adapter is not None and k % every == 0:
            eff = adapter.effective_values()
            factors[k], std[k] = adapter.factors, adapter.std
            effective[k] = [eff[GROUPS[nm][0]] for nm in names]
    if adapter is None:
        return _ObserverOutputs(cfg, state, nis, flag)
    return _ObserverOutputs(cfg, state, nis, flag, names, factors, std, effective)


def write_closed_loop_bag(
    path: str | Path,
    *,
    trajectory: str = "sine",
    duration: float = 10.0,
    faults: Sequence[FaultSpec] = (),
    seed: int = 1,
    feedback: str | None = None,
    plant_overrides: Mapping[str, Any] | None = None,
    observer_overrides: Mapping[str, Any] | None = None,
    clock: bool = True,
    truth: bool = True,
    observer_outputs: bool = True,
    omit_topics: Sequence[str] = (),
    stamp_offset_ns: int = 0,
    log_start_ns: int = 1_700_000_000 * 1_000_000_000,
) -> SyntheticBag:
    """Simulate `duration` s of `trajectory` with `faults` and write the run as a bag at `path` (new directory).

    feedback : 'sensor' or 'truth' (default: 'truth' when faults are given, the loop a working FTC gives,
        so the trajectory stays the seed's shape; 'sensor' otherwise).
    observer_overrides : observer parameters (config/observer.yaml names) of the observer outputs written.
    omit_topics : topics not to write (e.g. the truth of a "hardware" recording).
    stamp_offset_ns : added to every header stamp (t0 of a realtime run); 0 = sim time k dt.
    """
    from rosbags.typesys import Stores, get_typestore

    from eha_observer.testbench import simulate
    from eha_plant_sim.simulator import SimulatorConfig

    fb = feedback if feedback is not None else ("truth" if faults else "sensor")
    run = simulate(
        trajectory, duration, faults=list(faults), seed=seed, feedback=fb, overrides=dict(plant_overrides or {})
    )
    if observer_outputs:
        est = _observer_outputs(run, observer_overrides)
    else:  # nothing of the observer is written: its stack is not run (a long bag of `eha bench tune`)
        from eha_observer.config import ObserverConfig

        n = run.t.shape[0]
        est = _ObserverOutputs(
            ObserverConfig.from_config(dict(observer_overrides or {})),
            np.full((n, 6), np.nan),
            np.full(n, np.nan),
            np.zeros(n, dtype=np.bool_),
        )
    flags = est.flag
    ocfg = est.config
    dt_ns = round(ocfg.sample_period * 1e9)
    skip = set(omit_topics)
    if not truth:
        skip.add(topics.TRUTH)
    if not observer_outputs:
        skip.update({topics.ESTIMATE, topics.ESTIMATE_PRESSURES, topics.FAULT_ESTIMATE, topics.FAULT_FLAG})
        skip.add(topics.MODEL_PARAMETERS)
    if not clock:
        skip.add(topics.CLOCK)

    store = get_typestore(Stores.ROS2_JAZZY)
    writer = bag_writer.open_writer(path)
    conns: dict[str, Any] = {}

    def conn(topic: str, msgtype: str, qos: Any) -> Any:
        if topic in skip:
            return None
        msgdef, _ = store.generate_msgdef(msgtype, ros_version=2)
        conns[topic] = writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=store.hash_rihs01(msgtype), offered_qos_profiles=_qos(qos)
        )
        return conns[topic]

    c_clock = conn(topics.CLOCK, cdr.CLOCK, topics.CLOCK_QOS)
    c_pos = conn(topics.POSITION, cdr.JOINT_STATE, topics.SENSOR_QOS)
    c_press = [conn(t, cdr.FLUID_PRESSURE, topics.SENSOR_QOS) for t in topics.PRESSURES]
    c_truth = conn(topics.TRUTH, cdr.JOINT_STATE, topics.RELIABLE_QOS)
    c_est = conn(topics.ESTIMATE, cdr.JOINT_STATE, topics.RELIABLE_QOS)
    c_estp = conn(topics.ESTIMATE_PRESSURES, cdr.JOINT_STATE, topics.RELIABLE_QOS)
    c_fault = conn(topics.FAULT_ESTIMATE, cdr.JOINT_STATE, topics.RELIABLE_QOS)
    c_flag = conn(topics.FAULT_FLAG, cdr.BOOL, topics.LATCHED_QOS)
    c_model = conn(topics.MODEL_PARAMETERS, cdr.JOINT_STATE, topics.RELIABLE_QOS) if est.factor_names else None
    c_ref = conn(topics.REFERENCE, cdr.JOINT_STATE, topics.RELIABLE_QOS)
    c_cmd = conn(topics.COMMAND, cdr.JOINT_STATE, topics.RELIABLE_QOS)
    noise = SimulatorConfig.from_config(dict(plant_overrides or {})).noise.variances()
    variances = [float(v) for v in noise[1:]]
    count = 0
    write = writer.write
    try:
        for k in range(run.t.shape[0]):
            stamp = stamp_offset_ns + k * dt_ns
            log = log_start_ns + k * dt_ns
            out: list[tuple[Any, bytes]] = []
            if c_clock is not None:
                out.append((c_clock, cdr.encode_clock(stamp)))
            if c_pos is not None and run.valid[k, 0]:
                out.append((c_pos, cdr.encode_joint_state(stamp, [topics.PISTON], [float(run.measured[k, 0])])))
            for i, c in enumerate(c_press):
                if c is not None and run.valid[k, i + 1]:
                    out.append(
                        (
                            c,
                            cdr.encode_fluid_pressure(
                                stamp, float(run.measured[k, i + 1]), variances[i], _PRESSURE_FRAMES[i]
                            ),
                        )
                    )
            if c_truth is not None:
                values = [*(float(v) for v in run.truth[k]), float(run.fault[k])]
                out.append((c_truth, cdr.encode_joint_state(stamp, topics.TRUTH_NAMES, values)))
            x = est.state[k]
            if c_est is not None:
                out.append((c_est, cdr.encode_joint_state(stamp, [topics.PISTON], [float(x[1])], [float(x[0])])))
            if c_estp is not None:
                out.append((c_estp, cdr.encode_joint_state(stamp, _PRESSURE_NAMES, [float(v) for v in x[2:5]])))
            if c_fault is not None:
                vals = [float(x[5]), 1.0 if flags[k] else 0.0, float(est.nis[k])]
                out.append((c_fault, cdr.encode_joint_state(stamp, _FAULT_NAMES, vals)))
            if c_flag is not None:
                out.append((c_flag, cdr.encode_bool(bool(flags[k]))))
            if c_model is not None and est.factors is not None and np.isfinite(est.factors[k]).all():
                assert est.factor_std is not None and est.effective is not None
                f, sd, eff = est.factors[k].tolist(), est.factor_std[k].tolist(), est.effective[k].tolist()
                data = cdr.encode_joint_state(stamp, est.factor_names, f, sd, eff)
                out.append((c_model, data))
            if c_ref is not None:
                out.append((c_ref, cdr.encode_joint_state(stamp, [topics.PISTON], [float(run.reference[k])])))
            if c_cmd is not None:
                out.append((c_cmd, cdr.encode_joint_state(stamp, [topics.PUMP_MOTOR], effort=[float(run.voltage[k])])))
            for j, (c, data) in enumerate(out):
                write(c, log + 1000 * j, data)
            count += len(out)
        writer.set_custom_data("eha.synthetic", f"trajectory={trajectory} duration={duration} seed={seed}")
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return SyntheticBag(
        Path(path), run.t, run.measured, run.valid, run.voltage, run.fault, est.sensor_fault, flags, count
    )


@dataclass(frozen=True)
class TopicSpec:
    """A topic of a hand-made bag: name, type and the QoS profile its publisher offered."""

    name: str
    msgtype: str
    qos: Any  # rclpy QoSProfile (eha_common.topics profiles)


def write_bag(
    path: str | Path, specs: Sequence[TopicSpec], messages: Sequence[tuple[str, int, bytes]], zstd: bool = False
) -> int:
    """A bag of pre-encoded messages (topic, log time ns, CDR bytes), written as given; returns the count.

    zstd : zstd-compressed MCAP chunks (what `ros2 bag record` writes by default) instead of uncompressed ones.
    """
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    if zstd:
        writer = Writer(Path(path), version=bag_writer.STORAGE_VERSION, storage_plugin=StoragePlugin.MCAP)
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.open()
    else:
        writer = bag_writer.open_writer(path)
    try:
        conns = {}
        for s in specs:
            msgdef, _ = store.generate_msgdef(s.msgtype, ros_version=2)
            conns[s.name] = writer.add_connection(
                s.name, s.msgtype, msgdef=msgdef, rihs01=store.hash_rihs01(s.msgtype), offered_qos_profiles=_qos(s.qos)
            )
        for topic, log, data in messages:
            writer.write(conns[topic], int(log), data)
        writer.close()
    except BaseException:
        writer.abort()
        raise
    return len(messages)
