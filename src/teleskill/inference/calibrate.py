"""Choose ``eps`` of ``xi_hat = 1 - exp(-eps * xi)`` from the uncertainty seen on in-distribution data.

The paper fixes ``eps = 2e-3`` for its model; ``xi`` depends on the network and the data, so a fixed
value can make the robot always or never cautious. ``teleskill calibrate`` runs the K MC-dropout passes
on states and images of the repository's episodes and picks ``eps`` so that the ``quantile`` of the
in-distribution ``xi`` maps to ``level``:

    ``eps = -ln(1 - level) / Q_quantile(xi)``

optionally capped so that the median in-distribution ``xi_hat`` stays at or below ``median_max``
(the robot runs near full speed on states like the training data). The result is stored beside the
checkpoint in ``calibration.json`` (the weights and ``config.json`` are not touched).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from teleskill.cameras.views import view_frames, view_names
from teleskill.inference.conformal_band import (
    conformal_rank,
    conformal_threshold,
    false_alarm_bound,
    fit_band,
)
from teleskill.inference.uncertainty import normalise_uncertainty
from teleskill.spaces import start_action

#: file written by ``teleskill calibrate`` beside a checkpoint's weights.
CALIBRATION_FILE = "calibration.json"


def calibrate_eps(
    xis: npt.ArrayLike, quantile: float = 0.95, level: float = 0.5, median_max: float | None = None
) -> float:
    """``eps`` such that the ``quantile`` of ``xis`` maps to ``xi_hat = level``.

    Args:
        xis: skill uncertainties measured on in-distribution data, shape (N,), N >= 1.
        quantile: which quantile of ``xis`` to pin, in (0, 1].
        level: the ``xi_hat`` it maps to, in (0, 1).
        median_max: when given (in (0, 1)), lower ``eps`` if needed so that the median of ``xis``
            maps to at most this ``xi_hat``.

    Returns:
        ``eps > 0``.

    Raises:
        ValueError: bad arguments, non-finite or negative ``xis``, or a zero quantile (the prior shows
            no dropout spread: check ``prior_dropout > 0`` and that the model was trained).
    """
    x = np.asarray(xis, dtype=np.float64).ravel()
    if x.size == 0 or not np.isfinite(x).all() or (x < 0).any():
        raise ValueError("xis must be a non-empty array of finite values >= 0")
    if not 0.0 < quantile <= 1.0:
        raise ValueError(f"quantile must be in (0, 1], got {quantile}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    q = float(np.quantile(x, quantile))
    if q <= 0.0:
        raise ValueError(
            f"the {quantile:.2f} quantile of xi is 0: the prior shows no MC-dropout spread; check that the "
            "model has prior_dropout > 0 and is trained, or use --set measure=logdet_std"
        )
    eps = -math.log1p(-level) / q
    if median_max is not None:
        if not 0.0 < median_max < 1.0:
            raise ValueError(f"median_max must be in (0, 1), got {median_max}")
        med = float(np.median(x))
        if med > 0.0:
            eps = min(eps, -math.log1p(-median_max) / med)
    return eps


@dataclass
class CalibrationResult:
    """What ``teleskill calibrate`` chose and why.

    Attributes:
        eps: the chosen scale.
        measure: uncertainty measure it applies to.
        k: MC-dropout passes per sample.
        quantile: pinned quantile of ``xi``.
        level: ``xi_hat`` the quantile maps to.
        median_max: cap on the median ``xi_hat`` (or None).
        capped_by_median: the median cap lowered ``eps``.
        n_samples: number of (image, state) samples measured.
        xi_quantiles: ``xi`` at the 5/25/50/75/95/99 % quantiles.
        median_xi_hat: median in-distribution ``xi_hat`` under the chosen ``eps``.
        quantile_xi_hat: ``xi_hat`` of the pinned quantile under the chosen ``eps``.
        weights_sha256: the checkpoint's weights hash (calibration is refused for other weights).
    """

    eps: float
    measure: str
    k: int
    quantile: float
    level: float
    median_max: float | None
    capped_by_median: bool
    n_samples: int
    xi_quantiles: dict[str, float]
    median_xi_hat: float
    quantile_xi_hat: float
    weights_sha256: str


def summarise(
    xis: npt.ArrayLike,
    measure: str,
    k: int,
    quantile: float,
    level: float,
    median_max: float | None,
    weights_sha256: str = "",
) -> CalibrationResult:
    """Pick ``eps`` (:func:`calibrate_eps`) and describe the resulting ``xi_hat`` distribution."""
    x = np.asarray(xis, dtype=np.float64).ravel()
    eps_free = calibrate_eps(x, quantile, level)
    eps = calibrate_eps(x, quantile, level, median_max)
    qs = {f"q{int(p * 100):02d}": float(np.quantile(x, p)) for p in (0.05, 0.25, 0.5, 0.75, 0.95, 0.99)}
    return CalibrationResult(
        eps=eps,
        measure=measure,
        k=k,
        quantile=quantile,
        level=level,
        median_max=median_max,
        capped_by_median=eps < eps_free,
        n_samples=int(x.size),
        xi_quantiles=qs,
        median_xi_hat=normalise_uncertainty(float(np.median(x)), eps),
        quantile_xi_hat=normalise_uncertainty(float(np.quantile(x, quantile)), eps),
        weights_sha256=weights_sha256,
    )


def write_calibration(ckpt_dir: str | Path, result: CalibrationResult) -> Path:
    """Write ``ckpt_dir/calibration.json`` atomically (temporary file, then rename)."""
    d = Path(ckpt_dir)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".calibration.", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(asdict(result), f, indent=2)
    target = d / CALIBRATION_FILE
    os.replace(tmp, target)
    return target


def sample_frames(
    repo_root: str | Path, n: int, seed: int = 0, camera: str = "", task: str | None = None,
    trained_on: list[str] | None = None,
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Draw ``n`` (image, state, previous action) triples uniformly from the human-controlled steps of a repository.

    Steps whose actor is ``"robot"`` (autonomous execution) are left out: calibration wants
    in-distribution states, i.e. the ones the demonstrations and corrections visited. Failed episodes without a
    correction are left out too, as training and the state kNN leave them out
    (:func:`teleskill.data.dataset.failed_without_correction`).

    Args:
        repo_root: repository folder (``teleskill.data.repository.Repository``).
        n: number of samples (fewer when the repository has fewer eligible steps).
        seed: seed of the draw.
        camera: camera name; empty = each episode's first camera.
        task: task filter (None = all tasks).
        trained_on: the episodes a policy was trained on (:func:`teleskill.skills.checkpoint.trained_on`): draw
            from those only (None = every episode of ``task``).

    Returns:
        ``images``: list of uint8 (H, W, 3) RGB arrays; ``states``: (n, 16) float64; ``prev_actions``:
        (n, 9) float64, the action of the tick before each sample (:func:`teleskill.spaces.start_action` at t = 0).

    Raises:
        DataError: no such repository, or no eligible steps in it.
    """
    from teleskill.data.dataset import failed_without_correction, rows_trained_on
    from teleskill.data.repository import Repository
    from teleskill.errors import DataError

    with Repository(repo_root, create=False) as repo:
        rows = [r for r in rows_trained_on(repo.episodes(task=task), trained_on, str(repo_root))
                if not failed_without_correction(r)]
        if not rows:
            raise DataError(f"{repo_root} holds no usable episodes{f' of task {task!r}' if task else ''} (failed ones "
                            "without corrections are left out); record some first")
        rng = np.random.default_rng(seed)
        lengths = np.array([r.length for r in rows], dtype=np.float64)
        picks = rng.choice(len(rows), size=n, p=lengths / lengths.sum())
        images: list[np.ndarray] = []
        states: list[np.ndarray] = []
        prev: list[np.ndarray] = []
        for idx in np.unique(picks):
            row = rows[int(idx)]
            cam = camera or next(iter(row.cameras), "")
            cams = [cam] if cam in row.cameras else list(view_names(cam)) if cam else []
            if not cams or any(c not in row.cameras for c in cams):
                raise DataError(f"episode {row.id} has no camera {camera or '(none)'!r}; cameras: {list(row.cameras)}")
            ep = repo.load(row.id, cameras=cams)
            frames = view_frames(ep.images, cam)
            eligible = np.flatnonzero(np.array([a != "robot" for a in ep.actor], dtype=bool))
            if eligible.size == 0:
                continue
            for t in rng.choice(eligible, size=int((picks == idx).sum())):
                images.append(frames[int(t)])
                states.append(ep.state[int(t)])
                prev.append(ep.action[int(t) - 1] if t > 0 else start_action())
    if not states:
        raise DataError(f"{repo_root}: no human-controlled steps to calibrate on")
    return images, np.stack(states), np.stack(prev).astype(np.float64)


def measure_xis(
    model, images: list[np.ndarray], states: np.ndarray, k: int = 64, measure: str = "det_std",
    seed: int = 0, batch: int = 32, prev_actions: np.ndarray | None = None,
) -> np.ndarray:
    """The skill uncertainty of each (image, state) sample, K MC-dropout passes each.

    Args:
        model: a ``teleskill.skills.hsn.HSN`` in eval mode.
        images: uint8 (H, W, 3) RGB images.
        states: raw states (N, 16).
        k: MC-dropout passes.
        measure: ``"det_std"`` or ``"logdet_std"``.
        seed: seed of the dropout masks.
        batch: samples per batched forward.
        prev_actions: raw previous actions (N, 9), the history input of a prior with ``prior_history``
            (None = the episode-start action for every sample).

    Returns:
        ``xi`` per sample, shape (N,).
    """
    import torch

    from teleskill.inference.uncertainty import uncertainty

    gen = torch.Generator().manual_seed(seed)
    out: list[float] = []
    model.eval()
    with torch.no_grad():
        for i in range(0, len(images), batch):
            imgs = torch.cat([model.preprocess(torch.from_numpy(np.ascontiguousarray(im)).permute(2, 0, 1)[None])
                              for im in images[i : i + batch]])
            feat = model.encode_image(imgs)
            pa = None if prev_actions is None else torch.as_tensor(prev_actions[i : i + batch], dtype=torch.float32)
            st = model.prior_state(torch.as_tensor(states[i : i + batch], dtype=torch.float32), pa)
            _, log_std = model.prior_mc(feat, st, k, generator=gen)
            ls = log_std.double().numpy()
            out.extend(uncertainty(ls[:, b], measure) for b in range(ls.shape[1]))
    return np.asarray(out)


def calibrate_checkpoint(
    ckpt_dir: str | Path,
    repo_root: str | Path,
    quantile: float = 0.95,
    level: float = 0.5,
    median_max: float | None = 0.1,
    n_samples: int = 256,
    k: int = 64,
    measure: str = "det_std",
    seed: int = 0,
    camera: str = "",
    task: str | None = None,
) -> tuple[CalibrationResult, Path]:
    """Measure ``xi`` on repository frames, choose ``eps`` and write ``ckpt_dir/calibration.json``.

    Returns:
        The result and the path of the written file.

    Raises:
        CheckpointError: unreadable checkpoint; DataError: unusable repository; ValueError: the model shows
            no uncertainty spread (see :func:`calibrate_eps`).
    """
    from teleskill.skills.checkpoint import load_checkpoint, trained_on

    model, meta = load_checkpoint(ckpt_dir)
    images, states, prev = sample_frames(repo_root, n_samples, seed, camera, task, trained_on(meta))
    xis = measure_xis(model, images, states, k, measure, seed, prev_actions=prev)
    result = summarise(xis, measure, k, quantile, level, median_max, str(meta.get("sha256", "")))
    return result, write_calibration(ckpt_dir, result)


# -- conformal help requests from held-out successful rollouts (issue 16) -------------------------------


def quantile_table(scores: npt.ArrayLike, knots: int = 101) -> tuple[list[float], list[float]]:
    """Strictly increasing score quantiles and their probabilities (the empirical CDF for ``xi_hat``).

    Raises:
        ValueError: fewer than two distinct finite scores (the measure shows no spread).
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    s = s[np.isfinite(s)]
    probs = np.linspace(0.0, 1.0, knots)
    vals = np.quantile(s, probs) if s.size else np.zeros(0)
    uniq, last = np.unique(vals[::-1], return_index=True)  # keep the highest probability of tied values
    if uniq.size < 2:
        raise ValueError("the measure takes fewer than two distinct values on the calibration episodes")
    p = probs[::-1][last]
    return uniq.tolist(), p.tolist()


def conformal_thresholds(trials: list, measure: str, alpha: float, window_s: float, band_bin_s: float = 1.0,
                         confidence: float = 0.0) -> dict:
    """The help-request thresholds of ``measure`` from the successful trials among ``trials``: the single
    conformal threshold on the running score and the time-varying band.

    They hold only for rollouts run as the calibration rollouts were (same CSI, same ``xi_hat`` map): CSI
    that slows the robot changes every score's time course.

    Args:
        band_bin_s: time bin [s] of the band (:mod:`teleskill.inference.conformal_band`); 0 = no band.
        confidence: 0 = split conformal's marginal guarantee (false alarms <= alpha on average over calibration
            draws); delta in (0, 1) = the training-conditional rank, false alarms <= alpha for this calibration with
            probability delta (:func:`teleskill.inference.conformal_band.conformal_rank`).

    Returns:
        ``{"threshold", "band" (None when ``band_bin_s`` = 0), "alpha", "confidence", "false_alarm_90pct" (the
        single threshold's false-alarm rate on fresh exchangeable successes stays below it with probability 0.9),
        "score_window_s", "n_calibration_episodes", "seeds"}``.

    Raises:
        ValueError: no successful trial logged ``measure``, or too few for ``alpha``.
    """
    from teleskill.inference.measures import decision_series

    maxima, runs, seeds = [], [], []
    for t in (t for t in trials if t.success and t.decisions):
        times, run = decision_series(t.decisions, measure, window_s)
        if np.isfinite(run).any():
            maxima.append(float(np.nanmax(run)))
            runs.append((times, run))
            seeds.append(int(t.seed))
    if not maxima:
        raise ValueError(f"no successful calibration rollout logged measure {measure!r}")
    threshold = conformal_threshold(maxima, alpha, confidence)
    band = fit_band(runs, alpha, band_bin_s, confidence=confidence) if band_bin_s > 0.0 else None
    bound = false_alarm_bound(len(maxima), conformal_rank(len(maxima), alpha, confidence))
    return {"threshold": threshold, "band": band, "alpha": alpha, "confidence": confidence,
            "false_alarm_90pct": bound, "score_window_s": window_s, "n_calibration_episodes": len(maxima),
            "seeds": seeds}


#: held-out decision quantile below which the conformal map's ``xi_hat`` is 0 (so CSI acts on the decisions above it).
#: 0.9 since 2026-12-25: under a state measure that stays high through a whole pour, 0.5 ran pouring at a median 0.67-0.83
#: of its speed and cost it 6-9 of 50 trials; on pouring's calibration seeds (810000..) state_grip_knn's CSI went from
#: 26/50 and 19/50 (static, dynamic) at 0.5 to 34/50 and 25/50 at 0.9. Fresh report seeds: pouring 42/50 and 26/50
#: against CSI off's 45/50 and 26/50 with fewer collision trials (1, 0 against 3, 3); pick-and-place 47/50 and 48/50 at
#: 0.9 against 47/50 and 46/50 at 0.5 (CSI off 50/50, 47/50). docs/uncertainty.md, nineteenth session.
DEFAULT_FLOOR_QUANTILE = 0.9


def conformal_entry(trials: list, measure: str, alpha: float, window_s: float,
                    floor_quantile: float = DEFAULT_FLOOR_QUANTILE,
                    band_bin_s: float = 1.0, confidence: float = 0.0) -> dict:
    """Calibrate ``measure`` on the successful trials among ``trials`` (``TrialResult`` with decisions).

    Returns:
        ``{"measure", "alpha", "threshold", "band", "n_calibration_episodes", "score_window_s",
        "floor_quantile", "values", "probs", "seeds"}``: the help-request thresholds of
        :func:`conformal_thresholds`, and the quantile map of the held-out per-decision scores that sets
        ``xi_hat`` (0 below ``floor_quantile``, rising to 1 at the held-out maximum).
    """
    from teleskill.inference.measures import decision_series

    entry = {"measure": measure, "floor_quantile": floor_quantile,
             **conformal_thresholds(trials, measure, alpha, window_s, band_bin_s, confidence)}
    ok = set(entry["seeds"])
    scores = [decision_series(t.decisions, measure)[1] for t in trials if t.success and t.decisions and t.seed in ok]
    entry["values"], entry["probs"] = quantile_table(np.concatenate(scores))
    return entry


def update_thresholds(ckpt_dir: str | Path, thresholds: dict[str, dict], source: str) -> Path:
    """Replace the help-request thresholds (:func:`conformal_thresholds`) of existing conformal entries in
    ``ckpt_dir/calibration.json``, keeping their ``xi_hat`` maps: re-calibration on rollouts run under the
    CSI those maps drive (``teleskill calibrate --alpha --thresholds-only``).

    Raises:
        ValueError: a measure without a conformal entry to update.
    """
    p = Path(ckpt_dir) / CALIBRATION_FILE
    data = json.loads(p.read_text()) if p.exists() else {}
    missing = sorted(set(thresholds) - set(data.get("conformal", {})))
    if missing:
        raise ValueError(f"{p} has no conformal entry for {missing}: calibrate without --thresholds-only first")
    for m, fields in thresholds.items():
        entry = data["conformal"][m]
        entry.setdefault("map_seeds", entry.get("seeds", []))  # the map's episodes; "seeds" become the thresholds'
        entry.update(fields, threshold_source=source)
    return _write_atomic(p, data)


def write_conformal(ckpt_dir: str | Path, entries: dict[str, dict], weights_sha256: str = "", source: str = "",
                    selected: str = "", selection: dict | None = None) -> Path:
    """Merge conformal entries (measure -> entry) into ``ckpt_dir/calibration.json`` (atomically); an
    existing ``eps`` calibration is kept. ``selected`` (with the ``selection`` facts) becomes the measure
    ``InferenceConfig.measure = "auto"`` uses."""
    d = Path(ckpt_dir)
    p = d / CALIBRATION_FILE
    data = json.loads(p.read_text()) if p.exists() else {}
    data.setdefault("conformal", {}).update(entries)
    if weights_sha256:
        data["weights_sha256"] = weights_sha256
    if source:
        data["conformal_source"] = source
    if selected:
        data["selected_measure"] = selected
        data["selection"] = selection or {}
    return _write_atomic(p, data)


def _write_atomic(p: Path, data: dict) -> Path:
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=".calibration.", suffix=".json")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=1)
    os.replace(tmp, p)
    return p
