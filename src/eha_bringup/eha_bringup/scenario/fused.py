"""The fused in-process closed loop: `eha run --no-ros --fused`, campaigns, benchmarks.

Same scenario, same parameters, same result (a `closed_loop.LoopLog`) as the step-by-step runner
(eha_bringup.scenario.closed_loop, which stays the reference and the ROS graph's twin), computed by one
compiled loop (eha_bringup.scenario.fused_kernels) instead of five Python calls per sample:

    log = run_fused(load_scenario("additive_sine"), "ftc_on")          # like closed_loop.run_inprocess
    log = FusedLoop(params).run(30.0)                                   # params: node -> flat parameters

How the numbers stay those of the stepwise runner:

- the cores are built by `closed_loop.ClosedLoop` itself (the same validation and construction), and the
  packer reads its constants from those objects, so no parameter is interpreted twice;
- the plant, the observer and the isolation bank run the kernels the nodes run (`zoh_step_kernel`,
  `kernels.step` / `update`, `bank.bank_step` / `cusum_update` / `decide`); the Python cores (fault
  composition, observer start-up, supervisor, detector, sensor isolator with the reconfiguration, switch,
  controller, command guard) have numba twins in fused_kernels, proven equal to them by test_fused_loop.py;
- what depends on the sample time only is computed before the loop by the Python objects themselves or by
  the same float operations: r(t_k) by the reference generator, t_k = k dt_ns / 1e9 as
  PlantSimulator.time_of, the fault terms (gain product, additive sum in configuration order, replacement,
  stuck, dropout) per sample (`fault_terms`);
- the random draws are the same: the sensor noise is the first child generator of
  SeedSequence(seed).spawn(2) (one standard_normal(4) per sample, drawn here as one (n, 4) block: numpy's
  Generator fills arrays element by element from the same stream) and the noise-burst draws come from the
  second child, one per active noise fault per sample in configuration order, drawn as one block and
  placed in that order.

What the fused loop does not reproduce raises UnsupportedByFusedError naming it (never a silent
difference): an unknown parameter name (a feature added to a node after this twin was written), a core
class other than the one twinned here, a fault kind it does not know. Adding a feature: extend the node's
twin in fused_kernels (and its packer below), add its parameter names to SUPPORTED_PARAMETERS, and add the
feature's case to test_fused_loop.py (docs/performance.md, "In-process closed loop and tuning pass").
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from eha_bringup.errors import CommandError
from eha_bringup.scenario import fused_kernels as fk
from eha_bringup.scenario.closed_loop import ClosedLoop, LoopLog
from eha_bringup.scenario.definition import Scenario
from eha_common.sources import TOLERANCE_KEY

if TYPE_CHECKING:
    from eha_observer.adaptation import ParameterAdapter
    from eha_observer.config import DetectorConfig
    from eha_observer.ekbuio import Ekbuio
    from eha_observer.isolation import IsolationConfig

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class UnsupportedByFusedError(CommandError):
    """The fused loop cannot reproduce this configuration exactly; the message names what and the way out."""


# Parameter names (flat, per node) the fused loop reproduces or that do not act in an in-process run
# (transport, diagnostics, clock and timeout settings of the nodes). Fault keys and reference keys are
# checked by kind instead (see _check_parameters).
_PLANT_PARAMS = frozenset(
    {
        "clock_mode",
        "command.out_of_range",
        "diagnostics_period",
        "initial.position",
        "integrator.substeps",
        "republish_timeout",
        "sample_period",
        "seed",
        "sensors.p1_std",
        "sensors.p_head_std",
        "sensors.p_rod_std",
        "sensors.position_std",
        "sensors.position_zero",
        "start_mode",
        "stop_time",
        "watchdog.command_timeout",
        "watchdog.lockstep_stall_timeout",
        "faults.names",
    }
)
_OBSERVER_PARAMS = frozenset(
    {
        "calibration_gate",
        "calibration_time",
        "clock_mode",
        "detector.kappa",
        "detector.latch",
        "detector.persistence",
        "detector.release_persistence",
        "detector.release_ratio",
        "diagnostics.nis_window",
        "diagnostics_period",
        "fault.time_constant",
        "health.input_timeout",
        "health.max_covariance_trace",
        "initial.position",
        "initial.position_source",
        "initial.position_std",
        "initial.velocity_std",
        "integrator.substeps",
        "adaptation.bulk_modulus_std",
        "adaptation.during_calibration",
        "adaptation.enabled",
        "adaptation.factor_max",
        "adaptation.factor_min",
        "adaptation.freeze_ratio",
        "adaptation.innovation_scale",
        "adaptation.uncertainty_floor",
        "adaptation.friction_std",
        "adaptation.inflate_residuals",
        "adaptation.load_std",
        "adaptation.min_speed",
        "adaptation.max_rate",
        "adaptation.perturbation",
        "adaptation.random_walk",
        "adaptation.valve_area_std",
        "isolation.consistency_ratio",
        "isolation.dropout_samples",
        "isolation.pressure_process_noise",
        "isolation.enabled",
        "isolation.mean_shift",
        "isolation.mean_threshold",
        "isolation.residual_clip",
        "isolation.variance_ratio",
        "isolation.variance_threshold",
        "noise.p1_std",
        "noise.p_head_std",
        "noise.p_rod_std",
        "noise.position_std",
        "noise.q_fault",
        "noise.q_position",
        "noise.q_pressure",
        "noise.q_scale",
        "noise.q_velocity",
        "noise.r_scale",
        "plant_params_file",
        "sample_period",
        "sample_timeout",
        "sample_repeat_grace",
        "lockstep_command_timeout",
        "validity.position_max",
        "validity.position_min",
        "validity.pressure_max",
        "validity.pressure_min",
    }
)
_SWITCH_PARAMS = frozenset(
    {
        "allow_runtime_disable",
        "clock_mode",
        "diagnostics_period",
        "enabled",
        "extrapolate_estimate",  # acts only on an estimate older than the sample: never in lockstep
        "input_timeout",
        "lockstep_timeout",
        "max_estimate_age",  # estimate and flag ages are 0 in lockstep
        "max_hold_samples",
        "max_missing_sensor_samples",
        "realtime_wait",
        "return_after_samples",
        "return_max_deviation",
        "return_policy",
        "sensor_grace",
        "sensor_max",
        "sensor_min",
    }
)
_CONTROLLER_PARAMS = frozenset(
    {
        "belbic.alpha",
        "belbic.amygdala_weight_max",
        "belbic.beta",
        "belbic.command_integral_limit",
        "belbic.command_unit",
        "belbic.initial_amygdala_weights",
        "belbic.initial_orbitofrontal_weights",
        "belbic.learning",
        "belbic.length_unit",
        "belbic.ofc_sees_thalamus",
        "belbic.orbitofrontal_weight_limit",
        "belbic.reward_gains",
        "belbic.reward_zero_band",
        "belbic.sensory_gains",
        "clock_mode",
        "conditioning.derivative_time_constant",
        "conditioning.error_integral_limit",
        "conditioning.feedback_time_constant",
        "controller_type",
        "diagnostics_period",
        "feedback.qos",
        "feedback.topic",
        "feedback_timeout",
        "output_limit",
        "pid.kd",
        "pid.ki",
        "pid.kp",
        "publish_signals",
        "sample_period",
    }
)
SUPPORTED_PARAMETERS: dict[str, frozenset[str]] = {
    "plant_sim": _PLANT_PARAMS,
    "observer": _OBSERVER_PARAMS,
    "ftc_switch": _SWITCH_PARAMS,
    "controller": _CONTROLLER_PARAMS,
}
"""Per node, the parameter names the fused loop handles (besides `model.*`, `faults.<name>.*`, `reference.*`)."""

SUPPORTED_FAULT_KINDS: tuple[str, ...] = ("step", "ramp", "sine", "noise", "gain", "nonfinite", "stuck", "dropout")


def _check_parameters(params: Mapping[str, Mapping[str, Any]]) -> None:
    """UnsupportedByFusedError naming every parameter the fused loop does not know."""
    unknown: list[str] = []
    for node, names in SUPPORTED_PARAMETERS.items():
        for name in params.get(node, {}):
            if name in names:
                continue
            if node == "plant_sim" and (name.startswith("model.") or name.startswith("faults.")):
                continue
            if node == "controller" and name.startswith("reference."):
                continue  # r(t_k) comes from the reference generator itself
            if (
                name.startswith("sources.")
                or name == TOLERANCE_KEY
                or (node == "ftc_switch" and name == "sample_period")
            ):
                continue  # the input guard's settings act on ROS messages only (eha_common.input_guard)
            unknown.append(f"{node}.{name}")
    extra_nodes = sorted(set(params) - set(SUPPORTED_PARAMETERS))
    if extra_nodes:
        unknown.extend(f"{n} (node)" for n in extra_nodes)
    if unknown:
        raise UnsupportedByFusedError(
            f"the fused closed loop does not reproduce parameter(s) {', '.join(sorted(unknown))}: run the "
            "step-by-step runner (eha run --no-ros without --fused) or extend eha_bringup.scenario.fused "
            "(docs/performance.md)"
        )


def _check_cores(loop: ClosedLoop) -> None:
    """The twins reproduce these classes exactly; a subclass or another core is refused by name."""
    from eha_belbic.belbic import Belbic
    from eha_belbic.controller import PositionController
    from eha_belbic.pid import Pid
    from eha_belbic.references import HoldReference, MultiStepReference, SawReference, SineReference
    from eha_ftc_switch.switch import FlagSwitch
    from eha_observer.detector import FaultDetector
    from eha_observer.ekbuio import Ekbuio
    from eha_observer.isolation import MEMBER_ROWS, IsolatingObserver, SensorIsolator
    from eha_observer.supervisor import SupervisedObserver
    from eha_plant_sim.simulator import PlantSimulator

    expected: list[tuple[str, object, tuple[type, ...]]] = [
        ("plant", loop.plant, (PlantSimulator,)),
        ("observer", loop.observer, (Ekbuio,)),
        ("detector", loop.detector, (FaultDetector,)),
        ("supervisor", loop.supervised, (SupervisedObserver,)),
        ("isolating observer", loop.fdi, (IsolatingObserver,)),
        ("sensor isolator", loop.fdi.isolator, (SensorIsolator,)),
        ("switch", loop.switch, (FlagSwitch,)),
        ("controller", loop.controller, (PositionController,)),
        ("controller core", loop.controller.core, (Belbic, Pid)),
        ("reference", loop.reference, (HoldReference, SineReference, SawReference, MultiStepReference)),
    ]
    for what, obj, classes in expected:
        if type(obj) not in classes:
            raise UnsupportedByFusedError(
                f"the fused closed loop has no twin of the {what} class {type(obj).__qualname__}; "
                "run the step-by-step runner or extend eha_bringup.scenario.fused"
            )
    if MEMBER_ROWS != (1, 2, 3):
        raise UnsupportedByFusedError(f"the fused isolator twin has members blind to rows 1, 2, 3, not {MEMBER_ROWS}")
    if loop.fdi.supervised is not loop.supervised or loop.supervised.observer is not loop.observer:
        raise UnsupportedByFusedError("the fused loop reproduces one observer wrapped by its supervisor and isolator")
    for spec in loop.plant.faults:
        if spec.kind not in SUPPORTED_FAULT_KINDS:
            raise UnsupportedByFusedError(
                f"fault '{spec.name}': kind {spec.kind!r} is not reproduced by the fused closed loop "
                f"(supported: {', '.join(SUPPORTED_FAULT_KINDS)})"
            )


def sample_times(n: int, dt_ns: int) -> FloatArray:
    """t_k = k dt_ns / 1e9 for k < n, as PlantSimulator.time_of (exact integer product, one division)."""
    return (np.arange(n, dtype=np.int64) * np.int64(dt_ns)) / 1e9


class FaultTerms:
    """The time-only terms of FaultInjector.apply for samples 0..n-1 (eha_plant_sim.faults, composition).

    gain (n, 4): product of the active gains in configuration order (1 where none); add (n, 4): sum of the
    active additive terms in configuration order (step, ramp, sine, noise burst; 0 where none);
    rep_set / rep_val (n, 4): the first active non-finite replacement; stuck / drop (n, 4); active (n,): any
    fault active at the sample. `burst_rng` gives the noise-burst draws exactly as the injector takes them.
    """

    def __init__(self, specs: Sequence[Any], t: FloatArray, burst_rng: np.random.Generator) -> None:
        from eha_plant_sim.faults import (
            DropoutFault,
            GainFault,
            NoiseFault,
            NonFiniteFault,
            RampFault,
            SineFault,
            StepFault,
            StuckFault,
        )

        n = t.shape[0]
        self.has_faults = bool(specs)
        self.gain = np.ones((n, fk.NY))
        self.add = np.zeros((n, fk.NY))
        self.rep_set = np.zeros((n, fk.NY), dtype=np.bool_)
        self.rep_val = np.zeros((n, fk.NY))
        self.stuck = np.zeros((n, fk.NY), dtype=np.bool_)
        self.drop = np.zeros((n, fk.NY), dtype=np.bool_)
        self.active = np.zeros(n, dtype=np.bool_)
        masks = [(s.start <= t) & (t < s.end) for s in specs]  # FaultSpec.active
        # Noise bursts: one draw per active noise fault per sample, samples in order, faults in config order.
        noise_idx = [i for i, s in enumerate(specs) if isinstance(s, NoiseFault)]
        burst: FloatArray = np.zeros((n, len(noise_idx)))
        if noise_idx:
            act = np.stack([masks[i] for i in noise_idx], axis=1)
            count = int(act.sum())
            flat = np.zeros(act.size)
            flat[np.flatnonzero(act.ravel())] = burst_rng.standard_normal(count)
            burst = np.asarray(flat.reshape(act.shape), dtype=np.float64)
        for i, s in enumerate(specs):
            m = masks[i]
            if not m.any():
                continue
            self.active |= m
            c = s.channel
            if isinstance(s, GainFault):
                self.gain[m, c] *= s.value
            elif isinstance(s, StepFault):
                self.add[m, c] += s.value
            elif isinstance(s, RampFault):
                self.add[m, c] += s.rate * (t[m] - s.start)
            elif isinstance(s, SineFault):
                w = 2.0 * math.pi * s.frequency
                terms = [s.amplitude * math.sin(w * (float(tk) - s.start) + s.phase) for tk in t[m]]
                self.add[m, c] += np.array(terms, dtype=np.float64)
            elif isinstance(s, NoiseFault):
                self.add[m, c] += s.std * burst[m, noise_idx.index(i)]
            elif isinstance(s, NonFiniteFault):
                first = m & ~self.rep_set[:, c]
                self.rep_val[first, c] = s.replacement_value
                self.rep_set[first, c] = True
            elif isinstance(s, StuckFault):
                self.stuck[m, c] = True
            elif isinstance(s, DropoutFault):
                self.drop[m, c] = True
            else:  # pragma: no cover - _check_cores refused it
                raise UnsupportedByFusedError(f"fault kind {s.kind!r}")


@dataclass(frozen=True)
class FdiArrays:
    """The FDI twin's constants and estimate state (fused_kernels.fdi_step), packed by `pack_fdi`.

    `constants()` is the FdiConstants tuple of fdi_step (p_obs .. iso_f); p_obs and ad_state are the run's
    own copies (the online estimate rewrites them), so the packed objects stay as they were.
    """

    p_obs: FloatArray
    qs: FloatArray
    qs_members: FloatArray
    rs: FloatArray
    C: FloatArray
    ebar_col: FloatArray
    limits: FloatArray
    inv_norm2: FloatArray
    measurement_noise: FloatArray
    state_scale2: FloatArray
    obs_f: FloatArray
    obs_i: npt.NDArray[np.int64]
    det_f: FloatArray
    iso_f: FloatArray
    ad_on: bool
    ad_freeze: float
    ad_state: Any  # adaptation.AdaptState

    def constants(self) -> fk.FdiConstants:
        return (
            self.p_obs,
            self.qs,
            self.qs_members,
            self.rs,
            self.C,
            self.ebar_col,
            self.limits,
            self.inv_norm2,
            self.measurement_noise,
            self.state_scale2,
            self.obs_f,
            self.obs_i,
            self.det_f,
            self.iso_f,
        )


def pack_fdi(obs: Ekbuio, det: DetectorConfig, icfg: IsolationConfig, adapter: ParameterAdapter | None) -> FdiArrays:
    """The arrays of the FDI twin for the observer `obs` (read from the object, not re-interpreted from
    parameters), its detector, its isolation bank and its online estimate (None: off)."""
    from eha_observer import adaptation
    from eha_observer import kernels as okernels
    from eha_observer.isolation import member_process_noise

    cfg = obs.config
    obs_f = np.zeros(fk.OF_N)
    obs_f[fk.OF_DT] = cfg.sample_period
    obs_f[fk.OF_G] = obs._g
    obs_f[fk.OF_MAX_TRACE] = obs._max_trace
    obs_f[fk.OF_VAR_V0] = cfg.initial_velocity_std**2
    obs_f[fk.OF_VAR_FILL] = (50e5) ** 2
    obs_f[fk.OF_HAS_PRIOR] = float(cfg.initial_position is not None)
    obs_f[fk.OF_INIT_POS] = cfg.initial_position if cfg.initial_position is not None else math.nan
    obs_f[fk.OF_INIT_POS_VAR] = cfg.initial_position_std**2
    obs_f[fk.OF_CAL_GATE] = obs._cal_gate
    obs_f[fk.OF_CAL_JUMP] = obs._cal_jump
    obs_f[fk.OF_CAL_DRIFT] = obs._cal_drift
    lam = icfg.variance_ratio
    iso_f = np.zeros(fk.IF_N)
    iso_f[fk.IF_ENABLED] = float(bool(icfg.enabled))
    iso_f[fk.IF_MEAN_SHIFT] = icfg.mean_shift
    iso_f[fk.IF_MEAN_THRESHOLD] = icfg.mean_threshold
    iso_f[fk.IF_CLIP] = icfg.residual_clip
    iso_f[fk.IF_CONSISTENCY] = icfg.consistency_ratio
    iso_f[fk.IF_LOG_LAMBDA] = math.log(lam)
    iso_f[fk.IF_INV_LAMBDA] = 1.0 / lam
    iso_f[fk.IF_VAR_THRESHOLD] = icfg.variance_threshold
    iso_f[fk.IF_DROPOUT] = float(icfg.dropout_samples)
    iso_f[fk.IF_KAPPA] = det.kappa
    obs_i = np.zeros(fk.OI_N, dtype=np.int64)
    obs_i[fk.OI_SUBSTEPS] = cfg.substeps
    obs_i[fk.OI_FAULT_ROW] = obs.decoupling.fault_row
    obs_i[fk.OI_CAL_STEPS] = obs._cal_steps
    det_f = np.array([det.kappa, det.release_ratio, det.persistence, det.release_persistence, float(bool(det.latch))])
    # The online parameter estimate: a copy of the adapter's state; without one an empty state (no factor)
    # that the kernel never reads.
    if adapter is not None:
        ad_state = adaptation.copy_state(adapter.state)
        ad_freeze = float(adapter.config.freeze_ratio)
    else:
        ad_state = adaptation.adapt_state(
            adaptation.AdaptationConfig(enabled=False, initial_std=(0.0,) * len(adaptation.FACTOR_NAMES)),
            np.asarray(obs._p, dtype=np.float64),
            cfg.sample_period,
        )
        ad_freeze = 1.0
    return FdiArrays(
        p_obs=np.array(obs._p, dtype=np.float64),  # rewritten by the estimate: the observer's stays nominal
        qs=obs._qs,
        qs_members=member_process_noise(obs._qs, icfg),
        rs=obs._rs,
        C=obs._C,
        ebar_col=obs._ebar_col,
        limits=obs._limits,
        inv_norm2=obs._inv_norm2,
        measurement_noise=np.array(cfg.measurement_noise, dtype=np.float64),
        state_scale2=okernels.STATE_SCALE**2,
        obs_f=obs_f,
        obs_i=obs_i,
        det_f=det_f,
        iso_f=iso_f,
        ad_on=adapter is not None,
        ad_freeze=ad_freeze,
        ad_state=ad_state,
    )


class FusedLoop:
    """The cores of one scenario variant (built by ClosedLoop from the same parameters), run compiled."""

    def __init__(self, params: Mapping[str, Mapping[str, Any]]) -> None:
        _check_parameters(params)
        self.loop = ClosedLoop(params)
        _check_cores(self.loop)
        self.stroke = self.loop.stroke

    def _controller_arrays(self) -> tuple[FloatArray, FloatArray]:
        from eha_belbic.belbic import Belbic

        ctl = self.loop.controller
        core = ctl.core
        f = np.zeros(fk.CF_N)
        s = np.zeros(fk.CS_N)
        f[fk.CF_STALE_SAMPLES] = float(ctl.stale_samples)
        s[fk.CS_LAST] = ctl.last_command
        if isinstance(core, Belbic):
            f[fk.CF_KIND] = 0.0
            f[fk.CF_DT] = core._dt
            f[fk.CF_LIMIT] = core._limit
            f[fk.CF_L] = core._L
            f[fk.CF_C] = core._C
            f[fk.CF_KE], f[fk.CF_KU], f[fk.CF_KR] = core._ke, core._ku, core._kr
            f[fk.CF_KP], f[fk.CF_KI], f[fk.CF_KD] = core._kp, core._ki, core._kd
            f[fk.CF_ALPHA], f[fk.CF_BETA] = core._alpha, core._beta
            f[fk.CF_VMAX], f[fk.CF_WLIM] = core._vmax, core._wlim
            f[fk.CF_OFC_TH] = float(bool(core._ofc_th))
            f[fk.CF_LEARNING] = float(bool(core._learning))
            f[fk.CF_REW_ZERO], f[fk.CF_REW_LIMIT], f[fk.CF_IU_LIMIT] = core._rew_zero, core._rew_limit, core._iu_limit
            lp, deriv, integ = core._thalamus, core._deriv, core._int_e
            s[fk.CS_V : fk.CS_V + 4] = core.V
            s[fk.CS_W : fk.CS_W + 3] = core.W
            s[fk.CS_IU] = core._iu
            s[fk.CS_PREV_REW] = core._prev_rew
        else:
            cfg = core.config
            f[fk.CF_KIND] = 1.0
            f[fk.CF_LIMIT] = cfg.conditioning.output_limit
            f[fk.CF_KP], f[fk.CF_KI], f[fk.CF_KD] = cfg.kp, cfg.ki, cfg.kd
            lp, deriv, integ = core._lp, core._deriv, core._int
        f[fk.CF_LP_A] = lp._a
        f[fk.CF_D_DT] = deriv._dt
        f[fk.CF_D_A] = deriv._lp._a
        f[fk.CF_I_DT] = integ._dt
        f[fk.CF_I_LIMIT] = integ._limit
        s[fk.CS_INT] = integ.value
        s[fk.CS_PREV_UNSAT] = core._prev_unsat
        if lp.value is not None or deriv._lp.value is not None or deriv._prev is not None:
            raise UnsupportedByFusedError("the fused loop starts controllers from reset filters only")
        return f, s

    def run(self, duration: float) -> LoopLog:
        """Run samples 0..N, t_N = duration (s): the same LoopLog as ClosedLoop(params).run(duration)."""
        loop = self.loop
        plant = loop.plant
        if plant.k != 0:
            raise UnsupportedByFusedError("the fused loop runs a fresh plant from sample 0 only")
        n_steps = round(duration / plant.dt)
        n = n_steps + 1
        start = time.perf_counter()
        t = sample_times(n, plant.dt_ns)
        noise_rng, burst_rng = plant._generators()  # the same two children of SeedSequence(seed)
        draws = noise_rng.standard_normal((n, fk.NY))
        terms = FaultTerms(plant.faults, t, burst_rng)
        value = loop.reference.value
        ref = np.array([value(tk) for tk in t.tolist()], dtype=np.float64)  # Python floats, as the runner's

        iso = loop.fdi.isolator
        if loop.observer.initialized or loop.observer._from_sensor:
            raise UnsupportedByFusedError("the fused loop starts the observer from reset (fresh Ekbuio) only")
        if iso.any_ignored or iso._synced:
            raise UnsupportedByFusedError("the fused loop starts the sensor isolator from a fresh SensorIsolator only")
        fdi = pack_fdi(loop.observer, loop.detector.config, iso.config, loop.fdi.adapter)
        sw = loop.switch.config
        sw_f = np.zeros(fk.SF_N)
        sw_f[fk.SF_ENABLED] = float(bool(sw.enabled))
        sw_f[fk.SF_RETURN] = float(sw.return_policy.value == "return")
        sw_f[fk.SF_RETURN_AFTER] = sw.return_after_samples
        sw_f[fk.SF_RETURN_MAX_DEV] = sw.return_max_deviation
        sw_f[fk.SF_MAX_MISSING] = sw.max_missing_sensor_samples
        sw_f[fk.SF_MAX_HOLD] = sw.max_hold_samples
        sw_f[fk.SF_SENSOR_MIN] = sw.sensor_min
        sw_f[fk.SF_SENSOR_MAX] = sw.sensor_max
        ctl_f, ctl_s = self._controller_arrays()
        guard = loop.observer_guard
        guard_f = np.array([guard.limit, float(guard.policy == "reject")])

        truth = np.empty((n, 5))
        measured = np.empty((n, fk.NY))
        valid = np.empty((n, fk.NY), dtype=np.bool_)
        injected = np.empty(n)
        est = np.full((n, fk.NXA), np.nan)
        flag = np.zeros(n, dtype=np.bool_)
        feedback = np.full(n, np.nan)
        source = np.zeros(n, dtype=np.int64)
        command = np.empty(n)
        isolated = np.zeros((n, fk.NY), dtype=np.bool_)
        iso_stat = np.full((n, fk.NY), np.nan)
        status, k_fail = fk.closed_loop_kernel(
            n_steps,
            np.ascontiguousarray(plant.initial_state, dtype=np.float64).copy(),
            plant.dt,
            plant.config.substeps,
            plant._p,
            plant.noise.stds(),
            draws,
            terms.has_faults,
            terms.gain,
            terms.add,
            terms.rep_set,
            terms.rep_val,
            terms.stuck,
            terms.drop,
            terms.active,
            np.array(plant._faults._zeros, dtype=np.float64),
            ref,
            fdi.constants(),
            sw_f,
            ctl_f,
            ctl_s,
            guard_f,
            truth,
            measured,
            valid,
            injected,
            est,
            flag,
            feedback,
            source,
            command,
            isolated,
            iso_stat,
            fdi.ad_on,
            fdi.ad_freeze,
            fdi.ad_state,
        )
        if status != fk.STATUS_OK:
            from eha_common.errors import InvalidCommandError
            from eha_plant_sim.errors import IntegrationError

            if status == fk.STATUS_NONFINITE_COMMAND:
                raise InvalidCommandError(f"motor command {command[k_fail]!r} V is not finite (sample {k_fail})")
            raise IntegrationError(f"non-finite plant state after sample {k_fail} with {command[k_fail]!r} V")
        names = fk.SOURCE_NAMES
        src = tuple(map(names.__getitem__, source.tolist()))
        wall = time.perf_counter() - start
        windows = tuple((f.sensor, f.start, f.end) for f in plant.faults)
        return LoopLog(
            t,
            truth,
            measured,
            valid,
            injected,
            est,
            flag,
            feedback,
            src,
            ref,
            command,
            self.stroke,
            wall,
            isolated,
            windows,
            iso_stat,
        )


def run_fused_params(params: Mapping[str, Mapping[str, Any]], duration: float) -> LoopLog:
    """One fused run of a full node parameter mapping (as `graph_params` builds it) over `duration` s."""
    return FusedLoop(params).run(duration)


def run_fused(
    scenario: Scenario,
    variant: str,
    *,
    duration: float | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> LoopLog:
    """`closed_loop.run_inprocess` through the fused loop: the same arguments, the same LoopLog."""
    from eha_bringup.scenario.definition import inprocess_params

    params, seconds = inprocess_params(scenario, variant, duration, overrides)
    return FusedLoop(params).run(seconds)
