"""benchmarks/bench_uncertainty.py's statistics: AUROC, paired bootstrap, class means."""

import importlib.util
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_uncertainty", ROOT / "benchmarks" / "bench_uncertainty.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_auroc_counts_ordered_pairs_and_ties_half(bench):
    signal = np.array([0.9, 0.8, 0.1, 0.2])
    assert bench.auroc(signal, np.array([True, True, False, False])) == 1.0
    assert bench.auroc(signal, np.array([False, False, True, True])) == 0.0
    assert bench.auroc(np.ones(4), np.array([True, False, True, False])) == 0.5
    assert np.isnan(bench.auroc(signal, np.zeros(4, dtype=bool)))


def test_paired_intervals_hold_their_values(bench):
    rng = np.random.default_rng(0)
    error = rng.random(60)
    good, noise = error + 0.3 * rng.random(60), rng.random(60)
    (rho_good,), (rho_noise,) = bench.paired_intervals((bench.spearman,), [good, noise], error, np.random.default_rng(1))
    for value, low, high in (rho_good, rho_noise):
        assert low <= value <= high
    assert rho_good[0] > 0.7 and rho_noise[1] < 0 < rho_noise[2]


def test_class_means_leave_no_within_class_signal(bench):
    classes = np.array([0, 0, 1, 1, 1])
    values = np.array([1.0, 3.0, 10.0, 20.0, 30.0])
    np.testing.assert_allclose(bench.class_means(values, classes), [2, 2, 20, 20, 20])
