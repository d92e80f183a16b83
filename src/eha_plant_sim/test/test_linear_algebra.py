"""The integrator's 5 x 5 LU kernels (also the observer's resolvents): against numpy's LAPACK solve and
inverse, the factorisation's P A = L U, and the multi-column inverse equal bit for bit to one solve per column."""

from __future__ import annotations

import numpy as np
import pytest

from eha_plant_sim.integrator import lu_factor_into, lu_inverse_into, lu_solve_into
from eha_plant_sim.model import NX


def _matrices() -> list[np.ndarray]:
    """Well-conditioned random 5 x 5 (seeded), one that needs a row swap at every column, and an
    integrator-like Newton matrix I - h gamma J with entries over twelve decades."""
    rng = np.random.default_rng(20261224)
    out = [np.eye(NX) + 0.4 * rng.standard_normal((NX, NX)) for _ in range(20)]
    swap = np.fliplr(np.eye(NX)) + 1e-3 * rng.standard_normal((NX, NX))  # zero-ish diagonal: pivoting needed
    out.append(swap)
    stiff = np.eye(NX) - 1e-4 * np.diag([1e3, 1.0, 1e7, 1e8, 1e8]) @ (rng.standard_normal((NX, NX)) + 3 * np.eye(NX))
    out.append(stiff)
    return out


@pytest.mark.parametrize("index", range(22))
def test_solve_matches_lapack(index: int) -> None:
    A = _matrices()[index]
    b = np.random.default_rng(index).standard_normal(NX)
    LU = A.copy()
    piv = np.zeros(NX, dtype=np.int64)
    lu_factor_into(LU, piv)
    y = np.empty(NX)
    lu_solve_into(LU, piv, b, y)
    expected = np.linalg.solve(A, b)
    cond = np.linalg.cond(A)
    assert np.allclose(y, expected, rtol=0.0, atol=1e-13 * cond * np.max(np.abs(expected)))
    # P A = L U: rows piv of A, L unit lower (strictly lower part of LU), U upper.
    L = np.tril(LU, -1) + np.eye(NX)
    U = np.triu(LU)
    assert np.allclose(A[piv], L @ U, rtol=0.0, atol=1e-14 * np.max(np.abs(A)) * NX)
    assert sorted(piv.tolist()) == list(range(NX))


def test_partial_pivoting_takes_the_largest_entry() -> None:
    # Column 0's largest magnitude is in row 3: it becomes the first pivot, the multipliers are <= 1.
    A = np.eye(NX)
    A[0, 0] = 1e-12
    A[3, 0] = -2.0
    LU = A.copy()
    piv = np.zeros(NX, dtype=np.int64)
    lu_factor_into(LU, piv)
    assert piv[0] == 3
    assert np.all(np.abs(np.tril(LU, -1)) <= 1.0)


@pytest.mark.parametrize("index", range(22))
def test_inverse_is_the_column_solves_bit_for_bit(index: int) -> None:
    A = _matrices()[index]
    LU = A.copy()
    piv = np.zeros(NX, dtype=np.int64)
    lu_factor_into(LU, piv)
    inv = np.empty((NX, NX))
    lu_inverse_into(LU, piv, inv)
    col = np.empty(NX)
    for j in range(NX):
        e = np.zeros(NX)
        e[j] = 1.0
        lu_solve_into(LU, piv, e, col)
        assert inv[:, j].tobytes() == col.tobytes()  # the same operations in the same order
    cond = np.linalg.cond(A)
    ref = np.linalg.inv(A)
    assert np.allclose(inv, ref, rtol=0.0, atol=1e-13 * cond * np.max(np.abs(ref)))
    assert np.allclose(inv @ A, np.eye(NX), rtol=0.0, atol=1e-12 * cond)


def test_inverse_into_a_strided_view() -> None:
    # The observer's resolvents write into 5 x 5 views of 6 x 6 workspace slots.
    A = _matrices()[0]
    LU = A.copy()
    piv = np.zeros(NX, dtype=np.int64)
    lu_factor_into(LU, piv)
    slot = np.full((NX + 1, NX + 1), 7.0)
    lu_inverse_into(LU, piv, slot[:NX, :NX])
    contiguous = np.empty((NX, NX))
    lu_inverse_into(LU, piv, contiguous)
    assert slot[:NX, :NX].tobytes() == contiguous.tobytes()
    assert np.all(slot[NX, :] == 7.0) and np.all(slot[:, NX] == 7.0)  # nothing outside the view written
