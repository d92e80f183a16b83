"""Healthy sensor model: channel order, seeded draw order, noise statistics, R_k defaults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eha_common.errors import ParameterError
from eha_common.schema import default_params
from eha_plant_sim.sensors import CHANNELS, SensorModel, SensorNoise, channel_index

X = np.array([0.05, 0.25, 1.2e6, 8.0e5, 3.0e5])  # [v m/s, x m, P1 Pa, Ph Pa, Pr Pa]
NOISE = SensorNoise(position_std=0.015, p1_std=2e5, p_head_std=2e5, p_rod_std=2e5)


def test_defaults_are_the_seed_rk_in_si_units() -> None:
    d = default_params("plant_sim")
    noise = SensorNoise(d["sensors.position_std"], d["sensors.p1_std"], d["sensors.p_head_std"], d["sensors.p_rod_std"])
    # R_k = diag(.001^2, .015^2, 2^2, 2^2, 2): rows 1-4 are position [m^2] and three pressures [bar^2]
    rk_rows = np.array([0.015**2, 2.0**2, 2.0**2, 2.0**2])
    bar2_to_pa2 = np.array([1.0, 1e10, 1e10, 1e10])
    np.testing.assert_allclose(noise.variances(), rk_rows * bar2_to_pa2, rtol=1e-12)


def test_one_draw_of_four_per_sample_in_channel_order() -> None:
    model = SensorModel(NOISE, np.random.default_rng(7))
    ref = np.random.default_rng(7)
    for _ in range(3):
        expected = X[[1, 2, 3, 4]] + NOISE.stds() * ref.standard_normal(4)
        np.testing.assert_array_equal(model.read(X), expected)


def test_zero_std_reads_truth_and_keeps_the_stream_aligned() -> None:
    quiet = SensorModel(SensorNoise(0.0, 0.0, 0.0, 0.0), np.random.default_rng(3))
    np.testing.assert_array_equal(quiet.read(X), X[1:])
    quiet.set_noise(NOISE)
    ref = np.random.default_rng(3)
    ref.standard_normal(4)  # the first sample's draw was consumed although its std was 0
    np.testing.assert_array_equal(quiet.read(X), X[1:] + NOISE.stds() * ref.standard_normal(4))


def test_noise_statistics_with_a_fixed_seed() -> None:
    n = 20000
    model = SensorModel(NOISE, np.random.default_rng(2016))
    err = np.array([model.read(X) for _ in range(n)]) - X[1:]
    std = NOISE.stds()
    # mean within 4 standard errors sigma / sqrt(n); std within 2 % (std error of a std: 1/sqrt(2n) = 0.5 %)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * std / math.sqrt(n))
    np.testing.assert_allclose(err.std(axis=0), std, rtol=0.02)
    # channels independent: |correlation| below 4 / sqrt(n)
    corr = np.corrcoef(err.T)
    assert np.all(np.abs(corr[np.triu_indices(4, 1)]) < 4 / math.sqrt(n))


def test_bad_noise_and_channel_names_are_rejected() -> None:
    with pytest.raises(ParameterError, match=r"sensors\.p_rod_std"):
        SensorNoise(0.015, 2e5, 2e5, -1.0)
    with pytest.raises(ParameterError, match="unknown sensor 'velocity'"):
        channel_index("velocity")
    assert [channel_index(c) for c in CHANNELS] == [0, 1, 2, 3]
