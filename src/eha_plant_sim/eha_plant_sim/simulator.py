"""The plant simulator core: integrator + state + sensors + faults, one sample period at a time.

Both the `plant_sim` node and the in-process runner drive this class in the same order, so the same
configuration and seed give the same numbers:

    sim = PlantSimulator(SimulatorConfig.from_config())
    for k in range(n):
        sample = sim.measure(k)          # sample k at t_k = k dt: measured [x, P1, Ph, Pr], validity, truth
        u = controller(sample)           # command answering sample k
        sim.step(u)                      # integrate [t_k, t_{k+1}] with u held (ZOH), k -> k + 1

Random streams: `np.random.SeedSequence(seed).spawn(2)` gives the sensor-noise generator (first child;
one standard_normal(4) per sample, eha_plant_sim.sensors) and the noise-burst generator (second child,
eha_plant_sim.faults). `measure` draws once per sample index (a repeated call returns the cached sample)
and `step` measures the current sample first if nobody did, so sample k always consumes the same draws.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_common.errors import InvalidCommandError, ParameterError
from eha_common.schema import default_params
from eha_plant_sim import model, plant_schema
from eha_plant_sim.config import PlantParams, model_section
from eha_plant_sim.errors import IntegrationError
from eha_plant_sim.faults import ALL_VALID, FaultInjector, FaultSpec, specs_from_params
from eha_plant_sim.integrator import mode_for, zoh_step_kernel
from eha_plant_sim.model import NX
from eha_plant_sim.sensors import CHANNELS, NCH, SensorModel, SensorNoise

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

_NO_FAULT = np.zeros(NCH)
_NO_FAULT.setflags(write=False)
_VALID = (True, True, True, True)

# Residual bounds of the computed equilibrium (f(x0) is exactly 0 up to rounding; see static_equilibrium).
_EQ_ACCEL_TOL = 1e-6  # m/s^2
_EQ_PRESSURE_RATE_TOL = 1e-3  # Pa/s


def static_equilibrium(params: PlantParams, position: float) -> FloatArray:
    """Plant state at rest at `position` (m) with 0 V commanded, shape (5,) [m/s, m, Pa, Pa, Pa].

    At 0 V the valves are in power extraction (mode_of(0) = +1: pump line -> valve 1 -> head, rod ->
    valve 3 -> tank) and the pump stands still. With v = 0 (friction eq 7 regularised: frc(0) = 0) and the
    piston inside the stroke (no end-stop force), dx/dt = 0 (eq 8 as corrected in docs/model.md) requires

        dPr/dt = 0:  Q2 = Q_v(Pr) = 0             =>  Pr = 0        (rod chamber drained to tank)
        dPh/dt = 0:  Q1 = Q_v(P1 - Ph) = 0         =>  P1 = Ph
        dP1/dt = 0:  Q_pump - Q_rel - Q1 = 0       =>  Q_rel(P1) = 0, i.e. P1 <= P_rel
        dv/dt  = 0:  A_h Ph - A_r Pr - F_load = 0  =>  Ph = F_load / A_h

    (20 kgf on A_h = 1.26e-3 m^2 gives Ph = P1 = 1.5566 bar). The residual f(x0) is checked against the
    model, so a change of the model that moves the equilibrium is caught here instead of giving a start
    transient. Raises ParameterError when no such equilibrium exists (position outside the stroke, a
    pulling load F_load < 0, or a load the relief valve cannot hold).
    """
    p = params
    if not (0.0 <= position <= p.stroke):
        raise ParameterError(
            f"parameter 'initial.position' = {position!r} m must lie in the stroke [0, {p.stroke:g}] m"
        )
    if p.load_force < 0.0:
        raise ParameterError(
            f"parameter 'model.load_force' = {p.load_force!r} N pulls the piston out: there is no static "
            "equilibrium at 0 V in power extraction (the rod chamber drains to tank)"
        )
    pr = 0.0
    ph = (p.load_force + p.area_rod * pr) / p.area_head
    if ph > p.relief_pressure:
        raise ParameterError(
            f"the load ({p.load_force:g} N) needs {ph:g} Pa in the head chamber, above the relief pressure "
            f"{p.relief_pressure:g} Pa: the piston cannot be held at rest"
        )
    x0 = np.array([0.0, float(position), ph, ph, pr], dtype=np.float64)
    r = model.f(0.0, x0, np.array([0.0, model.MODE_EXTEND]), p)
    if abs(r[0]) > _EQ_ACCEL_TOL or np.any(np.abs(r[2:]) > _EQ_PRESSURE_RATE_TOL):
        raise ParameterError(f"computed initial equilibrium {x0!r} is not at rest in the model (dx/dt = {r!r})")
    return x0


@dataclass(frozen=True)
class SimulatorConfig:
    """Everything the plant core needs, validated (build with `from_params` / `from_config`)."""

    plant: PlantParams
    sample_period: float  # s
    sample_period_ns: int  # ns, the same period exactly (stamps are k * sample_period_ns)
    substeps: int
    seed: int
    initial_position: float  # m
    noise: SensorNoise
    faults: tuple[FaultSpec, ...]
    command_policy: str  # 'clamp' | 'reject' (eha_common.command_guard)
    position_zero: float = 0.0  # m, the position sensor's zero (a gain fault scales the reading about it)

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> SimulatorConfig:
        """Build from a mapping already checked by `plant_schema.validate` (cross-checks happen here)."""
        dt = float(values["sample_period"])
        dt_ns = round(dt * 1e9)
        if abs(dt * 1e9 - dt_ns) > 1e-6:
            raise ParameterError(f"parameter 'sample_period' = {dt!r} s must be a whole number of nanoseconds")
        plant = PlantParams.from_mapping(model_section(values))
        noise = SensorNoise(
            position_std=float(values["sensors.position_std"]),
            p1_std=float(values["sensors.p1_std"]),
            p_head_std=float(values["sensors.p_head_std"]),
            p_rod_std=float(values["sensors.p_rod_std"]),
        )
        cfg = cls(
            plant=plant,
            sample_period=dt_ns * 1e-9,
            sample_period_ns=dt_ns,
            substeps=int(values["integrator.substeps"]),
            seed=int(values["seed"]),
            initial_position=float(values["initial.position"]),
            noise=noise,
            faults=specs_from_params(values),
            command_policy=str(values["command.out_of_range"]),
            position_zero=float(values.get("sensors.position_zero", 0.0)),
        )
        static_equilibrium(plant, cfg.initial_position)  # raises when the start state does not exist
        return cfg

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> SimulatorConfig:
        """Validate a complete flattened parameter set (config file names) and build."""
        return cls.from_values(plant_schema.validate(params))

    @classmethod
    def from_config(cls, overrides: Mapping[str, Any] | None = None) -> SimulatorConfig:
        """Defaults from config/plant_sim.yaml with optional flattened overrides (e.g. `faults.*`)."""
        values = default_params(plant_schema.NODE_NAME)
        values.update(overrides or {})
        return cls.from_params(values)


@dataclass(frozen=True, slots=True)
class SensorSample:
    """Sample k as the sensors deliver it, with the truth it came from (evaluation only)."""

    k: int
    t: float  # s, t_k = k dt
    position: float  # m (as published: faulty if a fault is active; meaningless where not valid)
    p1: float  # Pa
    p_head: float  # Pa
    p_rod: float  # Pa
    valid: tuple[bool, bool, bool, bool]  # published per channel [position, p1, p_head, p_rod]
    position_fault: float  # m, faulty reading - healthy noisy reading (NaN when dropped)
    fault_values: FloatArray  # shape (4,), the same difference per channel [m, Pa, Pa, Pa]
    truth: FloatArray  # shape (5,), plant state x_k [m/s, m, Pa, Pa, Pa]
    active_faults: tuple[str, ...]

    def values(self) -> FloatArray:
        """Measured [x m, P1 Pa, Ph Pa, Pr Pa], shape (4,)."""
        return np.array([self.position, self.p1, self.p_head, self.p_rod], dtype=np.float64)


@dataclass(frozen=True)
class SimulationRecord:
    """Arrays of an open-loop run (`PlantSimulator.run`), one row per sample k = 0..n-1."""

    t: FloatArray  # (n,) s
    truth: FloatArray  # (n, 5) [m/s, m, Pa, Pa, Pa] at t_k
    measured: FloatArray  # (n, 4) [m, Pa, Pa, Pa]; NaN where dropped
    valid: BoolArray  # (n, 4)
    voltage: FloatArray  # (n,) V applied over [t_k, t_k+1)
    fault: FloatArray  # (n, 4) injected fault values [m, Pa, Pa, Pa]; NaN where dropped


class PlantSimulator:
    """Sample-by-sample EHA simulation with sensors and faults (see the module docstring for the protocol)."""

    def __init__(self, config: SimulatorConfig) -> None:
        self.config = config
        self.params = config.plant
        self.dt = config.sample_period
        self.dt_ns = config.sample_period_ns
        self._p = config.plant.to_array()
        self.initial_state = static_equilibrium(config.plant, config.initial_position)
        self.initial_state.setflags(write=False)
        noise_rng, burst_rng = self._generators()
        self._sensors = SensorModel(config.noise, noise_rng)
        self._faults = FaultInjector(config.faults, burst_rng, (config.position_zero, 0.0, 0.0, 0.0))
        self._x = self.initial_state.copy()
        self._k = 0
        self._sample: SensorSample | None = None
        self._applied = (0.0, False)

    def _generators(self) -> tuple[np.random.Generator, np.random.Generator]:
        noise_seq, burst_seq = np.random.SeedSequence(self.config.seed).spawn(2)
        return np.random.default_rng(noise_seq), np.random.default_rng(burst_seq)

    def reset(self) -> None:
        """Back to sample 0: initial state, noise and fault history restarted from the seed."""
        noise_rng, burst_rng = self._generators()
        self._sensors.reset(noise_rng)
        self._faults.reset(burst_rng)
        self._x = self.initial_state.copy()
        self._k = 0
        self._sample = None
        self._applied = (0.0, False)

    @property
    def applied_input(self) -> tuple[float, bool]:
        """(voltage V, hold) applied over [t_{k-1}, t_k], the interval that ended at the current sample k.

        hold = all four valves closed (the safe state). Sample 0 has no such interval: (0.0, False).
        """
        return self._applied

    @property
    def k(self) -> int:
        """Index of the current sample (the state is x_k)."""
        return self._k

    @property
    def t(self) -> float:
        """t_k in s."""
        return self.time_of(self._k)

    @property
    def state(self) -> FloatArray:
        """Copy of x_k, shape (5,) [m/s, m, Pa, Pa, Pa]."""
        return self._x.copy()

    @property
    def faults(self) -> tuple[FaultSpec, ...]:
        return self._faults.specs

    @property
    def noise(self) -> SensorNoise:
        return self._sensors.noise

    def time_of(self, k: int) -> float:
        """t_k = k dt in s, the double nearest to the exact k * sample_period_ns ns."""
        return (k * self.dt_ns) / 1e9

    def stamp_ns(self, k: int) -> int:
        """Sim-time stamp of sample k in integer ns (k * sample_period_ns)."""
        return k * self.dt_ns

    def set_noise(self, noise: SensorNoise) -> None:
        """Runtime change of the noise levels (takes effect from the next sample measured)."""
        self._sensors.set_noise(noise)

    def set_faults(self, faults: Sequence[FaultSpec]) -> None:
        """Runtime change of the faults (takes effect from the next sample measured)."""
        self._faults.set_specs(faults)

    def measure(self, k: int | None = None) -> SensorSample:
        """Sensor sample of the current index k (it must equal `self.k` when given); cached per k."""
        if k is not None and k != self._k:
            raise ValueError(f"measure({k}) asked, but the simulator is at sample {self._k}")
        if self._sample is not None and self._sample.k == self._k:
            return self._sample
        x = self._x
        t = self.time_of(self._k)
        healthy = self._sensors.read(x)
        faulted = self._faults.apply(t, healthy)
        values = faulted.values
        if faulted.active:
            fault = np.where(faulted.valid, values - healthy, np.nan)
            fault.setflags(write=False)
        else:
            fault = _NO_FAULT
        truth = x.copy()
        truth.setflags(write=False)
        v = faulted.valid
        sample = SensorSample(
            k=self._k,
            t=t,
            position=float(values[0]),
            p1=float(values[1]),
            p_head=float(values[2]),
            p_rod=float(values[3]),
            valid=_VALID if v is ALL_VALID else (bool(v[0]), bool(v[1]), bool(v[2]), bool(v[3])),
            position_fault=float(fault[0]),
            fault_values=fault,
            truth=truth,
            active_faults=faulted.active,
        )
        self._sample = sample
        return sample

    def step(self, voltage: float, hold: bool = False) -> FloatArray:
        """Integrate [t_k, t_{k+1}] with `voltage` (V) held, valves per its sign (or all closed if `hold`).

        Returns a copy of x_{k+1}, shape (5,). The model saturates |V| at model.command_limit; filter
        received commands with CommandGuard first (non-finite voltages raise InvalidCommandError).
        Raises IntegrationError, leaving the state at x_k, if the integrator returns a non-finite state.
        """
        v = float(voltage)
        if not math.isfinite(v):
            raise InvalidCommandError(f"motor command {voltage!r} V is not finite")
        if self._sample is None or self._sample.k != self._k:
            self.measure()  # keep the noise stream aligned with the sample index
        xn = zoh_step_kernel(self._x, v, mode_for(v, hold), self.dt, self.config.substeps, self._p)
        if not all(math.isfinite(s) for s in xn.tolist()):
            raise IntegrationError(f"non-finite plant state after sample {self._k} with {v!r} V from {self._x!r}")
        self._x = xn
        self._k += 1
        self._applied = (v, bool(hold))
        return xn.copy()

    def run(self, voltages: FloatArray, holds: npt.NDArray[np.bool_] | None = None) -> SimulationRecord:
        """Open-loop run from the current sample over len(voltages) periods (measure, then step)."""
        u = np.asarray(voltages, dtype=np.float64)
        n = u.shape[0]
        hold = np.zeros(n, dtype=np.bool_) if holds is None else np.asarray(holds, dtype=np.bool_)
        t = np.empty(n)
        truth = np.empty((n, NX))
        measured = np.empty((n, NCH))
        valid = np.empty((n, NCH), dtype=np.bool_)
        fault = np.empty((n, NCH))
        for i in range(n):
            s = self.measure()
            t[i] = s.t
            truth[i] = s.truth
            vals = s.values()
            ok = np.array(s.valid)
            measured[i] = np.where(ok, vals, np.nan)
            valid[i] = ok
            fault[i] = s.fault_values
            self.step(float(u[i]), bool(hold[i]))
        return SimulationRecord(t=t, truth=truth, measured=measured, valid=valid, voltage=u.copy(), fault=fault)


__all__ = [
    "CHANNELS",
    "PlantSimulator",
    "SensorSample",
    "SimulationRecord",
    "SimulatorConfig",
    "static_equilibrium",
]
