"""The plant model the identification fits: eha_plant_sim's compiled model and its SDIRK2 ZOH scheme.

A shooting window is simulated from its own initial state x0 = [v, x_p, P1, P_h, P_r] with the recorded
applied inputs; the outputs are the measured quantities [x_p, P1, P_h, P_r]. Parameters are addressed by
their `model.*` names in config/plant_sim.yaml and written into the packed vector `PlantParams.to_array()`.

The simulation (`simulate_smooth`) is the plant's scheme (eha_plant_sim.integrator: `substeps` steps of
Alexander's SDIRK2 per ZOH interval, stages by Newton on the analytic Jacobian `model.rhs_jac_into`, the
step halved where Newton fails, the pressures projected on the floor) with two differences: the Newton
step is damped (halved until the stage residual falls, Armijo's rule; Dennis & Schnabel 1996, ch. 6), and
it runs `NEWTON_EXTRA` iterations past the plant's stopping rule |dY| <= atol + rtol |Y|. The plant's rule
alone makes its trajectory a step function of the parameters at the tolerance level (a change of 1e-7 of
a parameter moved the fit's cost by 0.4-4, one to three standard errors' worth: docs/identification.md
"Method"), and the fit stalls; with the extra iteration past quadratic convergence and fewer failed
stages the cost's jitter falls to ~0.1, so the least-squares steps and the finite-difference Jacobian see
the model, not the stopping rule. The states agree with the plant's kernel far below the sensor noise
(test_identify, against `eha_plant_sim.integrator.simulate_kernel`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from eha_bringup.identification.errors import IdentificationError
from eha_common.jit import njit
from eha_plant_sim.config import IDX, MODEL_SCHEMA, PlantParams
from eha_plant_sim.integrator import GAMMA, lu_factor_into, lu_solve_into
from eha_plant_sim.model import NX, rhs_jac_into

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# The parameters a rig's recording determines (docs/identification.md "What can be identified"): effective
# bulk modulus, viscous friction in both directions, Coulomb friction in retraction, the load and the valve
# area. In steady motion the load and the Coulomb friction act only as the sums load + F_cu (extension) and
# load - F_cd (retraction) (eq 7 with |v| >> the Stribeck velocities), so the three are not separable; the
# smallest, coulomb_up (29 N against a 196 N load), stays at its base value (--params with it names it not
# identifiable). The others are geometry from the datasheet (areas, volumes, stroke, pump displacement),
# regularisation widths, or do not act separately (fluid density only enters as valve_area sqrt(2 / rho)).
DEFAULT_PARAMS: tuple[str, ...] = (
    "bulk_modulus_max",
    "viscous_up",
    "viscous_down",
    "coulomb_down",
    "load_force",
    "valve_area",
)
# Not fittable at all: the polynomial (8 values) and the command range (an input limit, not physics).
_NOT_FITTABLE = ("cv_coefficients", "command_limit")


def fittable_names() -> tuple[str, ...]:
    return tuple(s.name for s in MODEL_SCHEMA.specs.values() if s.name not in _NOT_FITTABLE)


def parse_param_names(text: str | None) -> tuple[str, ...]:
    """'a,b' -> ('a', 'b'); None -> DEFAULT_PARAMS. Raises IdentificationError naming an unknown name."""
    if text is None:
        return DEFAULT_PARAMS
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise IdentificationError("--params is empty; give model parameter names separated by commas")
    allowed = fittable_names()
    for n in names:
        if n not in allowed:
            raise IdentificationError(
                f"--params: '{n}' is not a fittable plant model parameter; allowed: {', '.join(allowed)}"
            )
    if len(set(names)) != len(names):
        raise IdentificationError(f"--params names a parameter twice: {text!r}")
    return names


@dataclass(frozen=True)
class Parametrisation:
    """Which entries of the packed parameter vector are fitted, and their scales (the nominal magnitudes)."""

    base: PlantParams
    names: tuple[str, ...]
    scale: FloatArray  # (m,) physical value = scale * theta
    lower: FloatArray  # (m,) bounds on theta
    upper: FloatArray

    @classmethod
    def of(cls, base: PlantParams, names: tuple[str, ...]) -> Parametrisation:
        values = asdict(base)
        scale = np.empty(len(names))
        lower = np.empty(len(names))
        upper = np.empty(len(names))
        for i, n in enumerate(names):
            v = float(values[n])
            spec = MODEL_SCHEMA.specs[n]
            s = abs(v) if v != 0.0 else 1.0
            scale[i] = s
            lo = -math.inf if spec.min is None else float(spec.min)
            hi = math.inf if spec.max is None else float(spec.max)
            if v > 0.0 and lo >= 0.0:
                # A physical quantity within a decade of its datasheet value (keeps a stray step out of the
                # model's domain; a rig ten times off its datasheet needs a better --base).
                lo, hi = max(lo, v / 10.0), min(hi, v * 10.0)
            lower[i] = lo / s
            upper[i] = hi / s
        return cls(base, names, scale, lower, upper)

    @property
    def theta0(self) -> FloatArray:
        return np.array([float(getattr(self.base, n)) for n in self.names]) / self.scale

    def packed(self, theta: FloatArray) -> FloatArray:
        p = self.base.to_array().copy()
        for i, n in enumerate(self.names):
            p[IDX[n]] = theta[i] * self.scale[i]
        return p

    def params(self, theta: FloatArray) -> PlantParams:
        return self.base.replace(**{n: float(theta[i] * self.scale[i]) for i, n in enumerate(self.names)})


def modes_of(voltage: FloatArray, hold: npt.NDArray[np.bool_]) -> IntArray:
    """Valve mode per step as the plant applies it: hold 0, else +1 for V >= 0, -1 below (integrator.mode_for)."""
    m = np.where(voltage >= 0.0, 1, -1).astype(np.int64)
    m[hold] = 0
    return m


# Extra Newton iterations after the plant's stopping rule is met (module docstring).
NEWTON_EXTRA = 1
_MAX_NEWTON = 30  # a stage not converged by then is retried with the step halved, as the plant does
_MAX_BACKTRACK = 12
_MAX_HALVINGS = 8
_ATOL = np.array([1.0e-7, 1.0e-9, 1.0, 1.0, 1.0])  # the plant's Newton tolerances (m/s, m, Pa)
_RTOL = 1.0e-9
_FLOOR = IDX["pressure_floor"]
# Column scaling of the Newton matrix, as the plant's integrator: pressures ~1e6 Pa against ~0.1 m/s.
_SCALE = np.array([1.0, 1.0, 1.0e6, 1.0e6, 1.0e6])


@njit
def _residual(
    y: FloatArray,
    x: FloatArray,
    a: FloatArray,
    hg: float,
    voltage: float,
    mode: int,
    p: FloatArray,
    fy: FloatArray,
    J: FloatArray,
    g: FloatArray,
) -> float:
    """g = S^-1 (y - x - a - hg f(y)), fy = f(y), J = df/dy at y; returns |g| (inf when not finite)."""
    rhs_jac_into(y, voltage, mode, p, True, fy, J)
    norm = 0.0
    for i in range(NX):
        g[i] = (y[i] - x[i] - a[i] - hg * fy[i]) / _SCALE[i]
        norm += g[i] * g[i]
    return math.sqrt(norm) if math.isfinite(norm) else math.inf


@njit
def _stage(
    x: FloatArray,
    a: FloatArray,
    hg: float,
    voltage: float,
    mode: int,
    p: FloatArray,
    extra: int,
    y: FloatArray,
    fy: FloatArray,
    J: FloatArray,
    M: FloatArray,
    piv: npt.NDArray[np.int64],
    g: FloatArray,
    z: FloatArray,
    yt: FloatArray,
    ft: FloatArray,
    Jt: FloatArray,
    gt: FloatArray,
) -> bool:
    """Y = x + a + hg f(Y) by damped Newton from Y = x + a (the step halved until |g| decreases, Armijo) until
    the plant's rule |dY| <= atol + rtol |Y| holds for the full Newton step, then `extra` more iterations;
    y <- Y, fy <- f(Y). Returns converged (False: not within _MAX_NEWTON)."""
    for i in range(NX):
        y[i] = x[i] + a[i]
    gn = _residual(y, x, a, hg, voltage, mode, p, fy, J, g)
    if not math.isfinite(gn):
        return False
    left = -1
    for _ in range(_MAX_NEWTON + extra):
        for i in range(NX):
            for j in range(NX):
                M[i, j] = -hg * J[i, j] * _SCALE[j] / _SCALE[i]
            M[i, i] += 1.0
        lu_factor_into(M, piv)
        lu_solve_into(M, piv, g, z)
        done = True
        for i in range(NX):
            if not abs(z[i] * _SCALE[i]) <= _ATOL[i] + _RTOL * abs(y[i]):
                done = False
        t = 1.0
        gtn = math.inf
        for _ls in range(_MAX_BACKTRACK):
            for i in range(NX):
                yt[i] = y[i] - t * z[i] * _SCALE[i]
            gtn = _residual(yt, x, a, hg, voltage, mode, p, ft, Jt, gt)
            if gtn <= (1.0 - 1e-4 * t) * gn or done:
                break
            t *= 0.5
        if not math.isfinite(gtn):
            return False
        for i in range(NX):
            y[i] = yt[i]
            fy[i] = ft[i]
            g[i] = gt[i]
            for j in range(NX):
                J[i, j] = Jt[i, j]
        gn = gtn
        if left < 0 and done:
            left = extra
        if left == 0:
            return True
        if left > 0:
            left -= 1
    return False


@njit
def simulate_smooth(
    x0: FloatArray, voltages: FloatArray, modes: IntArray, dt: float, substeps: int, p: FloatArray, extra: int
) -> FloatArray:
    """States [v, x_p, P1, P_h, P_r] at the n + 1 ZOH boundaries, shape (n + 1, 5), for n inputs (module doc).

    Per sub-step h = dt / substeps (Alexander 1977, gamma = 1 - 1/sqrt 2):
        Y1 = x + h gamma f(Y1);  x+ = Y2 = x + h ((1 - gamma) f(Y1) + gamma f(Y2));  P_i+ = max(P_i+, floor)
    A sub-step whose stage does not converge is retried halved, as the plant does.
    """
    n = voltages.shape[0]
    out = np.empty((n + 1, NX))
    x = x0.copy()
    out[0] = x
    H = dt / substeps
    zero = np.zeros(NX)
    a2 = np.empty(NX)
    y1 = np.empty(NX)
    f1 = np.empty(NX)
    y2 = np.empty(NX)
    f2 = np.empty(NX)
    J = np.zeros((NX, NX))
    M = np.empty((NX, NX))
    piv = np.empty(NX, dtype=np.int64)
    g = np.empty(NX)
    z = np.empty(NX)
    yt = np.empty(NX)
    ft = np.empty(NX)
    Jt = np.zeros((NX, NX))
    gt = np.empty(NX)
    floor = p[_FLOOR]
    for k in range(n):
        u = voltages[k]
        mode = modes[k]
        for _ in range(substeps):
            t_left = H
            level = 0
            while t_left > 1e-15 * H:
                h = min(H / 2.0**level, t_left)
                hg = h * GAMMA
                ok = _stage(x, zero, hg, u, mode, p, extra, y1, f1, J, M, piv, g, z, yt, ft, Jt, gt)
                if ok:
                    for i in range(NX):
                        a2[i] = h * (1.0 - GAMMA) * f1[i]
                    ok = _stage(x, a2, hg, u, mode, p, extra, y2, f2, J, M, piv, g, z, yt, ft, Jt, gt)
                else:
                    for i in range(NX):
                        y2[i] = y1[i]
                if ok or level >= _MAX_HALVINGS:
                    for i in range(NX):
                        x[i] = y2[i]
                    for i in range(2, NX):
                        x[i] = max(x[i], floor)
                    t_left -= h
                else:
                    level += 1
        out[k + 1] = x
    return out


def simulate_outputs(
    x0: FloatArray, voltage: FloatArray, modes: IntArray, dt: float, substeps: int, p: FloatArray
) -> FloatArray:
    """Outputs [x_p, P1, P_h, P_r] at the n + 1 sample instants of a window with n inputs, shape (n + 1, 4)."""
    states = simulate_smooth(x0, voltage, modes, dt, substeps, p, NEWTON_EXTRA)
    out: FloatArray = states[:, 1:]
    return out
