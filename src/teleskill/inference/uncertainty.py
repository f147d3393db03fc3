"""MC-dropout skill uncertainty (paper section III-B, equations 24-25).

For each of the K dropout passes of the skill prior, the skill ``z ~ N(mu_k, diag(sigma_k^2))`` has
the covariance determinant ``|Sigma_k| = prod_j sigma_kj^2``. The skill uncertainty is the standard
deviation (ddof 0) of the K determinants, ``xi = std({|Sigma_1|, ..., |Sigma_K|})``, normalised to
``xi_hat = 1 - exp(-eps * xi)``.

The determinants are formed in log space (``log|Sigma_k| = 2 * sum_j log sigma_kj``) and exponentiated
relative to their maximum ``m``: ``std(exp(l)) = exp(m) * std(exp(l - m))``, so 12-dimensional
products of variances neither overflow nor underflow on the way.
"""

from __future__ import annotations

import math
import sys

import numpy as np
import numpy.typing as npt

#: the largest finite float; returned where the true value of ``xi`` would overflow.
FLOAT_MAX = sys.float_info.max
_LOG_FLOAT_MAX = math.log(FLOAT_MAX)
#: the largest value below 1.0, the upper end of ``xi_hat`` (kept strictly below 1).
_XI_HAT_MAX = float(np.nextafter(1.0, 0.0))


def _log_dets(log_std: npt.ArrayLike) -> np.ndarray:
    a = np.asarray(log_std, dtype=np.float64)
    if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"log_std must have shape (K, nz) with K, nz >= 1, got {a.shape}")
    if np.isnan(a).any():
        raise ValueError("log_std contains NaN: the skill prior produced an invalid output; hold the robot")
    return 2.0 * a.sum(axis=1)


def log_determinants(log_std: npt.ArrayLike) -> np.ndarray:
    """Log-determinants of the K diagonal skill covariances.

    Args:
        log_std: log standard deviations of the K MC-dropout passes, shape (K, nz).

    Returns:
        ``log|Sigma_k| = 2 * sum_j log_std_kj``, shape (K,).

    Raises:
        ValueError: wrong shape or NaN values.
    """
    return _log_dets(log_std)


def skill_uncertainty(log_std: npt.ArrayLike) -> float:
    """The paper's skill uncertainty ``xi``: std (ddof 0) of the K covariance determinants.

    Args:
        log_std: log standard deviations of the K passes, shape (K, nz) (numpy array, list, or CPU
            tensor).

    Returns:
        ``xi >= 0`` as a finite float. Where the exact value exceeds the float range (log-determinants
        above ~709) or a variance is infinite, the result is :data:`FLOAT_MAX` (errs towards caution).
        K identical passes give exactly 0.

    Raises:
        ValueError: ``log_std`` is not (K, nz) or contains NaN.
    """
    logdet = _log_dets(log_std)
    if np.isnan(logdet).any() or (logdet == math.inf).any():  # an infinite variance: maximal doubt
        return FLOAT_MAX
    m = float(logdet.max())
    if m == -math.inf:  # every variance is zero
        return 0.0
    rel_std = float(np.std(np.exp(logdet - m)))
    if rel_std == 0.0:
        return 0.0
    log_xi = m + math.log(rel_std)
    if log_xi >= _LOG_FLOAT_MAX:
        return FLOAT_MAX
    return math.exp(log_xi)


def logdet_spread(log_std: npt.ArrayLike) -> float:
    """Alternative uncertainty measure: std (ddof 0) of the K log-determinants ``log|Sigma_k|``.

    Less dominated by the single widest pass than :func:`skill_uncertainty`; scale is in nats.

    Args:
        log_std: log standard deviations of the K passes, shape (K, nz).

    Returns:
        A finite float ``>= 0`` (:data:`FLOAT_MAX` when a variance is infinite, or when some
        determinants are zero and others not).

    Raises:
        ValueError: ``log_std`` is not (K, nz) or contains NaN.
    """
    logdet = _log_dets(log_std)
    if np.isnan(logdet).any() or (logdet == math.inf).any():
        return FLOAT_MAX
    if (logdet == -math.inf).any():
        return 0.0 if (logdet == -math.inf).all() else FLOAT_MAX
    return float(min(np.std(logdet), FLOAT_MAX))


def uncertainty(log_std: npt.ArrayLike, measure: str = "det_std") -> float:
    """Dispatch on the configured measure: ``"det_std"`` (the paper) or ``"logdet_std"``.

    Args:
        log_std: shape (K, nz).
        measure: name of the measure.

    Returns:
        ``xi`` under that measure.
    """
    if measure == "det_std":
        return skill_uncertainty(log_std)
    if measure == "logdet_std":
        return logdet_spread(log_std)
    raise ValueError(f"unknown uncertainty measure {measure!r}; use 'det_std' or 'logdet_std'")


def normalise_uncertainty(xi: float, eps: float) -> float:
    """Normalised skill uncertainty ``xi_hat = 1 - exp(-eps * xi)``.

    Args:
        xi: skill uncertainty, ``>= 0``.
        eps: scale, ``>= 0`` (paper 2e-3; the authors' code 5e-3; see ``teleskill calibrate``).

    Returns:
        ``xi_hat`` in [0, 1); values that would round to 1.0 are returned as the float just below 1.

    Raises:
        ValueError: negative or NaN ``xi`` or ``eps``.
    """
    if not (xi >= 0.0) or not (eps >= 0.0):
        raise ValueError(f"xi and eps must be >= 0 (got xi={xi}, eps={eps})")
    with np.errstate(over="ignore"):
        prod = float(np.float64(eps) * np.float64(xi))
    if math.isnan(prod):  # 0 * inf
        prod = 0.0
    return min(-math.expm1(-prod), _XI_HAT_MAX)
