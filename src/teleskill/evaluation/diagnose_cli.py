"""``teleskill diagnose ladder`` and ``curves``: where task success is lost, and whether a task is limited by data,
by compute or by the model; ``help-requests`` and ``calibration-size``: what a conformal calibration delivers on fresh
rollouts."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from teleskill.parallel.backend import BACKEND_HELP, RAY_ADDRESS_HELP


def register(app: typer.Typer) -> None:
    """Add the ``diagnose`` sub-app (``ladder``, ``curves``, ``help-requests``, ``calibration-size``)."""
    sub = typer.Typer(help="Measure where learned skills lose success (the learning ladder and learning curves), and "
                      "check conformal help requests on fresh rollouts.", no_args_is_help=True)
    app.add_typer(sub, name="diagnose")

    @sub.command("ladder")
    def ladder(
        task: str = typer.Option("pick_place", help="Task: pick_place or pouring."),
        policy: str = typer.Option("", "--policy", help="Image policy checkpoint (rungs 3 and 5)."),
        privileged_policy: str = typer.Option("", "--privileged-policy",
                                              help="Checkpoint trained with model.observation=privileged (rung 4)."),
        sap_policy: list[str] = typer.Option([], "--sap-policy", help="Checkpoint after a shared-autonomy round "
                                             "(repeatable, in round order; rung 6)."),
        trials: int = typer.Option(30, help="Seeded scenes per rung (seeds SEED .. SEED+N-1)."),
        seed: int = typer.Option(50_000, help="Seed of the first scene: outside every training and tuning range."),
        camera: str = typer.Option("front", help="The camera the image policy was trained on."),
        out: Path = typer.Option(..., "--out", help="Output folder: ladder.json, ladder.png, operator_repo/."),
        workers: int = typer.Option(2, help="Parallel worker processes."),
        backend: str = typer.Option("local", help=BACKEND_HELP),
        ray_address: str = typer.Option("", "--ray-address", help=RAY_ADDRESS_HELP),
        set_: list[str] = typer.Option([], "--set", help="Override a LadderConfig field, e.g. trial_max_s=20 or "
                                       "sim.pick_place.fruit_x=[0.28,0.38]."),
    ) -> None:
        """Success rung by rung on the same seeded scenes: operator -> action replay -> skill-space replay ->
        privileged prior -> image policy -> after each SAP round. Prints the drop from each rung to the next;
        the last line is one JSON object."""
        from teleskill.config import apply_overrides
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.ladder import LadderConfig, drops, format_ladder, run_ladder

        try:
            cfg = LadderConfig(task=task, policy=policy, privileged_policy=privileged_policy,
                               sap_policies=list(sap_policy), trials=trials, seed=seed, camera=camera, workers=workers,
                               backend=backend, ray_address=ray_address)
            cfg = apply_overrides(cfg, set_)
            rungs = run_ladder(cfg, out)
        except TeleskillError as e:
            typer.echo(f"diagnose ladder: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(format_ladder(rungs))
        typer.echo(f"wrote {out / 'ladder.json'} and {out / 'ladder.png'}")
        typer.echo(json.dumps({"task": task, "rungs": {r.name: r.rate for r in rungs}, "drops": drops(rungs)}))

    @sub.command("curves")
    def curves(
        task: str = typer.Option("pick_place", help="Task: pick_place or pouring."),
        repo: Path = typer.Option(..., "--repo", help="Demonstration repository (the first N episodes train N)."),
        demos: str = typer.Option("25,50,100,200", help="Demonstration counts, comma separated."),
        steps: str = typer.Option("1000,2000,4000", help="Training step counts to evaluate, comma separated."),
        trials: int = typer.Option(20, help="Closed-loop trials per point."),
        seed: int = typer.Option(60_000, help="Seed of the first trial: outside every training and tuning range."),
        camera: str = typer.Option("front", help="The camera the policy sees."),
        out: Path = typer.Option(..., "--out", help="Output folder: curves.json, curves.png, one run per count."),
        workers: int = typer.Option(2, help="Parallel evaluation worker processes."),
        backend: str = typer.Option("local", help=BACKEND_HELP),
        ray_address: str = typer.Option("", "--ray-address", help=RAY_ADDRESS_HELP),
        set_: list[str] = typer.Option([], "--set", help="Override a CurvesConfig field, e.g. 'train=[\"lr=1e-3\"]', "
                                       "train_config=RUN/train_config.toml (a run's recipe as the base), "
                                       "calibrate_level=0 (no per-checkpoint eps) or sim.pick_place.fruit_x=[0.28,0.38]."),
    ) -> None:
        """Closed-loop success against training steps and against the number of demonstrations, on held-out
        seeds (resumable: finished trainings and points are reused). The last line is one JSON object."""
        from teleskill.config import apply_overrides
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.curves import CurvesConfig, format_curves, run_curves

        try:
            cfg = CurvesConfig(task=task, repo=str(repo), demos=[int(x) for x in demos.split(",") if x.strip()],
                               steps=[int(x) for x in steps.split(",") if x.strip()], trials=trials, seed=seed,
                               camera=camera, workers=workers, backend=backend, ray_address=ray_address)
            cfg = apply_overrides(cfg, set_)
            data = run_curves(cfg, out)
        except ValueError as e:
            raise typer.BadParameter(f"--demos/--steps take comma-separated whole numbers ({e})") from e
        except TeleskillError as e:
            typer.echo(f"diagnose curves: {e}", err=True)
            raise typer.Exit(1) from e
        typer.echo(format_curves(data))
        typer.echo(f"wrote {out / 'curves.json'} and {out / 'curves.png'}")
        typer.echo(json.dumps({"task": task, "points": [{k: p[k] for k in ("demos", "steps", "rate")}
                                                       for p in data["points"]]}))

    @sub.command("help-requests")
    def help_requests(
        policy: Path = typer.Option(..., "--policy", help="Checkpoint directory whose calibration.json to check."),
        rollouts: list[Path] = typer.Option(..., "--rollouts", help="results.json of fresh rollouts (teleskill eval "
                                            "on seeds the calibration never saw, under the CSI it was calibrated "
                                            "for; --help-requests off is fine: alarms are scored from the logged "
                                            "scores). Repeatable."),
        measures: str = typer.Option("", help="Comma-separated measures (default: every calibrated one logged)."),
        out: Path = typer.Option(None, "--out", help="Also write help_check.json and help_check.md here."),
    ) -> None:
        """Score a conformal calibration's help requests on fresh rollouts: per measure, the single threshold and
        the band, detection before the onset, false alarms on the fresh successes (Wilson 95 %) and the median
        lead, against the targets (false alarms within alpha + 3 points, lead >= 0.5 s). The last line is one
        JSON object."""
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.help_check import check_help_requests, format_help_check
        from teleskill.evaluation.results import read_trials, write_json
        from teleskill.inference.policy import read_calibration

        try:
            trials = read_trials(rollouts)
            names = [m.strip() for m in measures.split(",") if m.strip()] or None
            rows = check_help_requests(trials, read_calibration(policy) or {}, names)
        except (TeleskillError, ValueError, OSError) as e:
            typer.echo(f"diagnose help-requests: {e}", err=True)
            raise typer.Exit(1) from e
        table = format_help_check(rows)
        typer.echo(f"{len(trials)} fresh rollouts, {sum(bool(t.success) for t in trials)} successes")
        typer.echo(table)
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_json(out / "help_check.json", {"policy": str(policy), "rollouts": [str(p) for p in rollouts],
                                                 "rows": rows})
            (out / "help_check.md").write_text(table + "\n")
            typer.echo(f"wrote {out / 'help_check.json'} and {out / 'help_check.md'}")
        typer.echo(json.dumps({r["measure"] + "/" + r["operating_point"]: {
            "false_alarm_rate": r["false_alarm_rate"], "median_lead_s": r["median_lead_s"],
            "detected": r["detected"], "failures_with_onset": r["failures_with_onset"]} for r in rows}))

    @sub.command("calibration-size")
    def calibration_size(
        calibration: list[Path] = typer.Option(..., "--calibration", help="results.json of calibration rollouts "
                                               "(repeatable); subsets of their successes are calibrated."),
        fresh: list[Path] = typer.Option(..., "--fresh", help="results.json of fresh rollouts to score each "
                                         "calibration on (repeatable; seeds disjoint from --calibration)."),
        measure: str = typer.Option(..., "--measure", help="The measure to calibrate (e.g. state_grip_knn)."),
        alpha: float = typer.Option(0.05, help="Target false-alarm rate."),
        confidence: float = typer.Option(0.0, help="0: marginal conformal rank; e.g. 0.9: training-conditional."),
        window: float = typer.Option(0.0, help="Running-score window [s] (0 = each decision's own score)."),
        band_bin: float = typer.Option(1.0, help="Band time bin [s]."),
        sizes: str = typer.Option("45,70,100,150,200", help="Calibration sizes (successes), comma separated."),
        draws: int = typer.Option(60, help="Random subsets per size."),
        seed: int = typer.Option(0, help="Seed of the subset draws."),
        title: str = typer.Option("", help="Figure title (default: the measure)."),
        out: Path = typer.Option(..., "--out", help="Output folder: calibration_size.json and .png."),
    ) -> None:
        """How the false-alarm rate and lead a conformal calibration delivers on fresh rollouts depend on how many
        successes it was calibrated on. The last line is one JSON object."""
        from teleskill.errors import TeleskillError
        from teleskill.evaluation.figures import calibration_size_figure
        from teleskill.evaluation.help_check import calibration_size_curve
        from teleskill.evaluation.results import read_trials, write_json

        try:
            cal = read_trials(calibration)
            pool = read_trials(fresh)
            cal_seeds, fresh_seeds = {(t.seed, t.task) for t in cal}, {(t.seed, t.task) for t in pool}
            if cal_seeds & fresh_seeds:
                raise ValueError(f"{len(cal_seeds & fresh_seeds)} seeds are in both --calibration and --fresh: "
                                 "score on rollouts the calibration never saw")
            curve = calibration_size_curve(cal, pool, measure, alpha, window, band_bin,
                                           tuple(int(x) for x in sizes.split(",") if x.strip()), draws, seed,
                                           confidence)
        except (TeleskillError, ValueError, OSError) as e:
            typer.echo(f"diagnose calibration-size: {e}", err=True)
            raise typer.Exit(1) from e
        out.mkdir(parents=True, exist_ok=True)
        curve["calibration"], curve["fresh"] = [str(p) for p in calibration], [str(p) for p in fresh]
        write_json(out / "calibration_size.json", curve)
        calibration_size_figure({title or measure: curve}, out / "calibration_size.png")
        for key in ("threshold", "band"):
            o = curve[key]
            typer.echo(f"{key:>9}: " + ", ".join(
                f"n={n}: {100 * m:.1f} % ({100 * lo:.1f}-{100 * hi:.1f})" for n, m, lo, hi in
                zip(curve["sizes"], o["false_alarm_mean"], o["false_alarm_q10"], o["false_alarm_q90"], strict=True)))
        typer.echo(f"wrote {out / 'calibration_size.json'} and {out / 'calibration_size.png'}")
        typer.echo(json.dumps({k: curve[k]["false_alarm_q90"] for k in ("threshold", "band")} | {"sizes": curve["sizes"]}))
