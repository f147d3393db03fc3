"""``teleskill experiment uncertainty``: which uncertainty measure foresees failure, conformal help requests,
and the CSI ablation redone with the winner (issue 16).

Seeds: three disjoint ranges. **Calibration** (``calibration.seed``..): CSI-on rollouts with the paper's
measure, static and dynamic; their successes calibrate every measure (split-conformal threshold on the
running score, a time-varying band, and the quantile map of ``xi_hat``, ``calibration.json``) and their AUROC
for "failure within ``select_horizon_s``" picks the winning measure. The winner's map then drives CSI, which
slows the robot and changes every score's time course, so the same calibration seeds run again under it
(arms ``cal_<winner>_static`` / ``_dynamic``) and re-calibrate the help thresholds and bands only (the maps
stay); help requests are scored on the report arms that run that CSI. **Report** (``report.seed``..): never
used for tuning; per condition (static, dynamic) CSI on with the winner, CSI on with the paper's measure (``det_std``)
through the same calibrated quantile map, the paper's CSI unchanged (``det_std``, ``eps = 2e-3``) and CSI
off, on the same seeds. The CSI-on report arms (>= 200 rollouts) are the pool of the measure table;
their successes are the fresh successes of the false-alarm rate. **Delay** (``delay.seed``..): the
supervisor on, a reaction-delay sweep, CSI on (winner) vs off; its CSI-on takeovers label "takeover
within 1 s".

The checkpoint is copied into ``OUT/policy`` first (calibration.json and the RND model are written
there, never into the given checkpoint). Every arm writes ``OUT/arms/<arm>/results.json`` and is skipped
when that file exists, so an interrupted run resumes; ``OUT/results.json`` and ``OUT/report.md`` are
rewritten at the end.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.config import Config, apply_overrides, num, to_dict
from teleskill.errors import ConfigError
from teleskill.evaluation.harness import EvalConfig, evaluate
from teleskill.evaluation.results import EvalResult, TrialResult, read_json, software_info, write_json
from teleskill.inference.calibrate import DEFAULT_FLOOR_QUANTILE
from teleskill.inference.config import DEFAULT_EPS

log = logging.getLogger(__name__)

PAPER_MEASURE = "det_std"


@dataclass
class SeedRange(Config):
    """Trials per condition from ``seed`` (trial i: ``seed + i``)."""

    seed: int = num(20000, ge=0)
    trials: int = num(30, ge=1)


@dataclass
class DelaySweep(Config):
    """Reaction-delay sweep with the supervisor on (``delays_s`` empty: skipped)."""

    delays_s: list[float] = num([0.3, 0.6], ge=0.0, le=60.0)
    seed: int = num(60000, ge=0)
    trials: int = num(20, ge=1)
    dynamic: bool = True


@dataclass
class UncertaintyExperimentConfig(Config):
    """Every number of ``teleskill experiment uncertainty``.

    Attributes:
        policy: checkpoint directory (copied to ``OUT/policy``).
        repo: the demonstrations it was trained on (for the RND novelty model; empty = no ``rnd``).
        task: the task of every arm.
        workers: parallel worker processes per arm.
        eval_set: dotted :class:`EvalConfig` overrides of every arm (``max_duration_s=30``, ``camera=wrist``,
            ``inference.k=64``, ``sim.pick_place.fruit_x=[0.3, 0.34]``, ...).
        calibration: calibration seeds (per condition; 150 each since the twenty-first session, so that the
            thresholds rest on about 200 successes: with about 70 the band's false alarms on fresh pouring successes
            reached 6-11 % at alpha 0.05, with 200-270 they were 1-2.5 %).
        report: report seeds (per condition and arm).
        delay: the supervised delay sweep.
        alpha: the conformal help requests' target false-alarm rate on successful episodes.
        confidence: 0 = split conformal's marginal rank; delta in (0, 1) = the training-conditional rank, false alarms
            <= alpha for this calibration with probability delta (:func:`teleskill.inference.conformal_band.conformal_rank`).
        window_s: running-score window [s] (0: each decision's own score, :attr:`InferenceConfig.score_window_s`).
        floor_quantile: held-out decision quantile below which ``xi_hat`` is 0 (the default 0.9: CSI acts on the top
            tenth of decisions; see :data:`teleskill.inference.calibrate.DEFAULT_FLOOR_QUANTILE`).
        band_bin_s: time bin [s] of the conformal band of help requests (0 = the single threshold only).
        horizons_s: "failure within h" horizons [s].
        select_horizon_s: the horizon whose calibration AUROC picks the winner.
        lead_s: the report also scores "failure within the first horizon starting ``lead_s`` ahead", decisions
            closer to the onset left out (foresight a person can act on; 0 = no such column).
        select_lead_s: the lead of the selection's AUROC (0: failure within ``select_horizon_s`` from now, which
            also rewards seeing a failure as it happens; ``lead_s`` to select by foresight).
        early_s: "eventual failure from the first ``early_s`` seconds".
        n_boot: bootstrap resamples (episodes) of every interval.
        rnd_steps: RND predictor training steps.
        paper_eps_arm: also run the paper's CSI unchanged on the report seeds (det_std, eps = 2e-3, no
            calibration) beside det_std through the calibrated quantile map.
    """

    policy: str = ""
    repo: str = ""
    task: str = "pick_place"
    workers: int = num(2, ge=1)
    eval_set: list[str] = field(default_factory=list)
    calibration: SeedRange = field(default_factory=lambda: SeedRange(seed=20000, trials=150))
    report: SeedRange = field(default_factory=lambda: SeedRange(seed=40000, trials=50))
    delay: DelaySweep = field(default_factory=DelaySweep)
    alpha: float = num(0.05, gt=0.0, lt=1.0)
    confidence: float = num(0.0, ge=0.0, lt=1.0)
    window_s: float = num(0.0, ge=0.0, le=60.0)
    floor_quantile: float = num(DEFAULT_FLOOR_QUANTILE, ge=0.0, lt=1.0)
    band_bin_s: float = num(1.0, ge=0.0, le=60.0)
    horizons_s: list[float] = num([1.0, 3.0], gt=0.0, le=600.0)
    select_horizon_s: float = num(1.0, gt=0.0, le=60.0)
    lead_s: float = num(0.5, ge=0.0, le=60.0)
    select_lead_s: float = num(0.0, ge=0.0, le=60.0)
    early_s: float = num(3.0, gt=0.0, le=60.0)
    n_boot: int = num(1000, ge=0)
    rnd_steps: int = num(1500, ge=1)
    paper_eps_arm: bool = True


def _measures_logged(trials: list[TrialResult]) -> list[str]:
    from teleskill.inference.measures import MEASURES

    seen = {k for t in trials for d in t.decisions for k, v in d.items() if isinstance(v, float) and math.isfinite(v)}
    return [m for m in MEASURES if m in seen]


class UncertaintyExperiment:
    """Runs :class:`UncertaintyExperimentConfig` into ``out_dir`` (see the module docstring)."""

    def __init__(self, cfg: UncertaintyExperimentConfig, out_dir: str | Path, progress: bool = True) -> None:
        if not cfg.policy or not Path(cfg.policy).is_dir():
            raise ConfigError(f"policy {cfg.policy!r} is not a checkpoint directory; pass --set policy=DIR")
        self.cfg, self.out, self.progress = cfg, Path(out_dir), progress
        self.ckpt = self.out / "policy"

    # -- pipeline ---------------------------------------------------------------------------------------
    def _copy_policy(self) -> None:
        if (self.ckpt / "config.json").exists():
            return
        self.ckpt.mkdir(parents=True, exist_ok=True)
        for name in ("model.safetensors", "config.json", "calibration.json"):
            src = Path(self.cfg.policy) / name
            if src.exists():
                shutil.copy2(src, self.ckpt / name)

    def _novelty(self) -> dict:
        from teleskill.inference.novelty import RND_META, RNDConfig, train_novelty

        if (self.ckpt / RND_META).exists():
            return json.loads((self.ckpt / RND_META).read_text())["facts"]
        if not self.cfg.repo:
            return {"skipped": "no repo given: measure rnd is not logged"}
        ev = self._eval_cfg("probe", 0, 1)
        _, facts = train_novelty(self.ckpt, self.cfg.repo, RNDConfig(steps=self.cfg.rnd_steps), ev.camera,
                                 self.cfg.task, self.progress)
        return facts

    def _eval_cfg(self, name: str, seed: int, trials: int, **kw: Any) -> EvalConfig:
        base = EvalConfig(policy=str(self.ckpt), task=self.cfg.task, trials=trials, seed=seed,
                          workers=self.cfg.workers, progress=self.progress)
        ev = apply_overrides(base, list(self.cfg.eval_set))
        measure, eps = kw.pop("measure", None), kw.pop("eps", None)
        if measure is not None:
            ev = replace(ev, inference=replace(ev.inference, measure=measure))
        if eps is not None:  # a number wins over calibration.json: the paper's normalisation
            ev = replace(ev, inference=replace(ev.inference, eps=eps))
        return replace(ev, **kw)

    def arm(self, name: str, seed: int, trials: int, **kw: Any) -> list[TrialResult]:
        """Run (or reuse) one arm; ``kw`` sets :class:`EvalConfig` fields (``measure=`` the inference measure)."""
        path = self.out / "arms" / name / "results.json"
        if path.exists():
            return EvalResult.from_dict(read_json(path)).trials
        t0 = time.perf_counter()
        res = evaluate(self._eval_cfg(name, seed, trials, **kw), path.parent)
        log.info("arm %s: %d/%d successes, %.0f s", name, res.summary.successes, res.summary.trials,
                 time.perf_counter() - t0)
        return res.trials

    def _calibrate(self, trials: list[TrialResult], csi_measure: str = "") -> dict:
        """Conformal entries of every logged measure from ``trials``' successes, into ``OUT/policy``;
        with ``csi_measure`` (the measure whose xi_hat map drove CSI in ``trials``): replace only the
        help-request thresholds and bands of the existing entries, keep their xi_hat maps."""
        from teleskill.inference.calibrate import (
            conformal_entry,
            conformal_thresholds,
            update_thresholds,
            write_conformal,
        )
        from teleskill.skills.checkpoint import read_meta

        c, cal = self.cfg, self.cfg.calibration
        thresholds_only = bool(csi_measure)
        entries, skipped = {}, {}
        for m in _measures_logged(trials):
            try:
                entries[m] = (conformal_thresholds(trials, m, c.alpha, c.window_s, c.band_bin_s, c.confidence)
                              if thresholds_only else
                              conformal_entry(trials, m, c.alpha, c.window_s, c.floor_quantile, c.band_bin_s,
                                              c.confidence))
            except ValueError as e:
                skipped[m] = str(e)
        source = f"experiment uncertainty: calibration seeds {cal.seed}..{cal.seed + cal.trials - 1}, static + dynamic"
        if thresholds_only:
            from teleskill.inference.policy import read_calibration

            known = set((read_calibration(self.ckpt) or {}).get("conformal", {}))
            entries = {m: e for m, e in entries.items() if m in known}
            if entries:
                update_thresholds(self.ckpt, entries, source + f", CSI driven by {csi_measure}")
        elif entries:
            write_conformal(self.ckpt, entries, str(read_meta(self.ckpt).get("sha256", "")), source)
        return {"thresholds": {m: e["threshold"] for m, e in entries.items()},
                "bands": {m: e["band"] for m, e in entries.items() if e.get("band")},
                "episodes": {m: e["n_calibration_episodes"] for m, e in entries.items()},
                "false_alarm_90pct": {m: e["false_alarm_90pct"] for m, e in entries.items()}, "skipped": skipped}

    def _select(self, trials: list[TrialResult], measures: list[str]) -> tuple[str, dict]:
        from teleskill.evaluation.uncertainty_quality import measure_auroc

        h, lead = self.cfg.select_horizon_s, self.cfg.select_lead_s
        scores = {m: measure_auroc(trials, m, "failure", h, n_boot=0, lead_s=lead)["auroc"] for m in measures}
        ok = {m: a for m, a in scores.items() if not math.isnan(a)}
        if not ok:  # reported as such: the paper's measure stays the default
            log.warning("calibration rollouts: no calibrated measure has an AUROC (no successes or no onsets); "
                        "keeping %s", PAPER_MEASURE)
            return PAPER_MEASURE, scores
        return max(ok, key=ok.get), scores

    # -- analysis -----------------------------------------------------------------------------------------
    def measure_table(self, pool: list[TrialResult], takeover_pool: list[TrialResult], measures: list[str],
                      thresholds: dict[str, float], bands: dict[str, dict] | None = None,
                      op_pool: list[TrialResult] | None = None) -> list[dict]:
        """Per measure: AUROCs on ``pool``; help requests at ``thresholds`` / ``bands`` on ``op_pool``
        (default ``pool``), the rollouts that ran under the CSI the thresholds were calibrated under."""
        from teleskill.evaluation.uncertainty_quality import measure_auroc, measure_rows, operating_point

        c = self.cfg
        rows = [r for r in measure_rows(pool, tuple(c.horizons_s), c.early_s, c.n_boot, lead_s=c.lead_s)
                if r["measure"] in measures]
        for row in rows:
            m = row["measure"]
            row["takeover_1s"] = measure_auroc(takeover_pool, m, "takeover", 1.0, c.n_boot) if takeover_pool else None
            if m in thresholds:
                row["operating"] = operating_point(op_pool or pool, m, thresholds[m], c.window_s)
            if bands and m in bands:
                row["operating_band"] = operating_point(op_pool or pool, m, bands[m], c.window_s)
        return rows

    def csi_table(self, arms: dict[str, list[TrialResult]], references: dict[str, str] | None = None) -> list[dict]:
        """One row per arm. ``references`` maps a CSI-on arm to the CSI-off arm on the same seeds whose xi_hat
        is the same measure: that row gets ``slowdown_net_of_off`` (:func:`teleskill.evaluation.summary.net_slowdown`;
        "high" = the top 20 % of xi_hat ticks) and ``slowdown_net_of_off_xi_hat_above_0.5`` (high = xi_hat > 0.5,
        defined where most ticks sit at xi_hat = 0 and the top 20 % is not)."""
        from dataclasses import asdict

        from teleskill.evaluation.summary import net_slowdown, summarise

        out = []
        summaries = {name: summarise(trials, 0.0, 0.8) for name, trials in arms.items()}
        fixed_all = {name: summarise(trials, 0.5) for name, trials in arms.items()}
        for name, trials in arms.items():
            s = summaries[name]
            ref = summaries.get((references or {}).get(name, ""))
            fixed = fixed_all[name]  # the 80 % quantile is 1.0 where most ticks sit at xi_hat ~ 1
            ref_fixed = fixed_all.get((references or {}).get(name, ""))
            xh = np.array([d["xi_hat"] for t in trials for d in t.decisions if math.isfinite(d.get("xi_hat", math.nan))])
            out.append({"arm": name, "slowdown_xi_hat_above_0.5": fixed.slowdown,
                        "slowdown_net_of_off": net_slowdown(s.speed_ratio_high_low, ref.speed_ratio_high_low)
                        if ref is not None else None,
                        "slowdown_net_of_off_xi_hat_above_0.5": net_slowdown(fixed.speed_ratio_high_low,
                                                                             ref_fixed.speed_ratio_high_low)
                        if ref_fixed is not None else None,
                        "high_ticks_above_0.5": fixed.high_uncertainty["high_ticks"],
                        # one long contact that chatters logs an event per re-touch: count trials too
                        "trials_with_safety_event": sum(1 for t in trials if t.safety_events),
                        "safety_event_kinds": dict(s.safety_event_kinds),
                        **{k: v for k, v in asdict(s).items() if k in (
                "trials", "successes", "success_rate", "success_ci95", "safety_events_per_trial", "divergences",
                "slowdown", "median_speed_factor", "median_xi_hat", "failure_taxonomy", "high_uncertainty")},
                "xi_hat_quantiles": {f"q{int(q * 100):02d}": float(np.quantile(xh, q)) for q in (0.1, 0.5, 0.9)}
                if xh.size else {}})
        return out

    # -- driver -------------------------------------------------------------------------------------------
    def run(self) -> dict:
        from teleskill.evaluation.onsets import onset_table

        c = self.cfg
        self.out.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        self._copy_policy()
        res: dict[str, Any] = {"config": to_dict(c), "software": software_info(), "novelty": self._novelty()}
        cal = c.calibration
        quiet = {"help_requests": False}  # help is scored offline from the logged running score
        cal_trials = (self.arm("cal_static", cal.seed, cal.trials, measure=PAPER_MEASURE, **quiet)
                      + self.arm("cal_dynamic", cal.seed, cal.trials, measure=PAPER_MEASURE, dynamic=True, **quiet))
        measures = _measures_logged(cal_trials)
        res["calibration"] = {"seeds": [cal.seed, cal.seed + cal.trials - 1], "onsets": onset_table(cal_trials)["labels"],
                              **self._calibrate(cal_trials)}
        winner, sel = self._select(cal_trials, measures)
        if winner not in res["calibration"]["thresholds"]:
            log.warning("%s has no conformal calibration (too few successful calibration rollouts): its xi_hat "
                        "stays 1 - exp(-eps xi)", winner)
        res["selection"] = {"winner": winner, "horizon_s": c.select_horizon_s, "lead_s": c.select_lead_s,
                            "calibration_auroc": sel}
        if winner in res["calibration"]["thresholds"]:  # InferenceConfig.measure = "auto" now picks it
            from teleskill.inference.calibrate import write_conformal

            write_conformal(self.ckpt, {}, selected=winner, selection=res["selection"])
            # the thresholds above hold for the calibration arms' CSI; the winner's xi_hat map now drives CSI and
            # changes every score's time course: re-calibrate the thresholds (not the maps) under it
            deployed = (self.arm(f"cal_{winner}_static", cal.seed, cal.trials, measure=winner, **quiet)
                        + self.arm(f"cal_{winner}_dynamic", cal.seed, cal.trials, measure=winner, dynamic=True,
                                   **quiet))
            res["calibration_deployed"] = {"csi_measure": winner, "seeds": [cal.seed, cal.seed + cal.trials - 1],
                                           **self._calibrate(deployed, csi_measure=winner)}
        rep = c.report
        arms: dict[str, list[TrialResult]] = {}
        for cond in ("static", "dynamic"):
            dyn = cond == "dynamic"
            arms[f"csi_on_{winner}_{cond}"] = self.arm(f"rep_{winner}_{cond}", rep.seed, rep.trials, measure=winner,
                                                        dynamic=dyn, **quiet)
            if winner != PAPER_MEASURE:
                arms[f"csi_on_{PAPER_MEASURE}_{cond}"] = self.arm(f"rep_{PAPER_MEASURE}_{cond}", rep.seed, rep.trials,
                                                                   measure=PAPER_MEASURE, dynamic=dyn, **quiet)
            if c.paper_eps_arm:  # the paper unchanged: det_std through 1 - exp(-eps xi), eps = 2e-3
                arms[f"csi_on_{PAPER_MEASURE}_eps_{cond}"] = self.arm(
                    f"rep_{PAPER_MEASURE}_eps_{cond}", rep.seed, rep.trials, measure=PAPER_MEASURE, eps=DEFAULT_EPS,
                    dynamic=dyn, **quiet)
            arms[f"csi_off_{cond}"] = self.arm(f"rep_off_{cond}", rep.seed, rep.trials, measure=winner, dynamic=dyn,
                                               csi=False, **quiet)
        pool = [t for name, trials in arms.items() if name.startswith("csi_on") for t in trials]
        deployed = res.get("calibration_deployed")
        if deployed:  # help requests are scored on the arms that run as the thresholds were calibrated
            op_pool = arms[f"csi_on_{winner}_static"] + arms[f"csi_on_{winner}_dynamic"]
            op_thr, op_bands = deployed["thresholds"], deployed.get("bands", {})
        else:
            op_pool, op_thr, op_bands = pool, res["calibration"]["thresholds"], res["calibration"].get("bands", {})
        d = c.delay
        delay_arms: dict[str, list[TrialResult]] = {}
        for delay in d.delays_s:
            for csi in (True, False):
                name = f"delay_{delay:g}s_csi_{'on' if csi else 'off'}"
                delay_arms[name] = self.arm(name, d.seed, d.trials, measure=winner, csi=csi, dynamic=d.dynamic,
                                            supervisor=True, reaction_delay_s=float(delay))
        takeover_pool = [t for name, trials in delay_arms.items() if name.endswith("csi_on") for t in trials]
        res["pool"] = {"arms": [n for n in arms if n.startswith("csi_on")], "rollouts": len(pool),
                       "successes": sum(bool(t.success) for t in pool), "onsets": onset_table(pool)["labels"],
                       "causes": onset_table(pool)["causes"], "seeds": [rep.seed, rep.seed + rep.trials - 1]}
        res["measures"] = self.measure_table(pool, takeover_pool, measures, op_thr, op_bands, op_pool)
        res["operating_pool"] = {"rollouts": len(op_pool), "successes": sum(bool(t.success) for t in op_pool),
                                 "csi_measure": deployed["csi_measure"] if deployed else "the calibration arms' "
                                 "(thresholds not re-calibrated under the winner's CSI)"}
        # CSI off logs the winner's xi_hat, so only the winner's CSI-on arms have a like-for-like reference
        res["csi"] = self.csi_table(arms, {f"csi_on_{winner}_{cond}": f"csi_off_{cond}" for cond in ("static", "dynamic")})
        res["delay"] = {"seeds": [d.seed, d.seed + d.trials - 1], "rows": self.csi_table(
            delay_arms, {n: n.removesuffix("_on") + "_off" for n in delay_arms if n.endswith("_csi_on")})}
        res["onsets"] = {name: onset_table(trials) for name, trials in {**arms, **delay_arms}.items()}
        res["wall_s"] = time.perf_counter() - t0
        write_json(self.out / "results.json", res)
        from teleskill.evaluation.uncertainty_report import write_uncertainty_report

        write_uncertainty_report(res, {**arms}, pool, self.out)
        return res
