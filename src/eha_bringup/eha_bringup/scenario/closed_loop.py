"""In-process closed loop (`eha run --no-ros`): the same cores as the four nodes, called in the same
order with the same float64 values, without ROS.

Per sample k (docs/architecture.md):

    sample_k   = plant.measure(k)                         # sensors at t_k (noise, faults)
    estimate_k = observer.step(y_k, valid_k, u_{k-1})     # EKBUIO predict k-1 -> k, update with y_k
    flag_k     = detector.update(d^s_k)
    isolated_k = isolator.step(...)                       # the bank blind to one pressure sensor each
    feedback_k = switch.select(y_pos_k, x^_pos_k, flag_k)  # the flag switch
    u_k        = controller.step(r(t_k), feedback_k)
    plant.step(u_k)                                       # ZOH over [t_k, t_{k+1}]

The last sample is k = N with t_N = duration; its command is computed (and logged) but not applied,
exactly as the graph's plant stops stepping at `stop_time`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_bringup.scenario.definition import Scenario
from eha_bringup.scenario.metrics import RunSeries

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LoopLog:
    """Per-sample log of an in-process run; arrays of shape (n,) unless stated."""

    t: FloatArray  # s
    truth: FloatArray  # (n, 5) [m/s, m, Pa, Pa, Pa]
    measured: FloatArray  # (n, 4) [m, Pa, Pa, Pa], NaN where dropped
    valid: npt.NDArray[np.bool_]  # (n, 4)
    injected_fault: FloatArray  # m
    estimate: FloatArray  # (n, 6) observer state [v, x, P1, Ph, Pr, d^s]
    flag: npt.NDArray[np.bool_]
    feedback: FloatArray  # m, NaN where the switch forwarded nothing
    source: tuple[str, ...]
    reference: FloatArray  # m
    command: FloatArray  # V
    stroke: float
    wall_time_s: float
    isolated: npt.NDArray[np.bool_] | None = None  # (n, 4) sensors isolated [position, P1, Ph, Pr]
    fault_windows: tuple[tuple[str, float, float], ...] = ()  # (sensor, start s, end s) of every injected fault
    isolation_statistic: FloatArray | None = None  # (n, 4) isolation test statistic / threshold (>= 1: alarm)

    def series(self) -> RunSeries:
        return RunSeries(
            t=self.t,
            reference=self.reference,
            position=self.truth[:, 1],
            sensor=self.measured[:, 0],
            feedback=self.feedback,
            estimate=self.estimate[:, 1],
            fault_estimate=self.estimate[:, 5],
            flag=self.flag,
            command=self.command,
            injected_fault=self.injected_fault,
            stroke=self.stroke,
            isolated=self.isolated,
            fault_windows=self.fault_windows,
        )


class ClosedLoop:
    """The four cores of one scenario variant, built from the nodes' validated parameter mappings."""

    def __init__(self, params: Mapping[str, Mapping[str, Any]]) -> None:
        from eha_belbic.config import SCHEMA as CONTROLLER_SCHEMA
        from eha_belbic.controller import PositionController
        from eha_belbic.references import build_reference, reference_section
        from eha_common.command_guard import CommandGuard
        from eha_ftc_switch.config import SCHEMA as SWITCH_SCHEMA
        from eha_ftc_switch.config import SwitchConfig
        from eha_ftc_switch.switch import FlagSwitch
        from eha_observer.adaptation import AdaptationConfig
        from eha_observer.config import SCHEMA as OBSERVER_SCHEMA
        from eha_observer.config import build_config, load_plant_params, plant_command_policy
        from eha_observer.detector import FaultDetector
        from eha_observer.ekbuio import Ekbuio
        from eha_observer.isolation import IsolatingObserver, IsolationConfig, SensorIsolator, make_adapter
        from eha_observer.supervisor import SupervisedObserver
        from eha_plant_sim import plant_schema
        from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

        schema, filled = plant_schema.prepare(dict(params["plant_sim"]))
        plant_values = schema.validate(filled)
        self.plant = PlantSimulator(SimulatorConfig.from_values(plant_values))
        obs_values = OBSERVER_SCHEMA.validate(params["observer"])
        cfg, dcfg = build_config(obs_values)
        plant_file = str(obs_values["plant_params_file"])
        observer_plant = load_plant_params(plant_file, cfg.sample_period)
        self.observer = Ekbuio(cfg, observer_plant)
        # The observer node filters the commands it hears with the plant's guard: the same here.
        self.observer_guard = CommandGuard(observer_plant.command_limit, plant_command_policy(plant_file))
        self.detector = FaultDetector(dcfg)
        # The observer node's failure handling (reset from the measurements, estimate withheld while recovering).
        self.supervised = SupervisedObserver(self.observer, self.detector)
        # The node's sensor isolation (bank of EKBUIOs, eha_observer.isolation) after the observer's step.
        # The online effective-parameter estimate (eha_observer.adaptation) between the main observer and the bank.
        adapter = make_adapter(AdaptationConfig.from_params(obs_values), self.observer)
        self.fdi = IsolatingObserver(self.supervised, SensorIsolator(IsolationConfig.from_params(obs_values)), adapter)
        self.switch = FlagSwitch(SwitchConfig.from_params(SWITCH_SCHEMA.validate(params["ftc_switch"])))
        ctl_values = CONTROLLER_SCHEMA.validate(params["controller"])
        self.controller = PositionController.from_params(ctl_values)
        self.reference = build_reference(reference_section(ctl_values))
        self.stop_time = float(plant_values["stop_time"])
        self.stroke = self.plant.config.plant.stroke

    def run(self, duration: float) -> LoopLog:
        """Run samples 0..N, t_N = duration (s)."""
        plant, fdi, sw, ctl = self.plant, self.fdi, self.switch, self.controller
        n_steps = round(duration / plant.dt)
        n = n_steps + 1
        t = np.empty(n)
        truth = np.empty((n, 5))
        measured = np.empty((n, 4))
        valid = np.empty((n, 4), dtype=bool)
        injected = np.empty(n)
        est = np.full((n, 6), np.nan)
        flag = np.zeros(n, dtype=bool)
        feedback = np.full(n, np.nan)
        reference = np.empty(n)
        command = np.empty(n)
        isolated = np.zeros((n, 4), dtype=bool)
        iso_stat = np.full((n, 4), np.nan)
        source: list[str] = []
        u_prev = 0.0
        start = time.perf_counter()
        for k in range(n):
            s = plant.measure(k)
            y = np.array([s.position, s.p1, s.p_head, s.p_rod])
            t[k] = s.t
            truth[k] = s.truth
            measured[k] = np.where(s.valid, y, np.nan)
            valid[k] = s.valid
            injected[k] = s.position_fault
            o, iso = fdi.process(y, np.array(s.valid), u_prev)
            e = o.estimate
            if e is not None:
                est[k] = e.state
                flag[k] = o.flag
            if iso is not None:
                isolated[k] = iso.isolated
                iso_stat[k] = iso.statistic
            usable = e is not None and o.estimate_usable
            sel = sw.select(
                s.position if s.valid[0] else None,
                e.position if usable and e is not None else None,
                bool(flag[k]) if e is not None else None,
                estimate_velocity=e.velocity if usable and e is not None else None,
            )
            source.append(str(sel.source.value))
            fb = sel.position if sel.position is not None and math.isfinite(sel.position) else math.nan
            feedback[k] = fb
            r = self.reference.value(s.t)
            reference[k] = r
            out = ctl.step(r, fb)
            command[k] = out.command
            if k < n_steps:
                plant.step(out.command)
            u_prev, _ = self.observer_guard.filter(out.command)
        wall = time.perf_counter() - start
        return LoopLog(
            t,
            truth,
            measured,
            valid,
            injected,
            est,
            flag,
            feedback,
            tuple(source),
            reference,
            command,
            self.stroke,
            wall,
            isolated,
            tuple((f.sensor, f.start, f.end) for f in plant.faults),
            iso_stat,
        )


def run_inprocess(
    scenario: Scenario,
    variant: str,
    *,
    duration: float | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> LoopLog:
    """Run one scenario variant with the cores only (no ROS)."""
    from eha_bringup.scenario.definition import inprocess_params

    params, seconds = inprocess_params(scenario, variant, duration, overrides)
    return ClosedLoop(params).run(seconds)
