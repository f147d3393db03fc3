import math

import numpy as np
import pytest

from teleskill.inference import calibrate_eps, normalise_uncertainty
from teleskill.inference.calibrate import summarise


def test_quantile_maps_to_level():
    rng = np.random.default_rng(1)
    xis = rng.lognormal(0.0, 1.0, size=500)
    eps = calibrate_eps(xis, quantile=0.95, level=0.5)
    assert normalise_uncertainty(float(np.quantile(xis, 0.95)), eps) == pytest.approx(0.5, rel=1e-12)
    frac_above = np.mean([normalise_uncertainty(x, eps) > 0.5 for x in xis])
    assert frac_above == pytest.approx(0.05, abs=0.01)
    assert calibrate_eps(xis * 10, 0.95, 0.5) == pytest.approx(eps / 10)


def test_median_cap():
    xis = np.r_[np.full(60, 10.0), np.full(40, 11.0)]  # median close to the 0.95 quantile
    free = calibrate_eps(xis, 0.95, 0.5)
    capped = calibrate_eps(xis, 0.95, 0.5, median_max=0.1)
    assert capped < free
    assert normalise_uncertainty(float(np.median(xis)), capped) == pytest.approx(0.1)
    res = summarise(xis, "det_std", 64, 0.95, 0.5, 0.1)
    assert res.capped_by_median and res.eps == pytest.approx(capped)
    assert res.median_xi_hat == pytest.approx(0.1)
    assert math.isclose(res.xi_quantiles["q50"], 10.0)


def test_bad_inputs():
    with pytest.raises(ValueError, match="no MC-dropout spread"):
        calibrate_eps(np.zeros(10), 0.95, 0.5)
    with pytest.raises(ValueError):
        calibrate_eps([1.0, np.nan], 0.95, 0.5)
    with pytest.raises(ValueError):
        calibrate_eps([1.0], 0.95, 1.0)
    with pytest.raises(ValueError):
        calibrate_eps([], 0.95, 0.5)
