"""The report of ``teleskill experiment uncertainty``: measure table, ROC figure, CSI ablation, speed vs xi_hat."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from teleskill.evaluation.results import TrialResult


def _calibration_size(res: dict, c: dict) -> list[str]:
    """A line on how many successes set the thresholds and what false-alarm rate they hold with probability 0.9."""
    cal = res.get("calibration_deployed") or res.get("calibration") or {}
    winner = res.get("selection", {}).get("winner", "")
    n, bound = cal.get("episodes", {}).get(winner), cal.get("false_alarm_90pct", {}).get(winner)
    if n is None or bound is None:
        return []
    rank = f"confidence {c['confidence']:g}" if c.get("confidence") else "marginal"
    return [f"{winner}'s thresholds come from {n} successful calibration rollouts ({rank} conformal rank): the "
            f"single threshold's false-alarm rate on fresh successes stays below {100 * bound:.1f} % with probability "
            "0.9 over calibration draws (Beta(n + 1 - k, k)); more calibration rollouts narrow it.", ""]


def _f(x: Any, nd: int = 2) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}f}"


def _events(row: dict) -> str:
    """``n`` trials with a safety event and their kinds (``object_collision`` x 3), or – for an older row."""
    n = row.get("trials_with_safety_event")
    if n is None:
        return "–"
    kinds = row.get("safety_event_kinds") or {}
    return f"{n}" + (" (" + ", ".join(f"{k} x {v}" for k, v in sorted(kinds.items())) + ")" if kinds else "")


def _auc(cell: dict | None) -> str:
    if not cell:
        return "–"
    lo, hi = cell["ci95"]
    return f"{_f(cell['auroc'])} [{_f(lo)}, {_f(hi)}] ({cell['positives']}+/{cell['negatives']}-)"


def roc_figure(pool: list[TrialResult], measures: list[str], horizon_s: float, path: Path, lead_s: float = 0.0) -> Path:
    """ROC curves of every measure for "failure within ``horizon_s``" (starting ``lead_s`` ahead: decisions closer
    to the onset left out, :func:`teleskill.evaluation.uncertainty_quality.decision_labels`) over the pooled
    decisions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from teleskill.evaluation.roc import auroc, roc_curve
    from teleskill.evaluation.uncertainty_quality import decision_labels

    fig, ax = plt.subplots(figsize=(5, 5))
    # one colour per measure (tab20: 20 distinct colours; matplotlib's default cycle repeats after 10, and there are
    # more measures than that), every other one dashed
    colours = plt.get_cmap("tab20").colors
    for i, m in enumerate(measures):
        groups = [g for g in (decision_labels(t, m, "failure", horizon_s, lead_s=lead_s) for t in pool) if g is not None]
        if not groups:
            continue
        s = np.concatenate([g[0] for g in groups])
        y = np.concatenate([g[1] for g in groups])
        fpr, tpr = roc_curve(s, y)
        ax.plot(fpr, tpr, lw=2.5 if m == "det_std" else 1.5, color=colours[(2 * i + i // 10) % len(colours)],
                ls="-" if i % 2 == 0 else "--", label=f"{m} ({_f(auroc(s, y))})")
    ax.plot([0, 1], [0, 1], "k:", lw=1, label="chance")
    ax.set_xlabel("false-positive rate (decisions)")
    ax.set_ylabel("true-positive rate")
    ax.set_title(f"failure within {horizon_s:g} s of onset" if not lead_s else
                 f"failure in {lead_s:g}-{lead_s + horizon_s:g} s (foresight)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def speed_figure(arms: dict[str, list[TrialResult]], path: Path) -> Path:
    """Applied speed factor and TCP speed against xi_hat over the robot ticks of the CSI-on arms."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from teleskill.evaluation.summary import robot_tick_arrays

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 4))
    for name, trials in arms.items():
        if not name.startswith("csi_on"):
            continue
        xh, v, sf = robot_tick_arrays(trials)
        a1.scatter(xh, sf, s=2, alpha=0.3, label=name)
        bins = np.linspace(0, 1, 11)
        idx = np.clip(np.digitize(xh, bins) - 1, 0, 9)
        med = [np.median(v[idx == i]) if (idx == i).sum() >= 20 else np.nan for i in range(10)]
        a2.plot(0.5 * (bins[1:] + bins[:-1]), med, "o-", label=name)
    a1.set_xlabel("xi_hat")
    a1.set_ylabel("applied speed factor")
    a2.set_xlabel("xi_hat (bins of 0.1, >= 20 ticks)")
    a2.set_ylabel("median TCP speed [m/s]")
    a1.legend(fontsize=7, markerscale=5)
    a2.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_uncertainty_report(res: dict, arms: dict[str, list[TrialResult]], pool: list[TrialResult], out: Path) -> Path:
    """Write ``out/report.md`` (and its figures) from the experiment's results."""
    measures = [r["measure"] for r in res["measures"]]
    h0 = res["config"]["horizons_s"][0]
    roc_figure(pool, measures, h0, out / "roc_failure.png")
    lead = float(res["config"].get("lead_s", 0.0))
    if lead > 0:
        roc_figure(pool, measures, h0, out / "roc_failure_lead.png", lead)
    speed_figure(arms, out / "speed_vs_xi_hat.png")
    c = res["config"]
    cal, rep, dl = c["calibration"], c["report"], c["delay"]
    lines = ["# Uncertainty measures: failure prediction, conformal help requests, CSI ablation", "",
             f"Policy `{c['policy']}`, task `{c['task']}`. Seeds: calibration/selection {cal['seed']}..{cal['seed'] + cal['trials'] - 1} "
             f"(static + dynamic, {cal['trials']} each); report {rep['seed']}..{rep['seed'] + rep['trials'] - 1} "
             f"(never used for tuning); delay sweep {dl['seed']}..{dl['seed'] + dl['trials'] - 1}. "
             f"Wall time {res['wall_s']:.0f} s.", "",
             f"Winner on the calibration seeds (AUROC, failure within {res['selection']['horizon_s']:g} s"
             + (f" starting {res['selection']['lead_s']:g} s ahead" if res["selection"].get("lead_s") else "") + "): "
             f"**{res['selection']['winner']}** — " + ", ".join(
                 f"{m} {_f(a)}" for m, a in res['selection']['calibration_auroc'].items()), "",
             f"Pool: {res['pool']['rollouts']} CSI-on report rollouts ({', '.join(res['pool']['arms'])}), "
             f"{res['pool']['successes']} successes; onset labels {res['pool']['onsets']}; causes {res['pool']['causes']}.", "",
             "## Measures side by side (report seeds; AUROC [95 % episode bootstrap] (positive/negative decisions))", "",
             f"`failure_<h>s_after_<lead>s`: the onset falls in (t + lead, t + lead + h]; decisions closer than lead to "
             f"the onset are left out, so a measure scores only by what it sees that far ahead (lead_s "
             f"{c.get('lead_s', 0):g} s).", ""]
    keys = [k for k in res["measures"][0] if k not in ("measure", "operating", "operating_band")] if res["measures"] else []
    lines.append("| measure | " + " | ".join(keys) + " |")
    lines.append("|---|" + "---|" * len(keys))
    for r in res["measures"]:
        lines.append(f"| {r['measure']} | " + " | ".join(_auc(r.get(k)) for k in keys) + " |")
    opp = res.get("operating_pool", {})
    window = f"running mean over {c['window_s']:g} s" if c["window_s"] else "each decision's own score"
    lines += ["", f"## At the conformal operating threshold and band (alpha {c['alpha']:g}, {window}; "
              "report seeds)", "",
              f"Scored on {opp.get('rollouts', res['pool']['rollouts'])} report rollouts ({opp.get('successes', '?')} "
              f"successes) with CSI driven by {opp.get('csi_measure', 'the pool')}, thresholds calibrated under the "
              "same CSI. Band: the time-varying one-sided conformal band (`teleskill.inference.conformal_band`).", "",
              *_calibration_size(res, c),
              "| measure | threshold | detection (failures with onset) | false alarms on fresh successes [Wilson 95 %] | "
              "median lead [s] | timeouts without event alarmed |", "|---|---|---|---|---|---|"]
    bands = res["calibration"].get("bands", {})
    for r, key in ((r, k) for r in res["measures"] for k in ("operating", "operating_band")):
        op = r.get(key)
        if not op:
            if key == "operating":
                lines.append(f"| {r['measure']} | not calibrated | | | | |")
            continue
        lo, hi = op["false_alarm_ci95"]
        thr = (f"band ({bands[r['measure']]['bin_s']:g} s bins)" if key == "operating_band"
               else f"{op['threshold']:.4g}")
        lines.append(f"| {r['measure']} | {thr} | {op['detected']}/{op['failures_with_onset']} = "
                     f"{_f(op['detection_rate'])} | {op['false_alarms']}/{op['successes']} = {_f(op['false_alarm_rate'])} "
                     f"[{_f(lo)}, {_f(hi)}] | {_f(op['median_lead_s'])} | {op['timeouts_no_event_alarmed']}/"
                     f"{op['timeouts_no_event']} |")
    lines += ["", "## CSI ablation (report seeds, same seeds in every arm)", "",
              "| arm | success [Wilson 95 %] | safety events/trial | trials with a safety event (kinds) | divergences | "
              "slow-down, top 20 % xi_hat ticks | net of CSI off | slow-down, xi_hat > 0.5 | net of CSI off | "
              "median speed factor | xi_hat q10/q50/q90 (decisions) |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["csi"] + res["delay"]["rows"]:
        q = r["xi_hat_quantiles"]
        lo, hi = r["success_ci95"]
        lines.append(f"| {r['arm']} | {r['successes']}/{r['trials']} [{_f(lo)}, {_f(hi)}] | "
                     f"{_f(r['safety_events_per_trial'])} | {_events(r)} | {r['divergences']} | {_f(r['slowdown'])} | "
                     f"{_f(r.get('slowdown_net_of_off'))} | {_f(r.get('slowdown_xi_hat_above_0.5'))} | "
                     f"{_f(r.get('slowdown_net_of_off_xi_hat_above_0.5'))} | "
                     f"{_f(r['median_speed_factor'], 3)} | "
                     + ("/".join(_f(q[k], 3) for k in ("q10", "q50", "q90")) if q else "–") + " |")
    lines += ["", "![ROC](roc_failure.png)", ""]
    if lead > 0:
        lines += [f"![ROC, {lead:g} s ahead](roc_failure_lead.png)", ""]
    lines += ["![speed](speed_vs_xi_hat.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
