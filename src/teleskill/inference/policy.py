"""The conservative skill policy: MC-dropout skill uncertainty -> blended skill -> slowed actions.

Every H control ticks (one skill) :meth:`ConservativeSkillPolicy.act` encodes the camera image once, runs
the K MC-dropout passes of the skill prior as one batched forward (``HSN.prior_mc``), measures the skill
uncertainty ``xi`` from the K log standard deviations, blends the new skill towards the previously
executed one and decodes H actions; each tick then executes one of them, slowed by
``s = 1 / (1 + xi_hat)`` (:mod:`teleskill.inference.conservative`).

Every decision also computes every measure of :mod:`teleskill.inference.measures` from the same K passes
(the K sampled skills decoded in one batched decoder pass; RND when ``rnd.safetensors`` and the state kNN
when ``state_knn.safetensors`` are beside the checkpoint) and reports them in :attr:`PolicyStep.measures`;
``InferenceConfig.measure`` picks the one that drives CSI. With a conformal calibration of that measure in
``calibration.json`` (``teleskill calibrate --alpha``), ``xi_hat`` is its held-out quantile map and help is
requested when the running score (mean over ``score_window_s``) crosses the conformal band at the time since the episode start
(``InferenceConfig.help_band``; the single conformal threshold when the calibration has no band or it is off).

The policy never talks to the robot: the caller executes :attr:`PolicyStep.action` through
``teleskill.teleop.execute.ActionExecutor``. Fail-safe: a non-finite state or model output yields a
*hold* step (zero velocity, identity rotation, unchanged gripper, no mode change) with
:attr:`PolicyStep.fault` set and a help request raised; the next tick plans a new skill.
"""

from __future__ import annotations

import json
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
import torch

from teleskill.config import apply_overrides
from teleskill.errors import CheckpointError, ConfigError
from teleskill.inference.calibrate import CALIBRATION_FILE
from teleskill.inference.config import DEFAULT_EPS, InferenceConfig
from teleskill.inference.conformal_band import band_threshold
from teleskill.inference.conservative import blend_skill, scale_action, speed_factor
from teleskill.inference.ensemble import ensemble_chunks
from teleskill.inference.help_request import HelpMonitor
from teleskill.inference.measures import (
    MEASURES,
    PAPER_MEASURE,
    STATE_KNN_MEASURES,
    chunk_shift,
    grip_spread,
    prior_measures,
    quantile_normalise,
    rot_spread,
    tcp_spread,
)
from teleskill.inference.uncertainty import normalise_uncertainty
from teleskill.spaces import (
    ACTION_DIM,
    ACTION_SLICES,
    MODES,
    STATE_DIM,
    STATE_SLICES,
    null_action,
    start_action,
)

if TYPE_CHECKING:
    from teleskill.skills.hsn import HSN


@dataclass
class PolicyStep:
    """What the policy decided on one control tick.

    Attributes:
        action: the action to execute (9,) (see :mod:`teleskill.spaces`; ``dpos`` [m/s] base frame).
        raw_action: the decoder's denormalised action for this tick (9,) (with ``ensemble_weight``, mixed with what
            the previous chunk planned for it; the hold action on a fault).
        xi: skill uncertainty of the current skill (``measure`` of the config).
        xi_hat: normalised uncertainty in [0, 1).
        speed_factor: ``1 / (1 + xi_hat)`` applied to this action (1.0 with CSI off).
        new_skill: a new skill was planned on this tick.
        step_in_skill: index of this action within its skill, 0 .. H-1.
        z: the executed skill embedding (nz,) (blended with CSI on).
        help_requested: the help monitor is latched (or a fault happened).
        fault: empty, or why the policy holds the robot still on this tick.
        timing_ms: ``encode``, ``prior``, ``measures``, ``decode`` (0 unless ``new_skill``) and ``total`` [ms].
        measures: every uncertainty measure of the current skill's decision (name -> value; NaN on a fault,
            ``rnd`` / ``state_knn``, ``grip_knn``, ``state_grip_knn`` NaN without their novelty models).
        score: the running score of the driving measure (mean over ``score_window_s``).
    """

    action: np.ndarray
    raw_action: np.ndarray
    xi: float
    xi_hat: float
    speed_factor: float
    new_skill: bool
    step_in_skill: int
    z: np.ndarray
    help_requested: bool
    fault: str = ""
    timing_ms: dict[str, float] = field(default_factory=dict)
    measures: dict[str, float] = field(default_factory=dict)
    score: float = float("nan")


def image_tensor(image_hwc: np.ndarray) -> torch.Tensor:
    """A uint8 RGB camera image (H, W, 3) as a (1, 3, H, W) uint8 tensor (the HSN resizes it itself)."""
    return torch.from_numpy(np.ascontiguousarray(image_hwc)).permute(2, 0, 1)[None]


class ConservativeSkillPolicy:
    """Uncertainty-aware conservative skill inference over a trained HSN (paper Algorithm 2, robot branch).

    Args:
        model: the trained HSN (``teleskill.skills.hsn.HSN``); put in eval mode here.
        cfg: inference settings.
        control_hz: rate of :meth:`act` calls [Hz] (help-monitor time base).
    """

    def __init__(self, model: HSN, cfg: InferenceConfig | None = None, control_hz: float = 30.0) -> None:
        self.cfg = cfg or InferenceConfig()
        if self.cfg.eps is None:  # neither the config nor a calibration file gave one
            self.cfg = replace(self.cfg, eps=DEFAULT_EPS)
        if self.cfg.k < 2:
            raise ConfigError(f"k = {self.cfg.k}: MC-dropout needs at least 2 passes (the paper uses 64)")
        if self.cfg.measure == "auto":  # no calibration chose one: the paper's
            self.cfg = replace(self.cfg, measure=PAPER_MEASURE)
        if self.cfg.measure not in MEASURES:
            raise ConfigError(f"measure = {self.cfg.measure!r}: use one of {', '.join(MEASURES)} (det_std: the paper)")
        if self.cfg.z_source not in ("sample_mean", "mu_mean", "deterministic"):
            raise ConfigError(f"z_source = {self.cfg.z_source!r}: use 'mu_mean', 'sample_mean' or 'deterministic'")
        if not self.cfg.eps >= 0.0:
            raise ConfigError(f"eps = {self.cfg.eps}: must be >= 0 (paper 2e-3; see `teleskill calibrate`)")
        if self.cfg.torch_threads > 0 and torch.get_num_threads() > self.cfg.torch_threads:
            torch.set_num_threads(self.cfg.torch_threads)
        self.model = model.eval()
        self.horizon = int(model.cfg.horizon)
        if not 0 <= self.cfg.execute_steps <= self.horizon:
            raise ConfigError(f"execute_steps = {self.cfg.execute_steps}: must be 0 (all) .. H = {self.horizon}")
        if self.cfg.ensemble_weight > 0.0 and not 0 < self.cfg.execute_steps < self.horizon:
            raise ConfigError(f"ensemble_weight = {self.cfg.ensemble_weight} needs overlapping chunks: set "
                              f"execute_steps to 1 .. H - 1 = {self.horizon - 1} (now {self.cfg.execute_steps})")
        self.nz = int(model.cfg.nz)
        self.control_hz = float(control_hz)
        self._generator = torch.Generator().manual_seed(self.cfg.seed)
        #: the novelty model (``teleskill.inference.novelty.RND``) or None; ``from_checkpoint`` loads it.
        self.rnd = None
        self.state_knn = None  # teleskill.inference.state_novelty.StateKNN (measures state_knn, grip_knn, state_grip_knn)
        #: the conformal calibration of ``cfg.measure`` (``threshold``, ``values``, ``probs``, ``floor_quantile``)
        #: or None (then ``xi_hat = 1 - exp(-eps xi)`` and the xi_hat help monitor).
        self.conformal: dict | None = None
        self.help = HelpMonitor(self.cfg.help_threshold, self.cfg.help_dwell_s, control_hz)
        self.reset()

    def set_conformal(self, entry: dict | None) -> None:
        """Use a conformal calibration entry of ``cfg.measure`` (see :mod:`teleskill.inference.calibrate`). Its
        thresholds hold for the running-score window they were calibrated with, so the entry's ``score_window_s``
        replaces ``cfg.score_window_s``."""
        if entry is not None and entry.get("score_window_s") is not None:
            self.cfg = replace(self.cfg, score_window_s=float(entry["score_window_s"]))
        if entry is not None and entry.get("band"):  # the band is read every tick: convert its thresholds once
            band = entry["band"]
            entry = {**entry, "band": {**band, "threshold": np.asarray(band["threshold"], dtype=np.float64)}}
        self.conformal = entry
        if entry is None:
            self.help = HelpMonitor(self.cfg.help_threshold, self.cfg.help_dwell_s, self.control_hz)
        else:
            self.help = HelpMonitor(float(entry["threshold"]), 0.0, self.control_hz)

    # -- construction from a checkpoint -----------------------------------------------------------
    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        overrides: Sequence[str] = (),
        cfg: InferenceConfig | None = None,
        control_hz: float = 30.0,
    ) -> ConservativeSkillPolicy:
        """Load a checkpoint (``teleskill.skills.checkpoint.load_checkpoint``) and its calibration.

        ``eps`` comes from ``CKPT/calibration.json`` when it exists, unless ``overrides`` set ``eps``.

        Args:
            path: checkpoint directory.
            overrides: dotted ``key=value`` overrides of :class:`InferenceConfig` (e.g. ``["k=32"]``).
            cfg: base config (defaults when None); overrides are applied on top.
            control_hz: control rate [Hz].

        Raises:
            CheckpointError: unreadable checkpoint, or a calibration file that is corrupt or was made for
                other weights or another uncertainty measure.
        """
        from teleskill.inference.novelty import load_rnd
        from teleskill.inference.state_novelty import load_state_knn
        from teleskill.skills.checkpoint import load_checkpoint

        model, meta = load_checkpoint(path)
        base = apply_overrides(cfg or InferenceConfig(), list(overrides))
        eps_overridden = base.eps is not None
        calib = read_calibration(path)
        sha = meta.get("sha256") if isinstance(meta, dict) else None
        conformal = None
        if calib is not None and not eps_overridden:
            if calib.get("weights_sha256") and sha and calib["weights_sha256"] != sha:
                raise CheckpointError(
                    f"{Path(path) / CALIBRATION_FILE} was made for other weights; re-run "
                    f"`teleskill calibrate --policy {path} --repo DIR` or pass --set eps=VALUE"
                )
            if base.measure == "auto":  # the measure the calibration selected on held-out rollouts
                selected = calib.get("selected_measure")
                base = replace(base, measure=selected if selected in calib.get("conformal", {}) else PAPER_MEASURE)
            conformal = calib.get("conformal", {}).get(base.measure)
            eps_measure = calib.get("measure", base.measure) if "eps" in calib else None
            if conformal is None and eps_measure != base.measure:
                raise CheckpointError(
                    f"{Path(path) / CALIBRATION_FILE} calibrates measure {calib.get('measure')!r}"
                    f"{' and conformal ' + str(sorted(calib['conformal'])) if calib.get('conformal') else ''}, not "
                    f"{base.measure!r}; re-run calibrate with --set measure={base.measure} or pass --set eps=VALUE"
                )
            if eps_measure == base.measure:
                base = replace(base, eps=float(calib["eps"]))
        policy = cls(model, base, control_hz)
        policy.rnd = load_rnd(path, str(sha or ""))
        policy.state_knn = load_state_knn(path, str(sha or ""))
        for names, got in ((("rnd",), policy.rnd), (STATE_KNN_MEASURES, policy.state_knn)):
            if base.measure in names and got is None:
                raise CheckpointError(f"measure = {base.measure} needs a novelty model beside {path}: run "
                                      f"`teleskill novelty --policy {path} --repo DIR` first")
        if base.measure == "state_grip_knn" and policy.state_knn.scales is None:
            raise CheckpointError(f"measure = state_grip_knn needs the state kNN's units, which {path} lacks (written "
                                  "before they existed, or from one demonstration): re-run `teleskill novelty`")
        policy.set_conformal(conformal)
        return policy

    # -- episode lifecycle ------------------------------------------------------------------------
    @property
    def image_size(self) -> tuple[int, int]:
        """(height, width) [px] of the images the model was trained on."""
        return tuple(self.model.cfg.image_size)

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode: forget the previous skill, the action queue and the help monitor.

        Args:
            seed: when given, re-seed the dropout/noise generator (reproducible episodes).
        """
        if seed is not None:
            self._generator.manual_seed(seed)
        self._queue: deque[np.ndarray] = deque()
        self._chunk: np.ndarray | None = None  # the current chunk as decoded, before temporal ensembling
        self._tail: np.ndarray | None = None  # what the previous chunk planned for the ticks after it was cut
        self._z_prev: np.ndarray | None = None
        self._z = np.zeros(self.nz)
        self._xi = 0.0
        self._xi_hat = 0.0
        self._measures: dict[str, float] = {}
        self._prev_dpos: np.ndarray | None = None  # the previous decision's K predicted TCP velocity chunks
        self._executed = 0  # actions of the current chunk executed so far
        self._decisions: deque[tuple[float, float]] = deque()  # (time [s], score) inside the score window
        self._score = float("nan")
        self._step_in_skill = 0
        self._restart_action()
        self._ticks = 0
        self._last_grip = -1.0  # open until a decoded action says otherwise
        self._last_action = start_action()  # the prior's history input (``prior_history="prev_action"``)
        self.help.reset()

    def acknowledge_help(self) -> None:
        """The operator answered the help request."""
        self.help.acknowledge()

    def resume(self, last_action: npt.ArrayLike | None = None) -> None:
        """Hand-back after a human correction or a mode switch: drop the queued actions so the next
        :meth:`act` plans a fresh skill from the current observation, keep the previous skill
        ``z_{t-1}`` for blending, and clear the help latch.

        Args:
            last_action: the action (9,) the human executed on the last tick before the hand-back: the
                history input of a prior with ``prior_history="prev_action"`` (ignored when not finite).
        """
        if last_action is not None:
            a = np.asarray(last_action, dtype=np.float64)
            if a.shape == (ACTION_DIM,) and np.isfinite(a).all():
                self._last_action = a.copy()
        self._queue.clear()
        self._tail = None
        self._step_in_skill = 0
        self._restart_action()
        self._prev_dpos = None  # the human moved the arm: the old chunk no longer predicts this one
        self.help.acknowledge()

    # -- one control tick -------------------------------------------------------------------------
    def act(self, image: npt.ArrayLike, state: npt.ArrayLike, privileged: npt.ArrayLike | None = None) -> PolicyStep:
        """Decide the action of this control tick.

        Args:
            image: camera image, uint8 RGB, shape (H, W, 3) (the model resizes it to its ``image_size``).
            state: robot state, shape (16,) (see :mod:`teleskill.spaces`).
            privileged: the privileged observation (6,) [m] of a model trained with
                ``observation="privileged"`` (:mod:`teleskill.skills.privileged`); the image is then unused.

        Returns:
            The :class:`PolicyStep` of this tick.

        Raises:
            ValueError: wrong image dtype/shape or state shape (a wiring bug, not a run-time condition).
        """
        t0 = time.perf_counter()
        s = np.asarray(state, dtype=np.float64)
        if s.shape != (STATE_DIM,):
            raise ValueError(f"state must have shape ({STATE_DIM},), got {s.shape}")
        img_np = np.asarray(image)
        if img_np.ndim != 3 or img_np.shape[2] != 3 or img_np.dtype != np.uint8:
            raise ValueError(f"image must be uint8 RGB of shape (H, W, 3), got {img_np.dtype} {img_np.shape}")
        timing = {"encode": 0.0, "prior": 0.0, "measures": 0.0, "decode": 0.0}
        if not np.isfinite(s).all():
            return self._hold("state contains NaN/inf: holding still; check the robot state stream", t0)
        new_skill = not self._queue
        if new_skill:
            try:
                fault = self._plan(image_tensor(img_np), s, timing, privileged)
            except RuntimeError as e:  # a torch failure must not leave the caller without an action
                fault = f"the skill network failed ({e}): holding still; check the checkpoint and inputs"
            if fault:
                return self._hold(fault, t0, timing)
        slowed = self.cfg.csi and self.cfg.slow_down
        sf = speed_factor(self._xi_hat) if slowed else 1.0
        # "scale" (the paper): every tick executes the next action, scaled by sf, so a slowed skill also covers
        # sf of its path. "stretch": the skill is played back sf times as fast, so it keeps its path and the
        # grasp closes where the skill put it; an action then lasts 1 or 2 ticks (the phase carries over).
        raw = self._queue[0].copy()
        first_tick = self._action_ticks == 0
        self._action_ticks += 1
        self._phase += sf if self.cfg.slow_down_mode == "stretch" else 1.0
        step_in_skill = self._step_in_skill
        if self._phase >= 1.0 - 1e-9:  # this action is done
            self._phase = max(self._phase - 1.0, 0.0)
            self._action_ticks = 0
            self._queue.popleft()
            self._executed += 1
            self._step_in_skill = (self._step_in_skill + 1) % self.horizon
            if 0 < self.cfg.execute_steps <= step_in_skill + 1:
                self._queue.clear()  # receding horizon: plan the next skill from a fresh image
                if self.cfg.ensemble_weight > 0.0 and self._chunk is not None:
                    self._tail = self._chunk[step_in_skill + 1:]  # the old plan for the ticks to come
        if not first_tick:
            raw[ACTION_SLICES["mode_change"]] = 0.0  # a configuration switch is requested once, not per tick
        action = scale_action(raw, sf, self.cfg.mode_deadband) if slowed else raw.copy()
        self._last_grip = float(action[ACTION_SLICES["grip"]][0])
        # the prior's history (``inference.history``): by default the planned action before CSI's slow-down. On the
        # pouring tuning seeds (60 trials) planned against executed: 30 vs 16 and 34 vs 30 (one checkpoint, two eps),
        # 27 vs 21 (another); the slowed action looks to the prior like the deceleration before a grasp
        self._last_action = action.copy() if self.cfg.history == "executed" else raw.copy()
        help_req = self._update_help()
        timing["total"] = (time.perf_counter() - t0) * 1e3
        return PolicyStep(
            action=action,
            raw_action=raw.copy(),
            xi=self._xi,
            xi_hat=self._xi_hat,
            speed_factor=sf,
            new_skill=new_skill,
            step_in_skill=step_in_skill,
            z=self._z.copy(),
            help_requested=help_req,
            timing_ms=timing,
            measures=dict(self._measures),
            score=self._score,
        )

    # -- internals --------------------------------------------------------------------------------
    def _plan(self, img: torch.Tensor, state: np.ndarray, timing: dict[str, float],
              privileged: npt.ArrayLike | None = None) -> str:
        """Plan one skill and fill the action queue; returns a fault message or ''."""
        model, cfg = self.model, self.cfg
        if model.training:  # someone fine-tuned the shared model: inference is always in eval mode
            model.eval()
        with torch.no_grad():
            t = time.perf_counter()
            if getattr(model.cfg, "observation", "image") == "privileged":
                if privileged is None or not np.isfinite(np.asarray(privileged, float)).all():
                    return "this policy needs the privileged observation (object/target positions): holding still"
                feat = model.encode_privileged(torch.as_tensor(np.asarray(privileged, np.float32))[None],
                                               torch.as_tensor(state, dtype=torch.float32)[None])
            else:
                feat = model.encode_image(img)
            timing["encode"] = (time.perf_counter() - t) * 1e3
            t = time.perf_counter()
            st = model.prior_state(torch.as_tensor(state, dtype=torch.float32)[None],
                                   torch.as_tensor(self._last_action, dtype=torch.float32)[None])
            mu, log_std = model.prior_mc(feat, st, cfg.k, generator=self._generator)
            mu, log_std = mu[:, 0], log_std[:, 0]  # (K, nz)
            if not (torch.isfinite(mu).all() and torch.isfinite(log_std).all()):
                return "the skill prior produced NaN/inf: holding still; check the checkpoint and inputs"
            if cfg.z_source == "sample_mean":
                noise = torch.randn(mu.shape, generator=self._generator, dtype=mu.dtype)
                z_k = mu + log_std.exp() * noise
            else:
                z_k = mu
            z_t = z_k.mean(0)
            if cfg.z_source == "deterministic":  # the K passes again without dropout (with an ensemble: the
                # members' dropout-free mean), the CSI-off ablation's plan; the dropout passes above feed the measures.
                # K passes, not one per member: the arithmetic the CSI-off arm always ran, so its trials repeat bit
                # for bit (one extra batched prior forward per decision, about 1 ms)
                ones = [torch.ones_like(m) for m in model.sample_dropout_masks(cfg.k, feat.shape[0])]
                z_t = model.prior_mc(feat, st, cfg.k, masks=ones)[0][:, 0].mean(0)
            timing["prior"] = (time.perf_counter() - t) * 1e3
            t = time.perf_counter()
            measures, dpos = self._measure(model, feat, st, mu, log_std, z_k)
            xi = measures[cfg.measure]
            if not np.isfinite(xi):
                need = (" (measures rnd, state_knn, grip_knn and state_grip_knn need `teleskill novelty`; "
                        "state_grip_knn needs two or more demonstrations)" if cfg.measure in ("rnd", *STATE_KNN_MEASURES)
                        else "")
                return f"uncertainty measure {cfg.measure} is not finite{need}: holding still; check the checkpoint"
            if self.conformal is not None:
                c = self.conformal
                xi_hat = quantile_normalise(xi, c["values"], c["probs"], float(c["floor_quantile"]))
            else:
                xi_hat = normalise_uncertainty(xi, cfg.eps)
            timing["measures"] = (time.perf_counter() - t) * 1e3
            z_np = z_t.double().numpy()
            z_exec = blend_skill(z_np, self._z_prev, xi_hat) if cfg.csi and cfg.blend else z_np
            t = time.perf_counter()
            zt = torch.as_tensor(z_exec, dtype=mu.dtype)[None]
            closed = bool(getattr(model.cfg, "decoder_closed_loop", False))
            group = model.skill_group(st) if getattr(model.cfg, "skills_by_mode", False) else None
            actions = model.decode(zt, feat if closed else None, group) if group is not None else \
                model.decode(zt, feat if closed else None)
            actions = model.normalizer.denormalize_actions(actions)[0]
            wanted = None  # with a mode head, the mode it wants (0 forward, 1 downward) decides mode changes
            if getattr(model, "mode_head", None) is not None:
                logits = model.mode_logits(feat, st)[0]
                wanted = int(logits.argmax()) if torch.isfinite(logits).all() else -1
            timing["decode"] = (time.perf_counter() - t) * 1e3
        a = actions.double().numpy()
        if a.shape != (self.horizon, ACTION_DIM) or not np.isfinite(a).all():
            return "the skill decoder produced NaN/inf or a wrong shape: holding still; check the checkpoint"
        if wanted is not None:
            if wanted < 0:
                return "the mode head produced NaN/inf: holding still; check the checkpoint and inputs"
            a[:, ACTION_SLICES["mode_change"]] = 0.0
            if wanted != int(np.argmax(state[STATE_SLICES["mode"]])):
                a[0, ACTION_SLICES["mode_change"]] = 1.0 if MODES[wanted] == "downward" else -1.0
        if self.cfg.ensemble_weight > 0.0:  # keep the chunk as decoded: the next decision mixes its tail
            self._chunk = a.copy()
            a = ensemble_chunks(a, self._tail, self.cfg.ensemble_weight)
        self._tail = None
        self._queue.extend(a)
        self._z_prev = z_np if cfg.blend_with == "predicted" else z_exec
        self._z = z_exec
        self._xi, self._xi_hat = xi, xi_hat
        self._measures = measures
        self._prev_dpos = dpos
        self._executed = 0
        self._step_in_skill = 0
        self._restart_action()
        now = self._ticks / self.control_hz
        self._decisions.append((now, xi))
        while len(self._decisions) > 1 and self._decisions[0][0] <= now - cfg.score_window_s:  # window 0: this one
            self._decisions.popleft()
        self._score = float(np.mean([v for _, v in self._decisions]))
        return ""

    def _measure(self, model, feat: torch.Tensor, st: torch.Tensor, mu: torch.Tensor, log_std: torch.Tensor,
                 z_k: torch.Tensor) -> tuple[dict[str, float], np.ndarray]:
        """Every measure of one decision, and the K predicted TCP velocity chunks (K, H, 3) [m/s] (the decoded
        rotation and gripper parts feed ``rot_spread`` and ``grip_spread``)."""
        mu_np, ls_np = mu.double().numpy(), log_std.double().numpy()
        out = prior_measures(mu_np, ls_np)
        closed = bool(getattr(model.cfg, "decoder_closed_loop", False))
        f = feat.expand(z_k.shape[0], -1) if closed else None
        if getattr(model.cfg, "skills_by_mode", False):
            chunks = model.decode(z_k, f, model.skill_group(st).expand(z_k.shape[0]))
        else:
            chunks = model.decode(z_k, f)
        raw = model.normalizer.denormalize_actions(chunks).double().numpy()
        dpos = raw[..., ACTION_SLICES["dpos"]]
        dt = 1.0 / self.control_hz
        out["tcp_spread"] = tcp_spread(dpos, dt)
        out["chunk_shift"] = chunk_shift(dpos, self._prev_dpos, self._executed)
        out["rot_spread"] = rot_spread(raw[..., ACTION_SLICES["dquat"]])
        out["grip_spread"] = grip_spread(raw[..., ACTION_SLICES["grip"]])
        out["rnd"] = float(self.rnd.score(feat, st)[0]) if self.rnd is not None else float("nan")
        if self.state_knn is not None:
            out.update({m: float(v[0]) for m, v in self.state_knn.scores(st[0, :STATE_DIM].double().numpy()).items()})
        else:
            out.update({m: float("nan") for m in STATE_KNN_MEASURES})
        return out, dpos

    def _update_help(self) -> bool:
        t = self._ticks / self.control_hz
        self._ticks += 1
        if not self.cfg.help_enabled:
            return False
        if self.conformal is None:
            return self.help.update(self._xi_hat, t)
        band = self.conformal.get("band") if self.cfg.help_band else None
        return self.help.update(self._score, t, band_threshold(band, t) if band else None)

    def _restart_action(self) -> None:
        """The queue's first action starts afresh: no progress through it (``slow_down_mode="stretch"``), no tick
        spent on it."""
        self._phase = 0.0  # progress [actions] through the queue's first action
        self._action_ticks = 0  # ticks spent on the queue's first action

    def _hold(self, fault: str, t0: float, timing: dict[str, float] | None = None) -> PolicyStep:
        self._queue.clear()
        self._restart_action()
        self._tail = None  # the robot held still: the old plan no longer fits the ticks to come
        hold = null_action()
        hold[ACTION_SLICES["grip"]] = self._last_grip
        self._last_action = hold.copy()  # what the robot did on this tick: held still
        self._ticks += 1
        timing = dict(timing or {"encode": 0.0, "prior": 0.0, "measures": 0.0, "decode": 0.0})
        timing["total"] = (time.perf_counter() - t0) * 1e3
        return PolicyStep(
            action=hold,
            raw_action=hold.copy(),
            xi=float("nan"),
            xi_hat=float("nan"),
            speed_factor=0.0,
            new_skill=False,
            step_in_skill=0,
            z=self._z.copy(),
            help_requested=True,
            fault=fault,
            timing_ms=timing,
            measures={m: float("nan") for m in MEASURES},
        )


def read_calibration(path: str | Path) -> dict | None:
    """The calibration stored beside a checkpoint, or None when there is none.

    Raises:
        CheckpointError: the file exists but is not valid JSON, or holds neither a positive finite ``eps``
            nor a valid ``conformal`` entry (finite ``threshold``, increasing ``values``/``probs``, and a band,
            where there is one, with ``bin_s`` > 0 and finite thresholds).
    """
    p = Path(path) / CALIBRATION_FILE
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
        if "eps" not in data and not data.get("conformal"):
            raise KeyError("eps")
        eps = float(data.get("eps", 1.0))
        for name, c in data.get("conformal", {}).items():
            v, q = np.asarray(c["values"], dtype=float), np.asarray(c["probs"], dtype=float)
            ok = v.shape == q.shape and v.size >= 2 and np.isfinite(v).all() and (np.diff(v) > 0).all()
            if not (ok and np.isfinite(float(c["threshold"])) and 0.0 <= float(c["floor_quantile"]) < 1.0):
                raise ValueError(f"conformal entry {name!r} is invalid")
            band = c.get("band")
            if band is not None and not (float(band["bin_s"]) > 0.0 and len(band["threshold"]) >= 1
                                         and np.isfinite(np.asarray(band["threshold"], dtype=float)).all()):
                raise ValueError(f"conformal entry {name!r} has an invalid band")
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as e:
        raise CheckpointError(f"{p} is corrupt ({e}); delete it and re-run `teleskill calibrate`") from e
    if not (np.isfinite(eps) and eps > 0.0):
        raise CheckpointError(f"{p}: eps = {eps} is not a positive number; re-run `teleskill calibrate`")
    return data
