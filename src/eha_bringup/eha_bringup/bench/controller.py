"""`eha bench controller`: cost of one controller step (BELBIC, PID) against baselines of the same run.

The controller runs once per 1 ms sample inside the 4-node ring, so its step must stay small next to the
plant's. Figures (all timed in this run, interleaved, best of --repeats):

    belbic_us, pid_us               PositionController.step (guard + core + signals), microseconds
    numpy_belbic_us                 the same BELBIC step written with numpy arrays (the alternative design;
                                    checked to give the same commands as the float core), its work vectors
                                    allocated once and updated in place (no per-step array building)
    speedup_vs_numpy                numpy_belbic_us / belbic_us           (> 1: plain floats are faster)
    belbic_over_plant_step          belbic_us / (PlantSimulator.measure + step) microseconds
"""

from __future__ import annotations

import argparse
import math
import time
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--steps", type=int, default=20000, help="steps per timing (default 20000)")
    parser.add_argument("--repeats", type=int, default=5, help="timings per candidate, best kept (default 5)")


class NumpyBelbic:
    """Eqs 39-47 with numpy vectors (V: 4, W: 3) and BELBIC's conditioning: the baseline design."""

    def __init__(self, cfg: Any) -> None:
        import numpy as np

        from eha_belbic.conditioning import ClampedIntegrator, FilteredDerivative, LowPass, windup_freeze

        self.np = np
        self.c = cfg
        cond = cfg.conditioning
        self.lp = LowPass(cond.dt, cond.feedback_time_constant)
        self.der = FilteredDerivative(cond.dt, cond.derivative_time_constant)
        self.ie = ClampedIntegrator(cond.dt, cond.error_integral_limit / cfg.length_unit)
        self.freeze = windup_freeze
        self.V = np.array(cfg.initial_amygdala_weights, dtype=float)
        self.W = np.array(cfg.initial_orbitofrontal_weights, dtype=float)
        self.k_s = np.array(cfg.sensory_gains, dtype=float)
        self.k_r = np.array(cfg.reward_gains, dtype=float)
        self.iu = 0.0
        self.prev_out = 0.0
        self.prev_rew = 0.0
        # Work vectors allocated once and written in place: the step allocates nothing per sample for its
        # signals (an np.append / np.array per step would charge numpy for allocations the design need not make).
        self.s4 = np.zeros(4)  # [S (3), max S]
        self.s = self.s4[:3]  # view: S = k_s * [e, iu, r]
        self.raw = np.zeros(3)
        self.a = np.zeros(4)
        self.dv = np.zeros(4)
        self.dw = np.zeros(3)
        self.rew_in = np.zeros(3)

    def step(self, r: float, y: float) -> float:
        np, c = self.np, self.c
        lim_v = c.conditioning.output_limit
        lim = lim_v / c.command_unit
        yf = self.lp.update(y)
        e = (r - yf) / c.length_unit
        frozen = self.freeze(e, self.prev_out, lim) or self.freeze(e, self.prev_rew, lim)
        ie = self.ie.update(e, frozen)
        de = self.der.update(e)
        s, s4, a = self.s, self.s4, self.a
        raw = self.raw
        raw[0], raw[1], raw[2] = e, self.iu, r / c.length_unit
        np.multiply(self.k_s, raw, out=s)
        s4[3] = s.max()
        np.multiply(s4, self.V, out=a)
        sum_aj = a[:3].sum()
        sum_a = a.sum()
        sum_o = float(s @ self.W)
        out = sum_a - sum_o
        u = float(min(max(out * c.command_unit, -lim_v), lim_v))
        rew_in = self.rew_in
        rew_in[0], rew_in[1], rew_in[2] = e, ie, de
        rew_raw = float(self.k_r @ rew_in)
        rew = min(max(rew_raw, -lim), lim)
        dt = c.conditioning.dt
        # The core's step-size limit (docs/controller.md "Discretisation").
        mu_a, ss4 = dt * c.alpha, float(s4 @ s4)
        mu_a = 1.0 / ss4 if mu_a * ss4 > 1.0 else mu_a
        mu_o, ss = dt * c.beta, float(s @ s)
        mu_o = 1.0 / ss if mu_o * ss > 1.0 else mu_o
        dv = self.dv
        np.multiply(s4, rew - sum_a, out=dv)
        np.maximum(dv, 0.0, out=dv)
        dv *= mu_a
        dv += self.V
        np.minimum(dv, c.amygdala_weight_max, out=self.V)
        target = sum_a if c.ofc_sees_thalamus else sum_aj
        if abs(rew) > c.reward_zero_band / c.command_unit:
            r_o = max(0.0, target - rew) - sum_o
        else:
            r_o = max(0.0, target - sum_o)
        lw = c.orbitofrontal_weight_limit
        dw = self.dw
        np.multiply(s, mu_o * r_o, out=dw)
        dw += self.W
        np.clip(dw, -lw, lw, out=self.W)
        iu_lim = c.command_integral_limit / c.command_unit
        self.iu = float(min(max(self.iu + u / c.command_unit * dt, -iu_lim), iu_lim))
        self.prev_out = out
        self.prev_rew = rew_raw
        return u


def _time(fn: Any, steps: int) -> float:
    t0 = time.perf_counter()
    fn(steps)
    return (time.perf_counter() - t0) / steps * 1e6


def run(args: argparse.Namespace) -> dict[str, Any]:
    import numpy as np

    from eha_belbic import config
    from eha_belbic.belbic import Belbic
    from eha_belbic.controller import PositionController
    from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

    n = int(args.steps)
    values = config.load()
    rng = np.random.default_rng(1)
    ys = (0.25 + 0.015 * rng.standard_normal(n)).tolist()
    rs = [0.25 + 0.08 * math.sin(2 * math.pi * 0.1 * k * 1e-3) for k in range(n)]

    # The numpy baseline must be the same controller: compare commands on 2000 samples first.
    ref_core = Belbic(config.BelbicConfig.from_params(values))
    np_core = NumpyBelbic(config.BelbicConfig.from_params(values))
    worst = max(abs(ref_core.step(rs[k], ys[k])[0] - np_core.step(rs[k], ys[k])) for k in range(2000))

    def belbic(m: int) -> None:
        c = PositionController.from_params(values)
        for k in range(m):
            c.step(rs[k], ys[k])

    pid_values = config.load({"controller_type": "pid"})

    def pid(m: int) -> None:
        c = PositionController.from_params(pid_values)
        for k in range(m):
            c.step(rs[k], ys[k])

    def numpy_belbic(m: int) -> None:
        c = NumpyBelbic(config.BelbicConfig.from_params(values))
        for k in range(m):
            c.step(rs[k], ys[k])

    sim = PlantSimulator(SimulatorConfig.from_config())
    sim.step(0.0)  # compile / warm the kernels outside the timing

    def plant(m: int) -> None:
        for k in range(m):
            sim.measure()
            sim.step(0.3 * math.sin(k * 1e-3))

    best = {"belbic": math.inf, "pid": math.inf, "numpy": math.inf, "plant": math.inf}
    m_plant = max(n // 4, 1)
    for _ in range(max(int(args.repeats), 1)):
        best["belbic"] = min(best["belbic"], _time(belbic, n))
        best["pid"] = min(best["pid"], _time(pid, n))
        best["numpy"] = min(best["numpy"], _time(numpy_belbic, n))
        best["plant"] = min(best["plant"], _time(plant, m_plant))
    return {
        "steps": n,
        "belbic_us": round(best["belbic"], 3),
        "pid_us": round(best["pid"], 3),
        "numpy_belbic_us": round(best["numpy"], 3),
        "plant_step_us": round(best["plant"], 3),
        "speedup_vs_numpy": round(best["numpy"] / best["belbic"], 2),
        "belbic_over_plant_step": round(best["belbic"] / best["plant"], 3),
        "numpy_baseline_max_command_difference_v": worst,
    }
