"""Eigenvalues, poles and zeros come out in one canonical order whatever order LAPACK gives
them in, and last-bit differences do not reorder them."""

import numpy as np
import pytest

from quadmodel.control import lq
from quadmodel.model import linear, spectrum

VALUES = np.array([0.5, 0.3 + 0.4j, 0.3 - 0.4j, -0.5, 0.5j, -0.5j, 0.9, 0.1 + 0.2j,
                   0.1 - 0.2j, 0.0])


def test_largest_magnitude_first_then_angle_positive_imaginary_first():
    np.testing.assert_array_equal(
        spectrum.canonical_order(VALUES),
        [0.9, -0.5, 0.5j, 0.3 + 0.4j, 0.5, 0.3 - 0.4j, -0.5j, 0.1 + 0.2j, 0.1 - 0.2j, 0.0])


@pytest.mark.parametrize("seed", range(5))
def test_any_input_order_gives_the_same_order(seed):
    shuffled = np.random.default_rng(seed).permutation(VALUES)
    np.testing.assert_array_equal(spectrum.canonical_order(shuffled),
                                  spectrum.canonical_order(VALUES))


def test_last_bit_differences_do_not_reorder():
    """Another machine's eigenvalues differ in the last bits: each value keeps its place."""
    rng = np.random.default_rng(1)
    here = spectrum.canonical_order(VALUES)
    for _ in range(20):
        noisy = VALUES * (1 + 4e-16 * rng.standard_normal(VALUES.size))
        there = spectrum.canonical_order(rng.permutation(noisy))
        np.testing.assert_allclose(there, here, rtol=0, atol=1e-15)
    # a pole at 0 computed as -1e-17 with an imaginary part of rounding noise stays last
    with_noise = np.append(VALUES[:-1], [-1e-17 + 1e-19j])
    assert spectrum.canonical_order(with_noise)[-1] == -1e-17 + 1e-19j


def test_input_is_not_modified_and_empty_is_empty():
    v = VALUES.copy()
    spectrum.canonical_order(v)
    np.testing.assert_array_equal(v, VALUES)
    assert spectrum.canonical_order([]).size == 0


def test_the_designs_report_their_poles_in_canonical_order(p):
    disc = linear.discrete(p)
    d = lq.design(p)
    for poles in (d.regulator_poles, spectrum.eigenvalues(disc.A - d.L @ disc.C),
                  spectrum.poles(disc), spectrum.zeros(linear.subsystem(disc, "S_phi", "phi"))):
        np.testing.assert_array_equal(poles, spectrum.canonical_order(poles))
    magnitude = np.abs(d.regulator_poles)
    assert np.all(np.diff(magnitude) <= 1e-9)
