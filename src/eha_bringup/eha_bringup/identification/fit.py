"""Multiple-shooting simulation-error fit of the plant parameters (docs/identification.md "Method").

The recordings are cut into shooting windows of `window_s` seconds. Every window is simulated with the
compiled plant model from its own initial state (its "shooting node": piston position and the three
pressures; the velocity relaxes within 0.1 ms and starts at 0) and the recorded applied inputs. The fitted
windows share the parameters theta; their node states are nuisance unknowns fitted with them. The cost is
the simulation (output) error, each channel weighted by its sensor noise (estimated from the data), so the
estimate is the maximum-likelihood one for white Gaussian sensor noise (Ljung 1999, ch. 7) and a window's
error cannot grow without bound as in single shooting (Bock & Plitt 1984). Every fourth window is held out:
after the fit only its node state is fitted (parameters fixed) and the NRMSE per channel computed there.

Standard errors: cov(theta) = s^2 (J_theta^T (I - P_Z) J_theta)^-1 with J the (central-difference) Jacobian
of the weighted residuals at the solution, P_Z the projection onto the node-state columns (the node states
are eliminated, not ignored) and s^2 the residual variance. A parameter the data do not determine (zero
sensitivity, a numerically singular direction, a correlation with another beyond `max_correlation`) is fixed
at its base value and
named with the reason, and the others are fitted again without it. A parameter determined, but with a
relative standard error above `max_rel_std_error`, stays free (fixing it at a base value that is off would
bias the others) and is named "poorly determined" with its estimate. The windows are simulated with
`model.simulate_outputs` (the plant's scheme with a smooth Newton stopping rule, see its module).
"""

from __future__ import annotations

import itertools
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from eha_bringup.identification.data import CHANNELS, IdData
from eha_bringup.identification.errors import IdentificationDataError, IdentificationError
from eha_bringup.identification.model import Parametrisation, modes_of, simulate_outputs
from eha_bringup.identification.options import FitOptions
from eha_plant_sim.config import PlantParams

FloatArray = npt.NDArray[np.float64]
Progress = Callable[[str], None]

# Node-state unknowns of a window: x_p [m], P1, P_h, P_r [Pa], scaled to order 1.
_NODE_SCALE = np.array([1e-3, 1e5, 1e5, 1e5])
# Forward-difference step on the scaled unknowns (order 1). Not smaller: the integrator's sub-step halving at
# valve switches makes the simulation non-smooth at the 1e-5 level (docs/identification.md "Method").
_FD_REL = 1e-2


@dataclass(frozen=True)
class Window:
    """Samples k0..k1 of bag `bag`: the node state at k0, the inputs u[k0+1..k1], outputs k0..k1."""

    bag: int
    k0: int
    k1: int
    voltage: FloatArray  # (k1 - k0,)
    modes: npt.NDArray[np.int64]
    y: FloatArray  # (k1 - k0 + 1, 4)
    dt: float

    @property
    def n_out(self) -> int:
        return self.k1 - self.k0 + 1


def make_windows(data: Sequence[IdData], window_s: float) -> list[Window]:
    """Cut every stretch of every bag into windows of ~window_s (a remainder < half a window joins the last)."""
    out: list[Window] = []
    for b, d in enumerate(data):
        per = max(round(window_s / d.sample_period), 10)
        for s in d.stretches:
            steps = s.n - 1
            if steps < 10:
                continue
            count = max(1, round(steps / per))
            edges = np.linspace(s.start, s.stop - 1, count + 1).round().astype(int)
            for k0, k1 in itertools.pairwise(edges.tolist()):
                u = d.voltage[k0 + 1 : k1 + 1]
                out.append(
                    Window(
                        b, int(k0), int(k1), u, modes_of(u, d.hold[k0 + 1 : k1 + 1]), d.y[k0 : k1 + 1], d.sample_period
                    )
                )
    return out


def noise_std(data: Sequence[IdData]) -> FloatArray:
    """Sensor noise std per channel from the data: MAD of first differences / (0.6745 sqrt 2) (robust to the
    signal's own steps and transients)."""
    diffs: list[list[FloatArray]] = [[] for _ in CHANNELS]
    for d in data:
        for s in d.stretches:
            seg = d.y[s.start : s.stop]
            for c in range(len(CHANNELS)):
                dy = np.diff(seg[:, c])
                diffs[c].append(dy[np.isfinite(dy)])
    out = np.empty(len(CHANNELS))
    for c, name in enumerate(CHANNELS):
        a = np.concatenate(diffs[c]) if diffs[c] else np.zeros(0)
        if a.size < 10:
            raise IdentificationDataError(f"too few consecutive samples of {name} to estimate its noise")
        mad = float(np.median(np.abs(a - np.median(a))))
        sigma = mad / (0.6745 * math.sqrt(2.0))
        if not sigma > 0.0:
            # A quantised or noise-free channel: one resolution step of the data instead of zero weight.
            nz = np.abs(a[a != 0.0])
            sigma = float(nz.min()) if nz.size else 1e-6
        out[c] = sigma
    return out


def _initial_node(w: Window) -> FloatArray:
    head = w.y[: min(50, w.n_out)]
    z = np.empty(4)
    for c in range(4):
        col = head[: 50 if c == 0 else 5, c]
        col = col[np.isfinite(col)]
        if col.size == 0:
            col = w.y[:, c][np.isfinite(w.y[:, c])]
        z[c] = (float(np.mean(col)) if c == 0 else float(np.median(col))) if col.size else 0.0
    z[1:] = np.maximum(z[1:], 0.0)
    return z / _NODE_SCALE


_POOL: list[ThreadPoolExecutor] = []


def _pool() -> ThreadPoolExecutor:
    """Threads over the windows: the compiled simulation releases the GIL (eha_common.jit, nogil)."""
    if not _POOL:
        _POOL.append(ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)), thread_name_prefix="eha-id"))
    return _POOL[0]


class _Problem:
    """Residuals and grouped finite-difference Jacobian of one set of windows (windows simulated in threads)."""

    def __init__(
        self,
        windows: Sequence[Window],
        param: Parametrisation,
        sigma: FloatArray,
        substeps: int,
        fit_theta: bool,
        theta_fixed: FloatArray | None = None,
    ) -> None:
        self.windows = list(windows)
        self.param = param
        self.sigma = sigma
        self.substeps = substeps
        self.fit_theta = fit_theta
        self.theta_fixed = theta_fixed
        self.m = len(param.names) if fit_theta else 0
        self.masks = [np.isfinite(w.y) for w in self.windows]
        self.targets = [np.where(mk, w.y, 0.0) / sigma for w, mk in zip(self.windows, self.masks, strict=True)]
        self.rows = [int(mk.size) for mk in self.masks]
        self.offsets = np.concatenate([[0], np.cumsum(self.rows)]).astype(int)
        self.n_res = int(self.offsets[-1])

    def split(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        theta = x[: self.m] if self.fit_theta else np.asarray(self.theta_fixed)
        z = x[self.m :].reshape(len(self.windows), 4)
        return theta, z

    def _window_res(self, i: int, p: FloatArray, z: FloatArray) -> FloatArray:
        w = self.windows[i]
        x0 = np.zeros(5)
        x0[1:] = z * _NODE_SCALE
        yh = simulate_outputs(x0, w.voltage, w.modes, w.dt, self.substeps, p)
        r = np.where(self.masks[i], yh / self.sigma, 0.0) - self.targets[i]
        r[~np.isfinite(r)] = 1e6  # a diverged simulation: a large finite residual keeps the solver in bounds
        out: FloatArray = r.reshape(-1)
        return out

    def residuals(self, x: FloatArray) -> FloatArray:
        theta, z = self.split(x)
        p = self.param.packed(theta)
        return np.concatenate(list(_pool().map(lambda i: self._window_res(i, p, z[i]), range(len(self.windows)))))

    def jacobian(self, x: FloatArray, r0: FloatArray, central: bool = False) -> FloatArray:
        """Finite-difference Jacobian of the weighted residuals at x (r0 = residuals(x)): forward differences
        (what steers the solver), or central ones (`central`: error O(h^2) instead of O(h), twice the
        simulations; what the standard errors and the identifiability decision use, `identify`)."""
        theta, z = self.split(x)
        nz = 4 * len(self.windows)
        J = np.zeros((self.n_res, self.m + nz))
        for j in range(self.m):
            h = _FD_REL * max(1.0, abs(theta[j]))
            th = theta.copy()
            th[j] += h
            up = self.residuals(np.concatenate([th, z.reshape(-1)]))
            if central:
                th[j] -= 2.0 * h
                J[:, j] = (up - self.residuals(np.concatenate([th, z.reshape(-1)]))) / (2.0 * h)
            else:
                J[:, j] = (up - r0) / h
        # Node states: window i's state moves only window i's rows, so one simulation of all windows gives
        # the column of component c of every window at once (Curtis, Powell & Reid 1974 grouping).
        p = self.param.packed(theta)
        for c in range(4):
            hs = _FD_REL * np.maximum(1.0, np.abs(z[:, c]))
            zz = z.copy()
            zz[:, c] += hs
            cols = list(_pool().map(lambda i, zz=zz: self._window_res(i, p, zz[i]), range(len(self.windows))))
            if central:
                zm = z.copy()
                zm[:, c] -= hs
                down = list(_pool().map(lambda i, zm=zm: self._window_res(i, p, zm[i]), range(len(self.windows))))
            for i, col in enumerate(cols):
                a, b = self.offsets[i], self.offsets[i + 1]
                if central:
                    J[a:b, self.m + 4 * i + c] = (col - down[i]) / (2.0 * hs[i])
                else:
                    J[a:b, self.m + 4 * i + c] = (col - r0[a:b]) / hs[i]
        return J


def _theta_information(J: FloatArray, prob: _Problem) -> FloatArray:
    """J_theta^T (I - P_Z) J_theta: the parameters' information with every window's node state eliminated."""
    m = prob.m
    Jt = J[:, :m]
    info = np.zeros((m, m))
    for i in range(len(prob.windows)):
        a, b = prob.offsets[i], prob.offsets[i + 1]
        Jz = J[a:b, m + 4 * i : m + 4 * i + 4]
        Jw = Jt[a:b]
        U, s, _ = np.linalg.svd(Jz, full_matrices=False)
        keep = s > (s[0] if s.size else 0.0) * 1e-8
        U = U[:, keep]
        R = Jw - U @ (U.T @ Jw)
        info += R.T @ R
    return info


@dataclass
class Assessment:
    free: list[str]  # kept free in the fit: the identifiable ones and the imprecise ones
    identifiable: list[str]  # free and within the precision limit
    imprecise: dict[str, str]  # free, determined but not to the precision limit: name -> why
    reasons: dict[str, str]  # structurally not identifiable (fixed at the base value): name -> why
    std_error: dict[str, float]  # physical units, the free ones
    correlation: FloatArray  # over `free`


def assess(
    info: FloatArray,
    s2: float,
    theta: FloatArray,
    param: Parametrisation,
    candidates: Sequence[str],
    opts: FitOptions,
) -> Assessment:
    """Drop, one at a time, the worst parameter that the data cannot determine (zero sensitivity, a singular
    direction, a correlation beyond the limit) until none is left; of the rest, name those whose relative
    standard error exceeds the limit (module docstring)."""
    names = list(param.names)
    active = [n for n in names if n in candidates]
    reasons: dict[str, str] = {}
    while active:
        idx = [names.index(n) for n in active]
        sub = info[np.ix_(idx, idx)]
        d = np.sqrt(np.maximum(np.diag(sub), 0.0))
        if not np.all(d > 0.0):
            for n, dd in zip(active, d, strict=True):
                if not dd > 0.0:
                    reasons[n] = "the data do not depend on it at all (zero sensitivity: no excitation)"
            active = [n for n, dd in zip(active, d, strict=True) if dd > 0.0]
            continue
        corr_info = sub / np.outer(d, d)
        evals, evecs = np.linalg.eigh(corr_info)
        if evals[0] < 1e-10 * max(evals[-1], 1e-300):
            worst = int(np.argmax(np.abs(evecs[:, 0])))
            reasons[active[worst]] = (
                f"in a singular direction of the information matrix (condition {evals[-1] / max(evals[0], 1e-300):.3g})"
            )
            active.pop(worst)
            continue
        cov = s2 * np.linalg.inv(sub)
        se_theta = np.sqrt(np.maximum(np.diag(cov), 0.0))
        th = theta[idx]
        rel = se_theta / np.maximum(np.abs(th), 1e-12)
        corr = cov / np.outer(se_theta, se_theta)
        np.fill_diagonal(corr, 0.0)
        i_c, j_c = np.unravel_index(int(np.argmax(np.abs(corr))), corr.shape)
        if abs(corr[i_c, j_c]) > opts.max_correlation:
            drop = int(i_c) if rel[i_c] >= rel[j_c] else int(j_c)
            other = int(j_c) if drop == i_c else int(i_c)
            reasons[active[drop]] = (
                f"correlated with {active[other]} (correlation {corr[i_c, j_c]:+.3f}, limit {opts.max_correlation:g}): "
                "the data cannot separate them"
            )
            active.pop(drop)
            continue
        np.fill_diagonal(corr, 1.0)
        imprecise = {
            n: (
                f"standard error {100 * rel[k]:.3g} % of the value (limit {100 * opts.max_rel_std_error:g} %): "
                "too little excitation for it"
            )
            for k, n in enumerate(active)
            if rel[k] > opts.max_rel_std_error
        }
        return Assessment(
            list(active),
            [n for n in active if n not in imprecise],
            imprecise,
            reasons,
            {n: float(se_theta[k] * param.scale[names.index(n)]) for k, n in enumerate(active)},
            corr,
        )
    return Assessment([], [], {}, reasons, {}, np.zeros((0, 0)))


@dataclass
class FitResult:
    names: list[str]  # identified
    values: dict[str, float]  # identified, physical units
    std_error: dict[str, float]
    correlation: dict[str, dict[str, float]]
    not_identifiable: dict[str, str]
    poorly_determined: dict[str, tuple[float, float]]  # not identifiable to the precision limit: (value, std error)
    params: PlantParams  # the fitted model: base with every free parameter's estimate (identified and poorly
    # determined ones; the overlay)
    nrmse: dict[str, float]  # held-out windows, identified model
    nrmse_nominal: dict[str, float]  # held-out windows, base model
    noise_floor: dict[str, float]  # sensor noise std / signal std on the held-out windows (best reachable)
    noise_std: dict[str, float]
    fit_windows: int
    holdout_windows: int
    iterations: int
    residual_scale: float  # sqrt of the weighted residual variance (1 = the noise explains the residuals)
    holdout: list[tuple[Window, FloatArray, FloatArray]] = field(default_factory=list)  # (window, identified, base)


def _solve(
    prob: _Problem,
    x0: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    progress: Progress | None,
    what: str,
    max_iterations: int,
    first: tuple[FloatArray, FloatArray] | None = None,
    ftol: float = 1e-5,
    xtol: float = 1e-6,
) -> tuple[FloatArray, FloatArray, int]:
    """least_squares (trust-region reflective, bounds) with our Jacobian; returns (x, residuals, iterations).

    first : (residuals, J) already computed at x0 (the start-point assessment), used instead of recomputing.
    """
    cache: dict[str, FloatArray] = {}
    if first is not None:
        cache["x"], cache["r"], cache["jx"], cache["J"] = x0.copy(), first[0], x0.copy(), first[1]
    t_start = time.perf_counter()
    count = [0]

    def fun(x: FloatArray) -> FloatArray:
        r = prob.residuals(x)
        cache["x"], cache["r"] = x.copy(), r
        return r

    def jac(x: FloatArray) -> FloatArray:
        r0 = cache["r"] if "x" in cache and np.array_equal(cache["x"], x) else prob.residuals(x)
        count[0] += 1
        if progress is not None:
            progress(
                f"{what}: iteration {count[0]}, cost {0.5 * float(r0 @ r0):.6g}, {time.perf_counter() - t_start:.1f} s"
            )
        if "jx" in cache and np.array_equal(cache["jx"], x):
            return cache["J"]
        J = prob.jacobian(x, r0)
        cache["jx"], cache["J"] = x.copy(), J
        return J

    res = least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lower, upper),
        method="trf",
        x_scale=1.0,
        max_nfev=max_iterations,
        xtol=xtol,
        ftol=ftol,
        gtol=1e-8,
    )
    if progress is not None:
        progress(f"{what}: stopped after {res.nfev} evaluations, cost {float(res.cost):.6g}: {res.message}")
    x = np.asarray(res.x)
    r = np.asarray(res.fun) if "x" in cache and np.array_equal(cache["x"], x) else fun(x)
    return x, r, count[0]


def _nrmse(pairs: Sequence[tuple[FloatArray, FloatArray]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for c, name in enumerate(CHANNELS):
        ys = [y[:, c] for y, _ in pairs]
        yh = [h[:, c] for _, h in pairs]
        y = np.concatenate(ys)
        h = np.concatenate(yh)
        ok = np.isfinite(y) & np.isfinite(h)
        den = float(np.sqrt(np.sum((y[ok] - y[ok].mean()) ** 2)))
        out[name] = float(np.sqrt(np.sum((y[ok] - h[ok]) ** 2)) / den) if den > 0.0 else math.nan
    return out


def identify(
    data: Sequence[IdData],
    base: PlantParams,
    names: Sequence[str],
    opts: FitOptions,
    progress: Progress | None = None,
) -> FitResult:
    """Fit `names` of `base` to the recordings. Raises NotIdentifiableError-free: not identifiable parameters are
    listed in the result (an empty `names` there means none was)."""
    opts.check()
    if not data:
        raise IdentificationError("no recording given")
    dts = {round(d.sample_period, 9) for d in data}
    if len(dts) > 1:
        raise IdentificationDataError(f"the bags have different sample periods {sorted(dts)} s; identify them apart")
    windows = make_windows(data, opts.window_s)
    if len(windows) < 2:
        raise IdentificationDataError(
            f"{sum(d.duration for d in data):.2f} s of usable data give {len(windows)} window(s) of "
            f"{opts.window_s:g} s; "
            "identification needs at least two (one is held out for validation)"
        )
    hold_idx = [i for i in range(len(windows)) if i % opts.holdout_every == opts.holdout_every - 1]
    if not hold_idx:
        hold_idx = [len(windows) - 1]
    fit_w = [w for i, w in enumerate(windows) if i not in hold_idx]
    hold_w = [windows[i] for i in hold_idx]
    sigma = noise_std(data)
    param = Parametrisation.of(base, tuple(names))
    m = len(param.names)
    theta = param.theta0
    z0 = np.concatenate([_initial_node(w) for w in fit_w])
    prob = _Problem(fit_w, param, sigma, opts.substeps, True)
    # 1. Sensitivity at the start point: parameters the data do not depend on are named before any fit.
    z = z0
    if progress is not None:
        progress(f"{len(fit_w)} fit windows + {len(hold_w)} held out, {prob.n_res} residuals, {m} parameters")
    x = np.concatenate([theta, z])
    r = prob.residuals(x)
    J = prob.jacobian(x, r)
    s2 = float(r @ r) / max(prob.n_res - J.shape[1], 1)
    assessment = assess(_theta_information(J, prob), s2, theta, param, param.names, opts)
    reasons = dict(assessment.reasons)
    candidates = list(assessment.free)
    first: tuple[FloatArray, FloatArray] | None = (r, J)
    iterations = 0
    # 2. Fit the candidates; any the data cannot determine at the optimum (zero sensitivity, singular, correlated
    # beyond the limit) is reset to its base value, named, and the rest fitted again (each round removes at least
    # one, so at most m rounds). A parameter determined, but not to the precision limit, stays free: fixing it at
    # a base value that is off would bias every other estimate; it is named and its estimate reported apart.
    while candidates:
        active = np.array([n in candidates for n in param.names])
        sub = Parametrisation(
            param.base.replace(
                **{n: float(theta[i] * param.scale[i]) for i, n in enumerate(param.names) if not active[i]}
            ),
            tuple(n for n in param.names if n in candidates),
            param.scale[active],
            param.lower[active],
            param.upper[active],
        )
        sprob = _Problem(fit_w, sub, sigma, opts.substeps, True)
        x0 = np.concatenate([theta[active], z])
        lo = np.concatenate([sub.lower, np.full(z.size, -np.inf)])
        hi = np.concatenate([sub.upper, np.full(z.size, np.inf)])
        if first is not None and not active.all():
            keep = np.concatenate([active, np.ones(z.size, dtype=np.bool_)])
            first = (first[0], first[1][:, keep])
        xs, r, its = _solve(
            sprob, np.clip(x0, lo, hi), lo, hi, progress, "fit", opts.max_iterations, first, opts.ftol, opts.xtol
        )
        # The standard errors and the identifiability decision take a central-difference Jacobian at the
        # solution: the forward one steers the solver well enough, but on the simulation's valve-switch kinks
        # it left the load's standard error a factor 3 apart (1.25 vs 3.98 N) between two solutions that
        # differ only by the BLAS thread count's rounding, one of them 4.4 standard errors from the truth.
        J = sprob.jacobian(xs, r, central=True)
        first = None
        iterations += its
        theta = theta.copy()
        theta[active] = xs[: len(sub.names)]
        z = xs[len(sub.names) :]
        s2 = float(r @ r) / max(sprob.n_res - J.shape[1], 1)
        assessment = assess(_theta_information(J, sprob), s2, xs[: len(sub.names)], sub, sub.names, opts)
        if len(assessment.free) == len(sub.names):
            break
        for n, why in assessment.reasons.items():
            reasons[n] = why
            i = list(param.names).index(n)
            theta[i] = param.theta0[i]
        candidates = list(assessment.free)
    if not candidates:
        assessment = Assessment([], [], {}, reasons, {}, np.zeros((0, 0)))
    names_all = list(param.names)

    def value(n: str) -> float:
        i = names_all.index(n)
        return float(theta[i] * param.scale[i])

    ident = list(assessment.identifiable)
    values = {n: value(n) for n in ident}
    imprecise = {n: (value(n), assessment.std_error[n]) for n in assessment.imprecise}
    for n, why in assessment.imprecise.items():
        reasons[n] = f"{why} (estimate {imprecise[n][0]:.6g} +- {imprecise[n][1]:.3g})"
    free = list(assessment.free)
    final = base.replace(**{n: value(n) for n in free}) if free else base
    fi = [free.index(n) for n in ident]
    corr = {
        a: {b: float(assessment.correlation[fi[i], fi[j]]) for j, b in enumerate(ident)} for i, a in enumerate(ident)
    }
    # 2. Held-out windows: only their node states are fitted, the parameters fixed (identified, then base).
    holdout: list[tuple[Window, FloatArray, FloatArray]] = []
    pairs_id: list[tuple[FloatArray, FloatArray]] = []
    pairs_base: list[tuple[FloatArray, FloatArray]] = []
    for w in hold_w:
        sims = []
        for pp in (final, base):
            fixed = Parametrisation(pp, (), np.zeros(0), np.zeros(0), np.zeros(0))
            hp = _Problem([w], fixed, sigma, opts.substeps, False, np.zeros(0))
            zx, _r, _its = _solve(hp, _initial_node(w), np.full(4, -np.inf), np.full(4, np.inf), None, "", 20)
            x0s = np.zeros(5)
            x0s[1:] = zx * _NODE_SCALE
            sims.append(simulate_outputs(x0s, w.voltage, w.modes, w.dt, opts.substeps, pp.to_array()))
        holdout.append((w, sims[0], sims[1]))
        pairs_id.append((w.y, sims[0]))
        pairs_base.append((w.y, sims[1]))
    ys = np.concatenate([w.y for w in hold_w])
    floor = {
        name: float(sigma[c] / np.nanstd(ys[:, c])) if np.nanstd(ys[:, c]) > 0 else math.nan
        for c, name in enumerate(CHANNELS)
    }
    return FitResult(
        names=ident,
        values=values,
        std_error={n: assessment.std_error[n] for n in ident},
        correlation=corr,
        poorly_determined=imprecise,
        not_identifiable={n: reasons[n] for n in param.names if n in reasons and n not in ident},
        params=final,
        nrmse=_nrmse(pairs_id),
        nrmse_nominal=_nrmse(pairs_base),
        noise_floor=floor,
        noise_std={name: float(sigma[c]) for c, name in enumerate(CHANNELS)},
        fit_windows=len(fit_w),
        holdout_windows=len(hold_w),
        iterations=iterations,
        residual_scale=math.sqrt(s2),
        holdout=holdout,
    )


def stderr_progress(prefix: str) -> Progress:
    def emit(text: str) -> None:
        print(f"{prefix}: {text}", file=sys.stderr, flush=True)

    return emit
