"""Fig. 5 rotation validation: the sweep leaves the Table I limits and the constrained angles never do."""

import numpy as np

from teleskill.constraints import MODE_LIMITS
from teleskill.evaluation.rotation_validation import RotationSweepConfig, rotation_validation, validate_mode


def test_sweep_exceeds_limits_and_constraint_holds():
    res = rotation_validation(RotationSweepConfig(amplitude_deg=120.0, segment_s=2.0, rate_hz=20.0))
    for mode, m in res["modes"].items():
        assert len(m["t"]) == 120
        assert m["max_violation_deg"] < 1e-6
        assert 0.0 < m["clipped_fraction"] < 1.0
        for j, a in enumerate(("alpha", "beta", "gamma")):
            lo, hi = MODE_LIMITS[mode].angles_deg()[j]
            c = np.array(m["constrained"][a])
            assert c.min() >= lo - 1e-6 and c.max() <= hi + 1e-6
        inp = np.array(m["input"]["beta"])
        lo, hi = MODE_LIMITS[mode].beta
        assert inp.min() < lo or inp.max() > hi  # the operator really left the limits


def test_inside_limits_passes_unchanged():
    from teleskill.evaluation.rotation_validation import nominal_orientation

    q = nominal_orientation("downward")
    m = validate_mode("downward", np.array([q, q]))
    assert m["clipped_fraction"] == 0.0
    assert m["input"]["alpha"] == m["constrained"]["alpha"]
