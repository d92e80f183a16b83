"""Fixed-step stiff integrator over one zero-order-hold interval.

The plant's linearisation has eigenvalues of 1e4-1e8 1/s (tiny moving mass against large viscous
friction, small chamber volumes, stiff end stops), so explicit schemes diverge at 1 ms. The model also
has kinks (end stops, relief cracking, the Cv fit-domain ends, friction at v = 0, the pressure floor);
a linearly implicit (Rosenbrock) method that keeps the Jacobian of the sub-step's start across such a
kink treats the newly active stiffness explicitly and blew up in our tests at the end stops. Each ZOH
interval dt is therefore split into `substeps` steps of the two-stage, second-order, L-stable,
stiffly accurate SDIRK method of Alexander (1977), each stage solved by full Newton iteration (the
analytic Jacobian re-evaluated at every iterate, so a kink crossed inside a step is seen):

    Y1 = x_n + h gamma f(Y1)
    Y2 = x_n + h ((1 - gamma) f(Y1) + gamma f(Y2)),     x_{n+1} = Y2,    gamma = 1 - 1/sqrt(2)

A stage whose Newton iteration does not converge in `_MAX_NEWTON` iterations is retried with the
sub-step halved (down to h / 2**_MAX_HALVINGS). If it still does not converge there, the smallest sub-step
is solved once more by a damped Newton iteration (backtracking on the scaled residual norm, Armijo rule;
Dennis & Schnabel 1996, sec 6.3), which converges where the full steps cycle: at a valve-mode switch
with the piston in the stiction band, the friction law's tanh(v / eps) is so steep that full Newton steps
jump across v = 0 and back (measured: no convergence down to h / 256, and the last iterate, v = 414 m/s,
was taken as the sub-step's result, a state no EHA reaches). Only a sub-step that failed every full-step
attempt goes this way, so every trajectory that converged before is unchanged bit for bit. After each
sub-step the pressures are projected onto [pressure_floor, inf) (cavitation, docs/model.md).
"""

from __future__ import annotations

import math

import numpy as np

from eha_common.jit import njit, njit_noalloc
from eha_plant_sim.config import IDX, PlantParams
from eha_plant_sim.errors import IntegrationError
from eha_plant_sim.model import NX, FloatArray, rhs_jac_into

GAMMA = 1.0 - 1.0 / math.sqrt(2.0)
_MAX_NEWTON = 12
_MAX_HALVINGS = 8
_MAX_DAMPED_NEWTON = 100  # iterations of the damped fallback (each may backtrack _MAX_BACKTRACKS times)
_MAX_BACKTRACKS = 40
_ARMIJO = 1.0e-4  # sufficient decrease of 0.5 |S^-1 G|^2 per unit step length
_FLOOR = IDX["pressure_floor"]
# Column scaling of the linear systems: pressures ~1e6 Pa against velocities ~0.1 m/s.
_SCALE = np.array([1.0, 1.0, 1.0e6, 1.0e6, 1.0e6])


# The linear algebra of the stages and of the observer's resolvents is 5 x 5 (NX): the sizes below are that
# compile-time constant, so the compiler unrolls the loops and keeps the entries in registers (a factor and
# solve took ~0.17 us with the size read from the array, ~0.1 us so; the same operations in the same order).


@njit_noalloc
def lu_factor_into(A: FloatArray, piv: np.ndarray) -> None:
    """In-place LU with partial pivoting of a 5 x 5 A (its LU factors replace it); piv (5,) the row order."""
    for i in range(NX):
        piv[i] = i
    for k in range(NX):
        m = k
        big = abs(A[k, k])
        for i in range(k + 1, NX):
            if abs(A[i, k]) > big:
                big = abs(A[i, k])
                m = i
        if m != k:
            for j in range(NX):
                tmp = A[k, j]
                A[k, j] = A[m, j]
                A[m, j] = tmp
            t = piv[k]
            piv[k] = piv[m]
            piv[m] = t
        d = A[k, k]
        for i in range(k + 1, NX):
            A[i, k] /= d
            a = A[i, k]
            for j in range(k + 1, NX):
                A[i, j] -= a * A[k, j]


@njit_noalloc
def lu_solve_into(LU: FloatArray, piv: np.ndarray, b: FloatArray, y: FloatArray) -> None:
    """Solve A y = b (5,) from `lu_factor_into`'s output into a caller-owned y (5,) (y must not be b)."""
    for i in range(NX):
        y[i] = b[piv[i]]
    for i in range(NX):
        s = y[i]
        for j in range(i):
            s -= LU[i, j] * y[j]
        y[i] = s
    for i in range(NX - 1, -1, -1):
        s = y[i]
        for j in range(i + 1, NX):
            s -= LU[i, j] * y[j]
        y[i] = s / LU[i, i]


@njit_noalloc
def lu_inverse_into(LU: FloatArray, piv: np.ndarray, out: FloatArray) -> None:
    """A^-1 into out (5, 5) from `lu_factor_into`'s output: column j is `lu_solve_into(LU, piv, e_j)`, the same
    operations in the same order, bit for bit; the columns go through each row together, so their
    independent division chains overlap instead of running one solve after the other."""
    for i in range(NX):
        for j in range(NX):
            out[i, j] = 1.0 if piv[i] == j else 0.0  # (P e_j)_i
    for i in range(NX):
        for j in range(NX):
            s = out[i, j]
            for m in range(i):
                s -= LU[i, m] * out[m, j]
            out[i, j] = s
    for i in range(NX - 1, -1, -1):
        for j in range(NX):
            s = out[i, j]
            for m in range(i + 1, NX):
                s -= LU[i, m] * out[m, j]
            out[i, j] = s / LU[i, i]


# Newton convergence: every scaled increment |dY_i| / (ATOL_i + RTOL |Y_i|) below 1.
_ATOL = np.array([1.0e-7, 1.0e-9, 1.0, 1.0, 1.0])
_RTOL = 1.0e-9

# Scratch rows of an integrator workspace (`workspace()`): vectors of length NX.
_W_G = 0  # Newton residual
_W_B = 1  # scaled right-hand side
_W_Z = 2  # scaled solution
_W_DY = 3  # Newton increment
_W_ZERO = 4  # zeros (stage 1 has no explicit part)
_W_Y1 = 5  # stage 1 value
_W_F1 = 6  # f(Y1)
_W_A2 = 7  # explicit part of stage 2
_W_F2 = 8  # f(Y2)
_W_TRIAL = 9  # a sub-step's result before acceptance
W_JPT = 10  # the point at which J (the workspace Jacobian) was last evaluated (public: kernels.predict)
W_FPT = 11  # f at that point
W_KEY = 12  # [voltage, mode, 1 = the cached (point, f, J) is valid]
_W_YT = 13  # a damped Newton step's trial iterate
_W_GT = 14  # its residual
_W_ROWS = 15


@njit
def workspace() -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """Scratch arrays of the integrator kernels: (rows (15, 5), Newton matrix M (5, 5), Jacobian J (5, 5),
    pivots (5,)). Allocate once per loop and pass to the `*_into` kernels: no allocation per Newton step.

    The workspace also caches the last model evaluation: J = J(rows[W_JPT]), rows[W_FPT] = f(rows[W_JPT])
    for the voltage and mode in rows[W_KEY] (`eval_into`). A sub-step starts where the previous one's
    last Newton evaluation was, and the observer's predictor needs J at both ends of every sub-step: the
    cache answers those without evaluating the model again. One workspace serves one parameter vector p."""
    return np.zeros((_W_ROWS, NX)), np.zeros((NX, NX)), np.zeros((NX, NX)), np.zeros(NX, dtype=np.int64)


@njit_noalloc
def forget_evaluation(ws: FloatArray) -> None:
    """Invalidate the workspace's cached model evaluation: the next `eval_into` computes, as with a fresh
    `workspace()` (a reused workspace then gives bit for bit what a fresh one gives)."""
    ws[W_KEY, 2] = 0.0


@njit_noalloc
def same_point(a: FloatArray, b: FloatArray) -> bool:
    """a and b (5,) hold the same doubles bit for bit (signed zeros told apart; NaN never matches)."""
    same = True
    for i in range(NX):
        if not (a[i] == b[i] and math.copysign(1.0, a[i]) == math.copysign(1.0, b[i])):
            same = False
    return same


@njit_noalloc
def eval_into(
    y: FloatArray, voltage: float, mode: int, p: FloatArray, fy: FloatArray, ws: FloatArray, J: FloatArray
) -> None:
    """fy = f(y) and J = J(y) (model.rhs_jac_into), answered from the workspace cache when y, the voltage and
    the mode are bit for bit those of the last evaluation (the same function of the same inputs)."""
    key = ws[W_KEY]
    if (
        key[2] == 1.0
        and key[0] == voltage
        and math.copysign(1.0, key[0]) == math.copysign(1.0, voltage)
        and key[1] == mode
        and same_point(ws[W_JPT], y)
    ):
        f = ws[W_FPT]
        for i in range(NX):
            fy[i] = f[i]
        return
    rhs_jac_into(y, voltage, mode, p, True, fy, J)
    pt = ws[W_JPT]
    f = ws[W_FPT]
    for i in range(NX):
        pt[i] = y[i]
        f[i] = fy[i]
    key[0] = voltage
    key[1] = mode
    key[2] = 1.0


@njit_noalloc
def _solve_stage_into(
    x: FloatArray,
    a: FloatArray,
    hg: float,
    voltage: float,
    mode: int,
    p: FloatArray,
    y: FloatArray,
    fy: FloatArray,
    ws: FloatArray,
    M: FloatArray,
    J: FloatArray,
    piv: np.ndarray,
    damped: bool = False,
) -> bool:
    """Solve Y = x + a + hg f(Y) by Newton from Y = x + a, into y and fy = f(Y). Returns converged.

    damped: backtrack each Newton step until the scaled residual norm |S^-1 G(Y)|^2 decreases enough
    (Armijo), with up to `_MAX_DAMPED_NEWTON` iterations (module docstring: the fallback of a sub-step that
    no full-step iteration solved). Converged means the same in both: the full Newton increment is below
    the tolerance. Not converged: y is the last iterate and fy f at the iterate before it (what the step
    keeps then)."""
    dy = ws[_W_DY]
    for i in range(NX):
        y[i] = x[i] + a[i]
    if damped:
        return _solve_stage_damped_into(x, a, hg, voltage, mode, p, y, fy, ws, M, J, piv)
    for _ in range(_MAX_NEWTON):
        _newton_increment_into(y, x, a, hg, voltage, mode, p, fy, ws, M, J, piv)
        for i in range(NX):
            y[i] = y[i] - dy[i]
        done = True
        for i in range(NX):
            if abs(dy[i]) > _ATOL[i] + _RTOL * abs(y[i]):
                done = False
        finite = True
        for i in range(NX):
            if not math.isfinite(y[i]):
                finite = False
        if not finite:
            return False
        if done:
            # f at the solution; its Jacobian comes free with it (the next sub-step and the predictor reuse it).
            eval_into(y, voltage, mode, p, fy, ws, J)
            return True
    return False


@njit_noalloc
def _stage_residual_into(
    y: FloatArray,
    x: FloatArray,
    a: FloatArray,
    hg: float,
    voltage: float,
    mode: int,
    p: FloatArray,
    fy: FloatArray,
    g: FloatArray,
    ws: FloatArray,
    J: FloatArray,
) -> float:
    """fy = f(y) (and J, `eval_into`), the stage residual g = y - x - a - hg f(y); returns |S^-1 g|^2."""
    eval_into(y, voltage, mode, p, fy, ws, J)
    merit = 0.0
    for i in range(NX):
        g[i] = y[i] - x[i] - a[i] - hg * fy[i]
        merit += (g[i] / _SCALE[i]) ** 2
    return merit


@njit_noalloc
def _newton_increment_into(
    y: FloatArray,
    x: FloatArray,
    a: FloatArray,
    hg: float,
    voltage: float,
    mode: int,
    p: FloatArray,
    fy: FloatArray,
    ws: FloatArray,
    M: FloatArray,
    J: FloatArray,
    piv: np.ndarray,
) -> float:
    """fy = f(y), G = y - x - a - hg f(y) into ws[_W_G], the Newton increment dY = (I - hg J)^-1 G into
    ws[_W_DY] (both iterations of `_solve_stage_into`); returns |S^-1 G|^2 (the damped iteration's merit)."""
    g = ws[_W_G]
    b = ws[_W_B]
    z = ws[_W_Z]
    dy = ws[_W_DY]
    merit = _stage_residual_into(y, x, a, hg, voltage, mode, p, fy, g, ws, J)
    # Scaled Newton matrix S^-1 (I - hg J) S keeps pivoting meaningful across units.
    for i in range(NX):
        for j in range(NX):
            M[i, j] = -hg * J[i, j] * _SCALE[j] / _SCALE[i]
        M[i, i] += 1.0
    lu_factor_into(M, piv)
    for i in range(NX):
        b[i] = g[i] / _SCALE[i]
    lu_solve_into(M, piv, b, z)
    for i in range(NX):
        dy[i] = z[i] * _SCALE[i]
    return merit


@njit_noalloc
def _solve_stage_damped_into(
    x: FloatArray,
    a: FloatArray,
    hg: float,
    voltage: float,
    mode: int,
    p: FloatArray,
    y: FloatArray,
    fy: FloatArray,
    ws: FloatArray,
    M: FloatArray,
    J: FloatArray,
    piv: np.ndarray,
) -> bool:
    """The damped Newton iteration of `_solve_stage_into` from y (already x + a): each full increment dY is
    scaled by lam = 1, 1/2, 1/4, ... until phi(Y - lam dY) <= (1 - 2 c lam) phi(Y), phi = |S^-1 G|^2, c =
    `_ARMIJO` (dY is a descent direction of phi: grad phi . dY = 2 phi)."""
    dy = ws[_W_DY]
    yt = ws[_W_YT]
    gt = ws[_W_GT]
    ft = ws[_W_B]  # free while the trial points are evaluated (the increment is in dy already)
    for _ in range(_MAX_DAMPED_NEWTON):
        merit = _newton_increment_into(y, x, a, hg, voltage, mode, p, fy, ws, M, J, piv)
        done = True
        for i in range(NX):
            if abs(dy[i]) > _ATOL[i] + _RTOL * abs(y[i] - dy[i]):
                done = False
        if done:
            for i in range(NX):
                y[i] = y[i] - dy[i]
            eval_into(y, voltage, mode, p, fy, ws, J)
            finite = True
            for i in range(NX):
                if not math.isfinite(y[i]):
                    finite = False
            return finite
        lam = 1.0
        for _bt in range(_MAX_BACKTRACKS):
            for i in range(NX):
                yt[i] = y[i] - lam * dy[i]
            trial = _stage_residual_into(yt, x, a, hg, voltage, mode, p, ft, gt, ws, J)
            if math.isfinite(trial) and trial <= (1.0 - 2.0 * _ARMIJO * lam) * merit:
                break
            lam *= 0.5
        for i in range(NX):
            y[i] = yt[i]
            if not math.isfinite(y[i]):
                return False
    return False


@njit
def _solve_stage(
    x: FloatArray, a: FloatArray, hg: float, voltage: float, mode: int, p: FloatArray
) -> tuple[FloatArray, FloatArray, bool]:
    """Solve Y = x + a + hg f(Y) by Newton from Y = x + a. Returns (Y, f(Y), converged)."""
    ws, M, J, piv = workspace()
    y = np.empty(NX)
    fy = np.empty(NX)
    ok = _solve_stage_into(x, a, hg, voltage, mode, p, y, fy, ws, M, J, piv)
    return y, fy, ok


@njit_noalloc
def sdirk2_substep_into(
    x: FloatArray,
    voltage: float,
    mode: int,
    h: float,
    p: FloatArray,
    out: FloatArray,
    ws: FloatArray,
    M: FloatArray,
    J: FloatArray,
    piv: np.ndarray,
    damped: bool = False,
) -> bool:
    """One SDIRK2 step of length h (s) from x (shape (5,)) into out (not x). Returns converged.

    damped: solve both stages with the damped Newton iteration (`_solve_stage_into`)."""
    hg = h * GAMMA
    zero = ws[_W_ZERO]
    for i in range(NX):
        zero[i] = 0.0
    y1 = ws[_W_Y1]
    f1 = ws[_W_F1]
    ok1 = _solve_stage_into(x, zero, hg, voltage, mode, p, y1, f1, ws, M, J, piv, damped)
    if not ok1:
        for i in range(NX):
            out[i] = y1[i]
        return False
    a2 = ws[_W_A2]
    c2 = h * (1.0 - GAMMA)
    for i in range(NX):
        a2[i] = c2 * f1[i]
    ok2 = _solve_stage_into(x, a2, hg, voltage, mode, p, out, ws[_W_F2], ws, M, J, piv, damped)
    floor = p[_FLOOR]
    for i in range(2, NX):
        out[i] = max(out[i], floor)
    return ok2


@njit
def sdirk2_substep(x: FloatArray, voltage: float, mode: int, h: float, p: FloatArray) -> tuple[FloatArray, bool]:
    """One SDIRK2 step of length h (s) from x (shape (5,)). Returns (x_next, converged)."""
    ws, M, J, piv = workspace()
    out = np.empty(NX)
    ok = sdirk2_substep_into(x, voltage, mode, h, p, out, ws, M, J, piv)
    return out, ok


@njit_noalloc
def robust_substep_into(
    x: FloatArray,
    voltage: float,
    mode: int,
    h: float,
    p: FloatArray,
    xn: FloatArray,
    ws: FloatArray,
    M: FloatArray,
    J: FloatArray,
    piv: np.ndarray,
) -> None:
    """`robust_substep` into xn (may be x itself) with a caller-owned workspace."""
    t_left = h
    level = 0
    for i in range(NX):
        xn[i] = x[i]
    trial = ws[_W_TRIAL]
    while t_left > 1e-15 * h:
        hh = min(h / 2.0**level, t_left)
        ok = sdirk2_substep_into(xn, voltage, mode, hh, p, trial, ws, M, J, piv)
        if not ok and level >= _MAX_HALVINGS:  # no full-step iteration solved it: the damped one (module doc)
            ok = sdirk2_substep_into(xn, voltage, mode, hh, p, trial, ws, M, J, piv, True)
        if ok or level >= _MAX_HALVINGS:
            for i in range(NX):
                xn[i] = trial[i]
            t_left -= hh
        else:
            level += 1


@njit
def robust_substep(x: FloatArray, voltage: float, mode: int, h: float, p: FloatArray) -> FloatArray:
    """SDIRK2 over h, halving the step where Newton fails (iterative, no recursion in numba)."""
    ws, M, J, piv = workspace()
    xn = np.empty(NX)
    robust_substep_into(x, voltage, mode, h, p, xn, ws, M, J, piv)
    return xn


@njit_noalloc
def zoh_step_into(
    x: FloatArray,
    voltage: float,
    mode: int,
    dt: float,
    substeps: int,
    p: FloatArray,
    out: FloatArray,
    ws: FloatArray,
    M: FloatArray,
    J: FloatArray,
    piv: np.ndarray,
) -> None:
    """`zoh_step_kernel` into out (may be x itself) with a caller-owned workspace (`workspace()`)."""
    h = dt / substeps
    for i in range(NX):
        out[i] = x[i]
    for _ in range(substeps):
        robust_substep_into(out, voltage, mode, h, p, out, ws, M, J, piv)


@njit
def zoh_step_kernel(x: FloatArray, voltage: float, mode: int, dt: float, substeps: int, p: FloatArray) -> FloatArray:
    """Advance x over one ZOH interval dt (s) with `substeps` SDIRK2 steps."""
    ws, M, J, piv = workspace()
    xn = np.empty(NX)
    zoh_step_into(x, voltage, mode, dt, substeps, p, xn, ws, M, J, piv)
    return xn


@njit
def simulate_kernel(
    x0: FloatArray, voltages: FloatArray, modes: np.ndarray, dt: float, substeps: int, p: FloatArray
) -> FloatArray:
    """States at every ZOH boundary for a command sequence: returns shape (len(voltages) + 1, 5)."""
    n = voltages.shape[0]
    out = np.empty((n + 1, NX))
    out[0] = x0
    x = x0.copy()
    ws, M, J, piv = workspace()
    for k in range(n):
        zoh_step_into(x, voltages[k], modes[k], dt, substeps, p, x, ws, M, J, piv)
        out[k + 1] = x
    return out


def mode_for(voltage: float, hold: bool = False) -> int:
    """Valve mode for a command: hold (0), extension (+1, voltage >= 0) or retraction (-1)."""
    if hold:
        return 0
    return 1 if voltage >= 0.0 else -1


class ZohIntegrator:
    """Advances the plant state over fixed ZOH intervals.

    Parameters
    ----------
    params : PlantParams
    dt : float
        ZOH interval in s (the control period, 1e-3 in the seed).
    substeps : int
        SDIRK2 sub-steps per interval (accuracy vs cost, see docs/model.md).
    """

    def __init__(self, params: PlantParams, dt: float, substeps: int) -> None:
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt must be a positive finite number of seconds, got {dt!r}")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps!r}")
        self.params = params
        self.dt = float(dt)
        self.substeps = int(substeps)
        self._p = params.to_array()

    def step(self, x: FloatArray, voltage: float, mode: int | None = None) -> FloatArray:
        """State after one interval with the command held; `mode` defaults to the command's sign.

        x : shape (5,) [m/s, m, Pa, Pa, Pa]; voltage in V. Raises IntegrationError on a non-finite result.
        """
        m = mode_for(voltage) if mode is None else int(mode)
        xn = zoh_step_kernel(np.asarray(x, dtype=np.float64), float(voltage), m, self.dt, self.substeps, self._p)
        if not np.all(np.isfinite(xn)):
            raise IntegrationError(f"non-finite plant state after a step from {x!r} with {voltage!r} V")
        return xn

    def simulate(self, x0: FloatArray, voltages: FloatArray, modes: np.ndarray | None = None) -> FloatArray:
        """States at all interval boundaries, shape (n + 1, 5), for voltages of shape (n,)."""
        v = np.ascontiguousarray(voltages, dtype=np.float64)
        m = np.where(v >= 0.0, 1, -1).astype(np.int64) if modes is None else np.asarray(modes, dtype=np.int64)
        out = simulate_kernel(np.asarray(x0, dtype=np.float64), v, m, self.dt, self.substeps, self._p)
        if not np.all(np.isfinite(out)):
            raise IntegrationError("non-finite plant state in simulate()")
        return out
