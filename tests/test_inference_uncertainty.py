import math
import sys

import numpy as np
import pytest

from teleskill.inference import logdet_spread, normalise_uncertainty, skill_uncertainty
from teleskill.inference.uncertainty import log_determinants, uncertainty


def direct_xi(log_std):
    dets = np.prod(np.exp(np.asarray(log_std, dtype=np.float64)) ** 2, axis=1)
    return float(np.std(dets))


def test_matches_formula_on_hand_made_input():
    log_std = np.array([[0.0, 0.1, -0.2], [0.3, -0.1, 0.0], [-0.5, 0.2, 0.4], [0.1, 0.1, 0.1]])
    assert skill_uncertainty(log_std) == pytest.approx(direct_xi(log_std), rel=1e-12)
    # by hand: determinants are exp(2 * row sums)
    dets = np.exp(2 * log_std.sum(1))
    mean = dets.mean()
    assert skill_uncertainty(log_std) == pytest.approx(math.sqrt(((dets - mean) ** 2).mean()), rel=1e-12)


def test_random_inputs_match_formula():
    rng = np.random.default_rng(3)
    for _ in range(20):
        ls = rng.normal(0, 0.5, size=(64, 12))
        assert skill_uncertainty(ls) == pytest.approx(direct_xi(ls), rel=1e-9)
        assert logdet_spread(ls) == pytest.approx(float(np.std(2 * ls.sum(1))), rel=1e-12)


def test_identical_passes_give_zero():
    ls = np.tile(np.linspace(-3, 1.5, 12), (64, 1))
    assert skill_uncertainty(ls) == 0.0
    assert logdet_spread(ls) == 0.0


def test_extreme_log_std_no_overflow_or_nan():
    big = np.full((8, 12), 2.0)
    big[0] = 40.0  # log-det 960: exp overflows float64
    xi = skill_uncertainty(big)
    assert math.isfinite(xi) and xi == sys.float_info.max
    tiny = np.full((8, 12), -10.0)
    tiny[1] = -9.0
    xi_t = skill_uncertainty(tiny)
    # determinants ~exp(-240), exp(-216): direct product underflows only in the naive formula
    expected = math.exp(2 * -9.0 * 12) * np.std(np.exp(log_determinants(tiny) - 2 * -9.0 * 12))
    assert math.isfinite(xi_t) and xi_t > 0 and xi_t == pytest.approx(expected, rel=1e-12)
    assert skill_uncertainty(np.full((4, 12), -np.inf)) == 0.0
    inf_row = np.zeros((4, 3))
    inf_row[2, 0] = np.inf
    assert skill_uncertainty(inf_row) == sys.float_info.max
    assert logdet_spread(inf_row) == sys.float_info.max


def test_nan_and_shape_are_rejected():
    with pytest.raises(ValueError, match="NaN"):
        skill_uncertainty(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="shape"):
        skill_uncertainty(np.zeros(12))
    with pytest.raises(ValueError, match="measure"):
        uncertainty(np.zeros((2, 2)), "variance")


def test_xi_hat_range_and_monotone_in_spread():
    rng = np.random.default_rng(0)
    base = rng.normal(0, 1, size=(64, 12))
    prev = -1.0
    for spread in (0.0, 0.01, 0.05, 0.1, 0.2, 0.4):
        ls = spread * base
        xi_hat = normalise_uncertainty(skill_uncertainty(ls), eps=2e-3)
        assert 0.0 <= xi_hat < 1.0
        assert xi_hat > prev or (spread == 0.0 and xi_hat == 0.0)
        prev = xi_hat
    assert normalise_uncertainty(sys.float_info.max, 5e-3) < 1.0
    assert normalise_uncertainty(100.0, 2e-3) == pytest.approx(1 - math.exp(-0.2), rel=1e-12)
    with pytest.raises(ValueError):
        normalise_uncertainty(-1.0, 2e-3)
