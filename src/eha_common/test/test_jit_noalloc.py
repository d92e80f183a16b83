"""eha_common.jit.njit_noalloc: the same numbers as njit, no runtime (an allocation is refused when the
kernel compiles, naming the cause), and the per-sample kernels of the plant, the observer and the fused loop
compiled that way."""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt
import pytest
from numba.core.errors import NumbaError

from eha_common.jit import njit, njit_noalloc


def _scaled_update(x: npt.NDArray[np.float64], rows: npt.NDArray[np.float64], k: float) -> bool:
    # Views, loops and several exits: the pattern whose reference counting numba's pruning leaves in place.
    a = rows[0]
    b = rows[1]
    for i in range(x.shape[0]):
        if not math.isfinite(b[i]):
            return False
        a[i] = a[i] * k + b[i] / 3.0
        x[i] -= a[i] * 1e-3
    return x[0] < 1e300


with_runtime = njit(_scaled_update)
without_runtime = njit_noalloc(_scaled_update)


def _allocates(x: npt.NDArray[np.float64]) -> float:
    y = x.copy()
    return float(y[0])


def test_same_numbers_bit_for_bit() -> None:
    rng = np.random.default_rng(7)
    for _ in range(20):
        x0 = rng.standard_normal(6)
        rows0 = rng.standard_normal((3, 6)) * 10.0 ** rng.integers(-8, 8)
        xa, ra = x0.copy(), rows0.copy()
        xb, rb = x0.copy(), rows0.copy()
        for _ in range(50):
            assert with_runtime(xa, ra, 1.0 + 1e-9) == without_runtime(xb, rb, 1.0 + 1e-9)
        assert xa.tobytes() == xb.tobytes() and ra.tobytes() == rb.tobytes()
    rows = np.ones((2, 6))
    rows[1, 2] = math.nan
    assert not without_runtime(np.zeros(6), rows, 1.0)


compiled_only = pytest.mark.skipif(bool(numba.config.DISABLE_JIT), reason="NUMBA_DISABLE_JIT: nothing is compiled")


@compiled_only
def test_allocating_kernel_is_refused_when_it_compiles() -> None:
    kernel = njit_noalloc(_allocates)
    with pytest.raises(NumbaError, match="NRT required but not enabled"):
        kernel(np.ones(3))


@compiled_only
def test_per_sample_kernels_run_without_the_runtime() -> None:
    from eha_bringup.scenario import fused_kernels
    from eha_observer import bank, kernels
    from eha_plant_sim import integrator, model

    per_sample = [
        model.rhs_jac_into,
        model.valve_flow,
        integrator.eval_into,
        integrator.lu_factor_into,
        integrator.lu_solve_into,
        integrator.lu_inverse_into,
        integrator.zoh_step_into,
        integrator.robust_substep_into,
        kernels.step,
        kernels.predict_into,
        kernels.update_into,
        kernels.resolvent_into,
        kernels.joseph_update,
        bank.bank_step,
        bank.cusum_update,
        fused_kernels.observer_step,
        fused_kernels.isolator_step,
        fused_kernels.controller_step,
        fused_kernels.switch_select,
    ]
    with_nrt = [k.py_func.__qualname__ for k in per_sample if k.targetoptions.get("_nrt", True)]
    assert with_nrt == []
    # The loops and allocating conveniences keep the runtime (they create the arrays the kernels fill).
    for allocating in (integrator.simulate_kernel, kernels.run, kernels.predict, fused_kernels.closed_loop_kernel):
        assert allocating.targetoptions.get("_nrt", True)
