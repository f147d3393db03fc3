import numpy as np
import pytest

from teleskill.inference.ensemble import ensemble_chunks
from teleskill.spaces import ACTION_SLICES


def chunk(h, seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(0.0, 0.05, size=(h, 9))
    q = rng.normal(0.0, 0.05, size=(h, 4))
    q[:, 3] = 1.0
    a[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    a[:, 7] = rng.choice([-1.0, 1.0], size=h)
    a[:, 8] = 0.0
    return a


def test_weight_zero_or_no_tail_returns_the_new_chunk():
    new = chunk(10, 0)
    np.testing.assert_array_equal(ensemble_chunks(new, None, 0.5), new)
    np.testing.assert_array_equal(ensemble_chunks(new, chunk(5, 1), 0.0), new)
    np.testing.assert_array_equal(ensemble_chunks(new, np.zeros((0, 9)), 0.5), new)


def test_overlap_is_mixed_and_the_rest_kept():
    new, old = chunk(10, 0), chunk(5, 1)
    new[0, 8] = 1.0  # a mode switch in the new chunk stays as it is
    out = ensemble_chunks(new, old, 0.25)
    dpos, grip = ACTION_SLICES["dpos"], ACTION_SLICES["grip"]
    np.testing.assert_allclose(out[:5, dpos], 0.75 * new[:5, dpos] + 0.25 * old[:, dpos])
    np.testing.assert_allclose(out[:5, grip], 0.75 * new[:5, grip] + 0.25 * old[:, grip])
    np.testing.assert_array_equal(out[5:], new[5:])
    np.testing.assert_array_equal(out[:, 8], new[:, 8])
    np.testing.assert_allclose(np.linalg.norm(out[:, 3:7], axis=1), 1.0)
    # a longer tail than the chunk mixes only the chunk's length
    assert ensemble_chunks(chunk(3, 2), chunk(6, 3), 0.5).shape == (3, 9)


def test_quaternions_are_mixed_on_one_hemisphere():
    new, old = chunk(2, 0), chunk(2, 0)
    old[:, 3:7] *= -1.0  # the same rotations, written with the other sign
    out = ensemble_chunks(new, old, 0.5)
    np.testing.assert_allclose(out[:, 3:7], new[:, 3:7], atol=1e-12)


def test_bad_inputs_are_refused():
    with pytest.raises(ValueError):
        ensemble_chunks(np.zeros((4, 8)), None, 0.5)
    with pytest.raises(ValueError):
        ensemble_chunks(chunk(4, 0), np.zeros((2, 3)), 0.5)
    with pytest.raises(ValueError):
        ensemble_chunks(chunk(4, 0), chunk(2, 1), 1.0)
