"""``teleskill calibrate`` (``eps`` from repository frames, or ``--alpha``: conformal help requests from
held-out successful rollouts) and ``teleskill novelty`` (the RND novelty model beside a checkpoint)."""

from __future__ import annotations

from pathlib import Path

import typer

from teleskill.inference.calibrate import DEFAULT_FLOOR_QUANTILE

#: below this many successful calibration rollouts ``teleskill calibrate --alpha`` warns: the band's per-bin mean and
#: spread, and the threshold's rank, vary enough from draw to draw to break the stated false-alarm rate. Measured on
#: pouring (twenty-first session, docs/uncertainty.md): 71 successes gave the band 6.4-11.0 % false alarms on four fresh
#: sets at alpha 0.05; 197-268 successes gave 1.1-2.5 % on three.
FEW_CALIBRATION_SUCCESSES = 150


def _conformal(policy: Path, alpha: float, rollouts: list[Path], task: str, episodes: int, seed: int,
               measures: str, window: float, floor_quantile: float, sets: list[str], band_bin: float = 1.0,
               thresholds_only: bool = False, confidence: float = 0.0) -> None:
    from teleskill.config import apply_overrides
    from teleskill.evaluation.harness import EvalConfig, resolve_policy, run_trials
    from teleskill.evaluation.results import read_trials
    from teleskill.inference.calibrate import (
        conformal_entry,
        conformal_thresholds,
        update_thresholds,
        write_conformal,
    )
    from teleskill.inference.measures import MEASURES
    from teleskill.skills.checkpoint import read_meta

    if rollouts:
        trials = read_trials(rollouts)
        source = "rollouts " + ", ".join(str(p) for p in rollouts)
    else:
        cfg = apply_overrides(EvalConfig(policy=str(policy), task=task, trials=episodes, seed=seed), sets)
        cfg = resolve_policy(cfg)
        trials = run_trials(cfg)
        source = f"{episodes} {task} rollouts, seeds {seed}..{seed + episodes - 1}"
    names = [m.strip() for m in measures.split(",") if m.strip()] or list(MEASURES)
    if thresholds_only:
        from teleskill.inference.policy import read_calibration

        known = set((read_calibration(policy) or {}).get("conformal", {}))
        names = [m for m in names if m in known] if not measures else names
    entries, skipped = {}, {}
    for name in names:
        try:
            entries[name] = (conformal_thresholds(trials, name, alpha, window, band_bin, confidence) if thresholds_only
                             else conformal_entry(trials, name, alpha, window, floor_quantile, band_bin, confidence))
        except ValueError as e:
            skipped[name] = str(e)
    if not entries:
        raise ValueError(f"no measure could be calibrated: {skipped}")
    n_cal = max(e["n_calibration_episodes"] for e in entries.values())
    if n_cal < FEW_CALIBRATION_SUCCESSES:
        typer.echo(f"warning: only {n_cal} successful calibration rollouts; with fewer than "
                   f"{FEW_CALIBRATION_SUCCESSES} the false-alarm rate on fresh successes varies by several points "
                   "from one calibration draw to the next (see each measure's 'below X % with probability 0.9'); "
                   "run more rollouts (--episodes, or more --rollouts files)", err=True)
    if thresholds_only:
        path = update_thresholds(policy, entries, source)
        for name, e in entries.items():
            band = f", band of {len(e['band']['threshold'])} x {band_bin:g} s bins" if e["band"] else ""
            typer.echo(f"{name:>12}: threshold {e['threshold']:.4g}{band} ({e['n_calibration_episodes']} episodes; "
                       f"false alarms below {100 * e['false_alarm_90pct']:.1f} % with probability 0.9; xi_hat map kept)")
        typer.echo(f"wrote {path}")
        return
    from teleskill.evaluation.uncertainty_quality import measure_auroc

    aurocs = {m: measure_auroc(trials, m, "failure", 1.0, n_boot=0)["auroc"] for m in entries}
    ranked = {m: a for m, a in aurocs.items() if a == a}  # NaN without failure onsets
    selected = max(ranked, key=ranked.get) if ranked else ""
    path = write_conformal(policy, entries, str(read_meta(policy).get("sha256", "")), source, selected,
                           {"label": "failure within 1 s", "auroc": aurocs, "rollouts": source})
    n_ok = sum(bool(t.success) for t in trials)
    typer.echo(f"{n_ok}/{len(trials)} calibration rollouts succeeded ({source})")
    for name, e in entries.items():
        band = (f"; band {min(e['band']['threshold']):.4g}..{max(e['band']['threshold']):.4g} over "
                f"{len(e['band']['threshold'])} x {band_bin:g} s bins") if e.get("band") else ""
        typer.echo(f"{name:>12}: threshold {e['threshold']:.4g} on the {window:g} s running score "
                   f"(alpha {alpha:g}, {e['n_calibration_episodes']} episodes; false alarms below "
                   f"{100 * e['false_alarm_90pct']:.1f} % with probability 0.9){band}")
    for name, why in skipped.items():
        typer.echo(f"{name:>12}: not calibrated ({why})")
    typer.echo(f"selected (AUROC, failure within 1 s, on these rollouts): {selected or 'none: no failure onsets'}")
    typer.echo(f"wrote {path}")


def register(app: typer.Typer) -> None:
    """Add the ``calibrate`` and ``novelty`` verbs."""

    @app.command()
    def calibrate(
        policy: Path = typer.Option(..., "--policy", help="Checkpoint directory (teleskill train output)."),
        repo: Path = typer.Option(None, "--repo", help="Demonstration repository to measure xi on (eps mode)."),
        target_quantile: float = typer.Option(0.95, help="Quantile of in-distribution xi to pin."),
        target_level: float = typer.Option(0.5, help="xi_hat that quantile maps to."),
        median_max: float = typer.Option(0.1, help="Cap on the median in-distribution xi_hat (<= 0: no cap)."),
        samples: int = typer.Option(256, help="(image, state) samples drawn from the repository."),
        k: int = typer.Option(64, help="MC-dropout passes per sample."),
        measure: str = typer.Option("det_std", help="eps mode: det_std (paper) or logdet_std."),
        camera: str = typer.Option("", help="Camera the policy sees (default: the checkpoint's)."),
        allow_camera_mismatch: bool = typer.Option(False, "--allow-camera-mismatch",
                                                   help="Calibrate on a camera other than the checkpoint's."),
        task: str = typer.Option("", help="eps mode: only episodes of this task; --alpha: the rollouts' task."),
        seed: int = typer.Option(0, help="Seed of the sample draw and dropout masks; --alpha: seed of rollout 0."),
        alpha: float = typer.Option(0.0, help="Conformal mode: at most this fraction of successful episodes "
                                    "requests help (e.g. 0.05); calibrates on held-out successful rollouts."),
        rollouts: list[Path] = typer.Option([], "--rollouts", help="--alpha: results.json files of held-out "
                                            "rollouts (teleskill eval); without them, --episodes are run."),
        episodes: int = typer.Option(200, help="--alpha: rollouts to run (seeds SEED..SEED+N-1) without --rollouts. "
                                     f"Aim for >= {FEW_CALIBRATION_SUCCESSES} successes: with about 70 the band's "
                                     "false alarms on fresh successes reached 6-11 % (alpha 5 %), with about 200-270 "
                                     "1-2.5 % (docs/uncertainty.md)."),
        measures: str = typer.Option("", help="--alpha: comma-separated measures to calibrate (default: all)."),
        window: float = typer.Option(0.0, help="--alpha: running-score window [s] (InferenceConfig.score_window_s; 0 = each decision's own score)."),
        floor_quantile: float = typer.Option(DEFAULT_FLOOR_QUANTILE, help="--alpha: held-out decision quantile below "
                                             "which xi_hat = 0 (CSI acts on the decisions above it; 0.9 = the top tenth)."),
        set_: list[str] = typer.Option([], "--set", help="--alpha rollouts: EvalConfig overrides."),
        band_bin: float = typer.Option(1.0, help="--alpha: time bin [s] of the conformal band that help requests "
                                       "follow (0: the single threshold only)."),
        thresholds_only: bool = typer.Option(False, "--thresholds-only", help="--alpha: replace only the help "
                                             "thresholds and bands, keep the xi_hat maps. Run it on rollouts under "
                                             "the CSI the first --alpha calibration set up: slowing changes the scores."),
        confidence: float = typer.Option(0.0, help="--alpha: 0 = split conformal's marginal guarantee (false alarms "
                                         "<= alpha on average over calibration draws); e.g. 0.9 = false alarms <= "
                                         "alpha for this calibration with probability 0.9 (a higher threshold; needs "
                                         "more episodes: 45 successes at alpha 0.05)."),
    ) -> None:
        """Store CKPT/calibration.json (the weights and config.json are not modified).

        eps mode (--repo): eps = -ln(1 - level) / quantile(xi) over repository frames, lowered if needed so
        that the median xi_hat <= --median-max.

        Conformal mode (--alpha): per measure, the split-conformal threshold on the running score from the
        successful held-out rollouts, a time-varying band (help requests follow it), and the quantile map that
        sets xi_hat from the same rollouts. The thresholds hold for rollouts under the CSI the calibration
        rollouts ran with; once the new map drives CSI, run --alpha --thresholds-only on fresh rollouts.
        """
        from teleskill.errors import TeleskillError
        from teleskill.inference.calibrate import calibrate_checkpoint
        from teleskill.skills.checkpoint import observation_camera

        if alpha > 0.0:
            if task == "" and not rollouts:
                raise typer.BadParameter("--alpha needs --task (pouring, pick_place or multi_skill) or --rollouts")
            try:
                _conformal(policy, alpha, rollouts, task, episodes, seed, measures, window, floor_quantile, set_,
                           band_bin, thresholds_only, confidence)
            except (TeleskillError, ValueError) as e:
                typer.echo(f"calibrate: {e}", err=True)
                raise typer.Exit(1) from e
            return
        if repo is None:
            raise typer.BadParameter("pass --repo DIR (eps from demonstration frames) or --alpha A (conformal)")
        if measure not in ("det_std", "logdet_std"):
            raise typer.BadParameter(f"--measure {measure!r}: use det_std or logdet_std (other measures: --alpha)")
        try:
            camera = observation_camera(policy, camera, allow_camera_mismatch)
            res, path = calibrate_checkpoint(
                policy, repo, target_quantile, target_level, median_max if median_max > 0 else None,
                samples, k, measure, seed, camera, task or None,
            )
        except (TeleskillError, ValueError) as e:
            typer.echo(f"calibrate: {e}", err=True)
            raise typer.Exit(1) from e
        qs = ", ".join(f"{name} {value:.4g}" for name, value in res.xi_quantiles.items())
        typer.echo(f"xi ({res.measure}, K={res.k}, {res.n_samples} samples): {qs}")
        cap = " (lowered by the median cap)" if res.capped_by_median else ""
        typer.echo(f"eps = {res.eps:.6g}{cap}: xi_hat at q{res.quantile:g} = {res.quantile_xi_hat:.3f}, "
                   f"median xi_hat = {res.median_xi_hat:.3f}")
        typer.echo(f"wrote {path}")

    @app.command()
    def novelty(
        policy: Path = typer.Option(..., "--policy", help="Checkpoint directory (teleskill train output)."),
        repo: Path = typer.Option(..., "--repo", help="Demonstration repository the policy was trained on."),
        steps: int = typer.Option(1500, help="Predictor training steps."),
        samples: int = typer.Option(4000, help="(image, state) pairs drawn from the human-controlled steps."),
        camera: str = typer.Option("", help="Camera the policy sees (default: each episode's first)."),
        task: str = typer.Option("", help="Only episodes of this task (default: all)."),
        seed: int = typer.Option(0, help="Seed of the target network, the draw and the batches."),
    ) -> None:
        """Train the RND novelty model on the frozen policy's image features + states, and store the
        demonstrations' normalised states for the state kNN; writes rnd.safetensors / rnd.json and
        state_knn.safetensors / state_knn.json beside the checkpoint (the policy's weights are not modified).
        Enables measure=rnd and measure=state_knn, grip_knn, state_grip_knn."""
        from teleskill.errors import TeleskillError
        from teleskill.inference.novelty import RNDConfig, train_novelty

        try:
            path, facts = train_novelty(policy, repo, RNDConfig(steps=steps, n_samples=samples, seed=seed),
                                        camera, task or None)
        except TeleskillError as e:
            typer.echo(f"novelty: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(f"rnd: loss {facts['loss_first']:.4g} -> {facts['loss_last']:.4g} on {facts['n_samples']} samples "
                   f"in {facts['wall_s']:.1f} s")
        sk = facts.get("state_knn", {})
        sc = sk.get("scales")
        units = (f"; state_grip_knn units (largest held-out demonstration novelty): state {sc[0]:.3g}, gripper "
                 f"{sc[1]:.3g}" if sc else "; no state_grip_knn (one demonstration)")
        typer.echo(f"state_knn: {sk.get('n_states', 0)} demonstration states of {sk.get('n_episodes', 0)} episodes, "
                   f"k = {sk.get('k', 0)}{units}")
        typer.echo(f"wrote {path} and {path.with_name('state_knn.json')}")
