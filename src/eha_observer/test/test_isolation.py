"""Sensor-fault isolation core (eha_observer.bank, eha_observer.isolation) without ROS.

- the CUSUM recursions equal a plain-Python transcription of the formulas (docstring of eha_observer.bank);
- the GOS decision by hand on built statistics (signature, consistency, ambiguity, isolated rows);
- a bank member is the EKBUIO without its row, bit for bit (an Ekbuio stepped with that row missing);
- on the closed-loop test bench with seeded noise: a pressure fault is isolated to its sensor, the main observer
  then carries the member's state and afterwards equals an EKBUIO that never had that row;
- configuration errors name the parameter.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from eha_observer import bank
from eha_observer.config import load_params
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.errors import ObserverConfigError
from eha_observer.isolation import MEMBER_ROWS, IsolatingObserver, IsolationConfig, SensorIsolator
from eha_observer.supervisor import SupervisedObserver
from eha_observer.testbench import simulate
from eha_plant_sim.faults import GainFault, StuckFault


def _reference_cusum(
    z: np.ndarray, zn: np.ndarray, delta: float, clip: float, lam: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gp = gn = gv = 0.0
    prev = math.nan
    out = np.zeros((z.size, 3))
    for k, (zk, znk) in enumerate(zip(z, zn, strict=True)):
        if math.isfinite(zk):
            zc = min(max(zk, -clip), clip)
            gp = max(0.0, gp + delta * zc - delta**2 / 2)
            gn = max(0.0, gn - delta * zc - delta**2 / 2)
            if math.isfinite(prev):
                e2 = (znk - prev) ** 2 / 2
                gv = max(0.0, gv - math.log(lam) / 2 - e2 * (1 / lam - 1) / 2)
            prev = znk
        out[k] = gp, gn, gv
    return out[:, 0], out[:, 1], out[:, 2]


def test_cusum_recursions_match_the_formulas() -> None:
    rng = np.random.default_rng(3)
    n = 400
    z = rng.standard_normal((n, 3, 4))
    z[100:150, 1, 2] += 2.5  # a mean shift on one stream
    z[200:260, 2, 3] = 0.7  # a frozen stream
    z[300, 0, 1] = np.nan  # a missing sample
    z[350, 1, 1] = 40.0  # an outlier: clipped to 4 sigma
    # The variance test reads the residual in sensor-noise units: here z with a slowly varying offset (a
    # prediction error the increments cancel) and its own frozen stretch.
    zn = 1.3 * z + np.linspace(0.0, 5.0, n)[:, None, None]
    zn[200:260, 2, 3] = 0.9
    gp, gn, gv = (np.zeros((3, 4)) for _ in range(3))
    zprev = np.full((3, 4), np.nan)
    got = np.zeros((n, 3, 4, 3))
    for k in range(n):
        bank.cusum_update(z[k], zn[k], zprev, gp, gn, gv, 2.0, 4.0, math.log(0.1), 10.0)
        got[k, ..., 0], got[k, ..., 1], got[k, ..., 2] = gp, gn, gv
    for i in range(3):
        for c in range(1, 4):
            ref = _reference_cusum(z[:, i, c], zn[:, i, c], 2.0, 4.0, 0.1)
            for j in range(3):
                np.testing.assert_allclose(got[:, i, c, j], ref[j], rtol=1e-12, atol=1e-12)
    assert np.all(got[:, :, 0] == 0.0)  # the position row is not tested here (d^s is)
    assert got[149, 1, 2, 0] > 20.0 and got[259, 2, 3, 2] > 30.0  # both faults exceed the default thresholds


def _stats(alarms: dict[tuple[int, int], str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    gp, gn, gv = (np.zeros((3, 4)) for _ in range(3))
    for (i, c), kind in alarms.items():
        {"+": gp, "-": gn, "v": gv}[kind][i, c] = 100.0
    return gp, gn, gv


ROWS = np.array(MEMBER_ROWS, dtype=np.int64)
NONE = np.zeros(4, dtype=np.bool_)


def test_decision_follows_the_gos_signature() -> None:
    # Fault on Ph (row 2, member 1): every member sees row 2, member 1 is consistent.
    sig = {(0, 2): "+", (1, 2): "+", (2, 2): "+"}
    assert bank.decide(*_stats(sig), 20.0, 30.0, 0.5, ROWS, NONE) == (2, bank.REASON_MEAN)
    # A frozen P1 (variance test only).
    sig = {(0, 1): "v", (1, 1): "v", (2, 1): "v"}
    assert bank.decide(*_stats(sig), 20.0, 30.0, 0.5, ROWS, NONE) == (1, bank.REASON_VARIANCE)
    # Member blind to Ph also alarms on Pr: not consistent -> no isolation (maybe a fault it cannot explain).
    sig = {(0, 2): "+", (1, 2): "+", (2, 2): "+", (1, 3): "-"}
    assert bank.decide(*_stats(sig), 20.0, 30.0, 0.5, ROWS, NONE) == (-1, 0)
    # ... also when its Pr statistic is above half the threshold without an alarm (consistency 0.5).
    gp, gn, gv = _stats({(0, 2): "+", (1, 2): "+", (2, 2): "+"})
    gn[1, 3] = 11.0
    assert bank.decide(gp, gn, gv, 20.0, 30.0, 0.5, ROWS, NONE) == (-1, 0)
    gn[1, 3] = 9.0
    assert bank.decide(gp, gn, gv, 20.0, 30.0, 0.5, ROWS, NONE) == (2, bank.REASON_MEAN)
    # Only the blind member sees it: not the GOS signature (the others use the sensor and must see it too).
    sig = {(1, 2): "+"}
    assert bank.decide(*_stats(sig), 20.0, 30.0, 0.5, ROWS, NONE) == (-1, 0)
    # P1 and Ph off in a pattern no single sensor explains ((b) of one contradicts (c) of the other): wait.
    sig = {(i, c): "+" for i in range(3) for c in (1, 2)}
    sig.pop((0, 2))
    sig.pop((1, 1))
    gp, gn, gv = _stats(sig)
    gp[0, 2] = gp[1, 1] = 0.0
    assert bank.decide(gp, gn, gv, 20.0, 30.0, 0.5, ROWS, NONE) == (-1, 0)
    # P1 already isolated: a Ph fault is decided among the rest (member 0's alarms are ignored).
    iso = np.array([False, True, False, False])
    sig = {(1, 2): "+", (2, 2): "+", (0, 2): "+", (1, 1): "+"}
    assert bank.decide(*_stats(sig), 20.0, 30.0, 0.5, ROWS, iso) == (2, bank.REASON_MEAN)
    # Below the thresholds nothing happens.
    gp, gn, gv = _stats({(0, 2): "+", (1, 2): "+", (2, 2): "+"})
    assert bank.decide(gp * 0.19, gn, gv, 20.0, 30.0, 0.5, ROWS, NONE) == (-1, 0)


@pytest.fixture(scope="module")
def bench_run():  # type: ignore[no-untyped-def]
    """6 s of the closed-loop test bench (sine, seeded noise), healthy sensors."""
    return simulate("sine", 6.0, [], seed=5, feedback="truth")


@pytest.mark.parametrize("row", MEMBER_ROWS)
def test_a_bank_member_is_the_ekbuio_without_its_row(bench_run, row: int) -> None:  # type: ignore[no-untyped-def]
    sim = bench_run
    Y, U, V = sim.measured, sim.u_prev, sim.valid
    main = make_observer()
    iso = SensorIsolator()
    # The member's Q: the main observer's with the pressure entries raised to the model uncertainty
    # (isolation.member_process_noise), written out here in Pa^2/s.
    q = list(main.config.process_noise)
    for i in (2, 3, 4):
        q[i] = max(q[i], iso.config.pressure_process_noise)
    ref = make_observer(dataclasses.replace(main.config, process_noise=tuple(q)), main.params)
    assert ref.config.process_noise[2] == 3.0e12
    kappa = FaultDetector().config.kappa
    for k in range(3000):
        e = main.step(Y[k], V[k], float(U[k]))
        iso.step(main, e, False, Y[k], V[k], float(U[k]), kappa)
        v = V[k].copy()
        v[row] = False
        r = ref.step(Y[k], v, float(U[k])) if k else ref.initialize(Y[k], V[k])
        member = MEMBER_ROWS.index(row)
        np.testing.assert_array_equal(iso._Xb[member], r.state)
    assert not iso.ignored.any()


def _bank_residuals(sim, config: IsolationConfig, n: int = 3000) -> np.ndarray:  # type: ignore[no-untyped-def]
    """z (n, 3 members, 4 rows) of a SensorIsolator beside the main observer over the first n samples."""
    Y, U, V = sim.measured, sim.u_prev, sim.valid
    main = make_observer()
    iso = SensorIsolator(config)
    kappa = FaultDetector().config.kappa
    out = []
    for k in range(n):
        e = main.step(Y[k], V[k], float(U[k]))
        iso.step(main, e, False, Y[k], V[k], float(U[k]), kappa)
        out.append(iso._z.copy())
    return np.array(out)


def test_members_follow_the_rows_they_use_with_the_pressure_model_uncertainty(bench_run) -> None:  # type: ignore[no-untyped-def]
    """With the seed's Q alone the pressure states are the model's (prior std ~0.001 bar against 2 bar of sensor
    noise): every member predicts every sensor the same way, blind or not, and the bank cannot tell which sensor
    a residual belongs to. With the members' pressure process noise (isolation.pressure_process_noise) a member
    that uses sensor s tracks it, and its residual on s differs from the blind member's prediction of s."""
    seed_q = _bank_residuals(bench_run, IsolationConfig(pressure_process_noise=0.0))[2000:]
    members = _bank_residuals(bench_run, IsolationConfig())[2000:]
    for i, row in enumerate(MEMBER_ROWS):
        others = [j for j in range(3) if j != i]
        blind_z = seed_q[:, i, row]
        seed_diff = [np.abs(seed_q[:, j, row] - blind_z) for j in others]
        assert max(float(np.nanmedian(d)) for d in seed_diff) < 0.01
        assert max(float(np.nanpercentile(d, 99)) for d in seed_diff) < 0.05  # measured 0.013-0.023
        blind_z = members[:, i, row]
        for j in others:
            diff = np.abs(members[:, j, row] - blind_z)
            assert float(np.nanmedian(diff)) > 0.1, (row, j)
    # Healthy sensors: the members' residuals stay standard normal (the filter is consistent), std within 15 %.
    z = members[:, :, 1:].reshape(-1)
    assert 0.85 < float(np.nanstd(z)) < 1.15


def _isolate_run(faults, seed: int):  # type: ignore[no-untyped-def]
    sim = simulate("sine", 4.0, faults, seed=seed, feedback="truth")
    obs = make_observer()
    fdi = IsolatingObserver(SupervisedObserver(obs, FaultDetector()), SensorIsolator())
    rows = []
    for k in range(sim.measured.shape[0]):
        out, res = fdi.process(sim.measured[k], sim.valid[k], float(sim.u_prev[k]))
        assert res is not None and out.estimate is not None
        rows.append((out.estimate.state.copy(), res.isolated.copy(), res.newly))
    return sim, fdi, rows


@pytest.mark.parametrize(("sensor", "row"), [("p1", 1), ("p_head", 2), ("p_rod", 3)], ids=["p1", "p_head", "p_rod"])
def test_a_stuck_pressure_sensor_is_isolated_and_the_observer_reconfigured(sensor: str, row: int) -> None:
    onset = 3.0
    sim, fdi, rows = _isolate_run([StuckFault(name="f", sensor=sensor, start=onset)], seed=7)
    t = np.arange(len(rows)) * 1e-3
    isolated = np.array([r[1] for r in rows])
    first = int(np.flatnonzero(isolated[:, row])[0])
    assert onset <= t[first] <= onset + 0.1, t[first]
    assert not isolated[:first].any() and not np.delete(isolated, row, axis=1).any()  # nothing else, ever
    assert rows[first][2] == (row,)
    assert fdi.isolator.ignored.tolist() == [r == row for r in range(4)]
    # The reconfiguration is "keep the state, drop the row": the main observer equals an EKBUIO that got every
    # row up to the isolation (the faulty readings included: with the seed's Q they hardly move it) and the
    # row no more from the next sample on.
    ref = make_observer()
    for k in range(first + 1):
        e = ref.step(sim.measured[k], sim.valid[k], float(sim.u_prev[k]))
        np.testing.assert_array_equal(e.state, rows[k][0])
    for k in range(first + 1, len(rows)):
        v = sim.valid[k].copy()
        v[row] = False
        e = ref.step(sim.measured[k], v, float(sim.u_prev[k]))
        np.testing.assert_array_equal(e.state, rows[k][0])
    err = np.abs(np.array([r[0][1] for r in rows]) - sim.truth[:, 1])
    assert err[first:].max() <= 0.005


def _gapped_run(valid):  # type: ignore[no-untyped-def]
    sim = simulate("sine", 1.5, seed=9, feedback="truth")
    fdi = IsolatingObserver(SupervisedObserver(make_observer(), FaultDetector()), SensorIsolator())
    isolated = []
    for k in range(sim.measured.shape[0]):
        v = sim.valid[k] & valid[k]
        _out, res = fdi.process(np.where(v, sim.measured[k], np.nan), v, float(sim.u_prev[k]))
        assert res is not None
        isolated.append(res.isolated.copy())
    return np.array(isolated), fdi


def test_a_silent_sensor_is_isolated_but_a_gap_of_the_whole_sample_is_no_sensors_fault() -> None:
    n, d = 1500, IsolationConfig().dropout_samples
    # P_rod silent from sample 1000 while the others report: isolated after exactly dropout_samples samples.
    valid = np.ones((n, 4), dtype=bool)
    valid[1000:, 3] = False
    isolated, fdi = _gapped_run(valid)
    first = int(np.flatnonzero(isolated[:, 3])[0])
    assert first == 1000 + d - 1, first  # the d-th sample without it
    assert fdi.last is not None and fdi.last.reason[3] == bank.REASON_NO_DATA
    assert not np.delete(isolated, 3, axis=1).any()
    # Every channel missing at once (a realtime plant that overran, a transport gap), for 3 x dropout_samples
    # samples, twice: the bank keeps predicting, and no sensor is isolated for it.
    valid = np.ones((n, 4), dtype=bool)
    valid[600 : 600 + 3 * d] = False
    valid[900 : 900 + 3 * d] = False
    isolated, fdi = _gapped_run(valid)
    assert not isolated.any(), np.argwhere(isolated)[:3]


def test_gain_fault_on_head_pressure_is_isolated_by_the_mean_test() -> None:
    _sim, fdi, rows = _isolate_run([GainFault(name="f", sensor="p_head", start=3.0, value=0.5)], seed=8)
    isolated = np.array([r[1] for r in rows])
    k = int(np.flatnonzero(isolated[:, 2])[0])
    assert 3000 <= k <= 3100 and fdi.last is not None
    assert fdi.last.reason[2] == bank.REASON_MEAN and fdi.last.names == ("p_head",)


def test_configuration_errors_name_the_parameter() -> None:
    with pytest.raises(ObserverConfigError, match=r"isolation\.variance_ratio"):
        IsolationConfig(variance_ratio=1.0)
    with pytest.raises(ObserverConfigError, match=r"isolation\.dropout_samples"):
        IsolationConfig(dropout_samples=0)
    with pytest.raises(ObserverConfigError, match=r"isolation\.mean_threshold"):
        IsolationConfig(mean_threshold=-1.0)
    with pytest.raises(ObserverConfigError, match=r"isolation\.consistency_ratio"):
        IsolationConfig(consistency_ratio=0.0)
    with pytest.raises(ObserverConfigError, match=r"need mean_shift < 2 residual_clip"):
        IsolationConfig(mean_shift=9.0, residual_clip=4.0)
    cfg = IsolationConfig.from_params(load_params())
    assert cfg == IsolationConfig()  # config/observer.yaml holds the documented defaults
