"""``report.md`` and one self-contained ``report.html`` (figures embedded as base64 PNG) from results.

:func:`write_report` takes whatever subset of results exists: a single ``teleskill eval`` result
(an :class:`~teleskill.evaluation.results.EvalResult` dict) or an experiment result
(``{"config", "software", "parts": {...}}`` as written by :mod:`teleskill.evaluation.experiments`), and
writes tables next to the paper's numbers plus the figures of :mod:`teleskill.evaluation.figures`.
Per-trial traces are read from each arm's ``result_file`` when the part lists one.
"""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

from teleskill.evaluation import figures
from teleskill.evaluation.results import EvalResult, read_json
from teleskill.evaluation.summary import net_slowdown, summary_ratio

#: the paper's headline numbers (hardware, 10 trials per cell; see docs and anchors).
PAPER_TABLE2 = {
    ("pouring", "static"): 0.9, ("pouring", "dynamic"): 0.8,
    ("pick_place", "static"): 0.9, ("pick_place", "dynamic"): 0.7,
    ("multi_skill", "static"): 0.8, ("multi_skill", "dynamic"): 0.7,
}  # fmt: skip
PAPER_TRANSITION = 1.0
PAPER_CSI = {"csi_off_divergences": "9/30", "csi_on_divergences": "0/30", "csi_on_slowdown": 0.40}


def _fmt(v: Any, pct: bool = False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if pct:
        return f"{100 * v:.0f} %"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _ci(ci: Any) -> str:
    return f"[{100 * ci[0]:.0f}, {100 * ci[1]:.0f}] %" if ci else "–"


class _Doc:
    """Blocks rendered both as Markdown and as HTML."""

    def __init__(self) -> None:
        self.blocks: list[tuple] = []

    def h(self, text: str, level: int = 2) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def table(self, header: list[str], rows: list[list[Any]]) -> None:
        self.blocks.append(("table", header, [[str(c) for c in r] for r in rows]))

    def img(self, path: Path, caption: str) -> None:
        self.blocks.append(("img", Path(path), caption))

    def markdown(self, base: Path) -> str:
        out = []
        for b in self.blocks:
            if b[0] == "h":
                out.append("#" * b[1] + " " + b[2])
            elif b[0] == "p":
                out.append(b[1])
            elif b[0] == "table":
                out.append("| " + " | ".join(b[1]) + " |")
                out.append("|" + "---|" * len(b[1]))
                out.extend("| " + " | ".join(r) + " |" for r in b[2])
            else:
                out.append(f"![{b[2]}]({b[1].relative_to(base).as_posix()})\n\n*{b[2]}*")
            out.append("")
        return "\n".join(out)

    def html(self, title: str) -> str:
        out = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>"
               "body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
               "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
               "font-size:0.9em}th{background:#eee}img{max-width:100%}figcaption{font-style:italic;"
               "font-size:0.85em}</style></head><body>"]
        for b in self.blocks:
            if b[0] == "h":
                out.append(f"<h{b[1]}>{html.escape(b[2])}</h{b[1]}>")
            elif b[0] == "p":
                out.append(f"<p>{html.escape(b[1])}</p>")
            elif b[0] == "table":
                out.append("<table><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in b[1]) + "</tr>")
                out.extend("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in b[2])
                out.append("</table>")
            else:
                data = base64.b64encode(b[1].read_bytes()).decode("ascii")
                out.append(f"<figure><img alt='{html.escape(b[2])}' src='data:image/png;base64,{data}'>"
                           f"<figcaption>{html.escape(b[2])}</figcaption></figure>")
        out.append("</body></html>")
        return "\n".join(out)


def _load_arm(arm: dict, base: Path) -> EvalResult | None:
    """An arm's full result (with traces) from its ``result_file`` (relative to ``base``), or None."""
    f = arm.get("result_file")
    if not f:
        return None
    p = Path(f) if Path(f).is_absolute() else base / f
    return EvalResult.from_dict(read_json(p)) if p.exists() else None


def _arm_rows(arms: dict[str, dict]) -> list[list[Any]]:
    rows = []
    for name, a in arms.items():
        s = a["summary"]
        rows.append([name, f"{s['successes']}/{s['trials']}", _fmt(s["success_rate"], True), _ci(s["success_ci95"]),
                     s["divergences"], _fmt(s["safety_events_per_trial"]), _fmt(s["takeovers_per_trial"]),
                     _fmt(s["help_requests_per_trial"]), _fmt(s["slowdown"], True),
                     ", ".join(f"{k}: {v}" for k, v in s["failure_taxonomy"].items()) or "–"])
    return rows


ARM_HEADER = ["arm", "success", "rate", "Wilson 95 %", "divergences", "safety ev./trial", "takeovers/trial",
              "help req./trial", "slow-down (high xi_hat)", "failures"]


def _traces(doc: _Doc, res: EvalResult, fig_dir: Path, name: str) -> None:
    """xi_hat trace of the arm's most eventful trial (most take-overs + help requests, then first failure)."""
    if not res.trials:
        return
    trial = max(res.trials, key=lambda t: (t.takeovers + t.help_requests, not t.success, -t.index))
    doc.img(figures.xi_hat_trace(trial, fig_dir / f"xi_{name}.png"),
            f"{name}: xi_hat and speed factor over time, human control shaded, help requests dotted")


def _part_eval(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("Evaluation")
    doc.table(ARM_HEADER, _arm_rows(part["arms"]))
    loaded = {n: _load_arm(a, base) for n, a in part["arms"].items()}
    bars = [{"label": n, "successes": a["summary"]["successes"], "trials": a["summary"]["trials"], "paper": None}
            for n, a in part["arms"].items()]
    doc.img(figures.success_bars(bars, fig_dir / "eval_success.png"), "success rate with Wilson 95 % intervals")
    for n, r in loaded.items():
        if r is not None:
            hu = r.summary.high_uncertainty
            doc.p(f"{n}: high uncertainty = {hu.get('rule')} (threshold {_fmt(hu.get('threshold'))}, "
                  f"{hu.get('high_ticks')} of {hu.get('robot_ticks')} robot ticks); "
                  f"{r.trials_per_minute:.2f} trials/min with {r.config.get('workers')} "
                  f"{r.config.get('backend', 'local')} workers; {r.retries} trial(s) re-run after a worker died.")
            _traces(doc, r, fig_dir, n)
    present = {n: r.trials for n, r in loaded.items() if r is not None}
    if present:
        doc.img(figures.speed_factor_hist(present, fig_dir / "eval_speed_factor.png"), "applied speed factor")


def _part_table2(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("Table II: task success (static / dynamic) and configuration transitions")
    rows, bars = [], []
    for c in part["cells"]:
        paper = PAPER_TABLE2.get((c["task"], c["condition"]))
        rows.append([c["task"], c["condition"], f"{c['successes']}/{c['trials']}", _fmt(c["rate"], True),
                     _ci(c["ci95"]), _fmt(paper, True)])
        bars.append({"label": f"{c['task']} {c['condition']}", "successes": c["successes"], "trials": c["trials"],
                     "paper": paper})
    doc.table(["task", "condition", "success", "rate", "Wilson 95 %", "paper (n=10)"], rows)
    tr = part.get("transition")
    if tr:
        doc.p(f"Configuration transitions (multi-skill episodes that start in the other mode): "
              f"{tr['ok']}/{tr['needed']} = {_fmt(tr['rate'], True)} {_ci(tr['ci95'])}; paper "
              f"{_fmt(PAPER_TRANSITION, True)}.")
    if bars:
        doc.img(figures.success_bars(bars, fig_dir / "table2_success.png"), "Table II success rates vs the paper")
    doc.table(ARM_HEADER, _arm_rows(part["arms"]))


def _part_csi(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("CSI stability study")
    on, off = part["arms"].get("csi_on"), part["arms"].get("csi_off")
    rows = []
    net = net_slowdown(summary_ratio((on or {}).get("summary")), summary_ratio((off or {}).get("summary")))
    for name, a, paper_div in (("CSI off", off, PAPER_CSI["csi_off_divergences"]),
                               ("CSI on", on, PAPER_CSI["csi_on_divergences"])):
        if a is None:
            continue
        s = a["summary"]
        rows.append([name, f"{s['divergences']}/{s['trials']}", paper_div, f"{s['successes']}/{s['trials']}",
                     _fmt(s["slowdown"], True), _fmt(net, True) if name == "CSI on" else "–",
                     _fmt(PAPER_CSI["csi_on_slowdown"], True) if name == "CSI on" else "–"])
    doc.table(["arm", "divergences", "paper", "success", "slow-down at high xi_hat", "net of CSI off", "paper"], rows)
    doc.p("Divergence = a safety event (self/table collision, joint limit, over-speed) or a forced stop. "
          "Both arms run the same weights on the same seeds; CSI off executes the prior's skill without dropout, "
          "with no blending, no slow-down and no help requests (its MC-dropout passes run only to be measured). "
          "Slow-down at high xi_hat = 1 - median TCP speed at the "
          "arm's top-20 % xi_hat robot ticks / at its other robot ticks; the CSI-off arm's (if any) is the "
          "correlation of uncertainty with naturally slow phases, not caution. Net of CSI off = 1 - (CSI on's "
          "ratio) / (CSI off's ratio): CSI's own slow-down, with the task's phases taken out.")
    loaded = {n: _load_arm(a, base) for n, a in part["arms"].items()}
    present = {n: r.trials for n, r in loaded.items() if r is not None}
    if present:
        doc.img(figures.speed_factor_hist(present, fig_dir / "csi_speed_factor.png"), "speed factor, CSI on vs off")
    if loaded.get("csi_on") is not None:
        _traces(doc, loaded["csi_on"], fig_dir, "csi_on")


def _part_delay(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("Tolerance to human error: supervisor reaction delay")
    pts = part["points"]
    doc.table(["delay [s]", "CSI", "trials", "failure rate", "divergences", "safety ev./trial", "takeovers/trial"],
              [[p["delay_s"], "on" if p["csi"] else "off", p["trials"], _fmt(p["failure_rate"], True),
                p["divergences"], _fmt(p["safety_events_per_trial"]), _fmt(p["takeovers_per_trial"])] for p in pts])
    if pts:
        doc.img(figures.delay_sweep(pts, fig_dir / "delay_sweep.png"), "failures and divergences vs reaction delay")


def _part_uncertainty(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("Uncertainty quality (AUROC of xi_hat)")
    doc.table(["source", "label", "AUROC", "positives", "negatives"],
              [[r["source"], r["label"], _fmt(r["auroc"]), r["positives"], r["negatives"]] for r in part["rows"]])
    doc.p("0.5 = no better than chance. FAIL-Detect / FIPER style detectors (density / RND scores with conformal "
          "thresholds) are the state of the art to compare against on the same rollouts.")


def _part_sap(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("Shared-autonomy rounds (sap)")
    if part.get("unavailable"):
        doc.p(f"not run: {part['unavailable']}")
        return
    start = part.get("start_policy")
    if start:
        doc.p(f"The rounds start from a policy trained on the task's first {start['demonstrations']} demonstrations "
              f"only (`sap.start_demonstrations`; {start['checkpoint']}); \"before\" below is that policy.")
    rounds = part.get("rounds", [])
    keys = sorted({k for r in rounds for k in r if not isinstance(r[k], dict | list)})
    doc.table(keys, [[_fmt(r.get(k)) for k in keys] for r in rounds])
    auto, sup = part.get("autonomy"), part.get("supervised")
    rows = []
    for label, d in (("autonomous success (no supervisor)", auto), ("supervised", sup)):
        if not d:
            continue
        for when in ("before", "after"):
            r = d[when]
            rows.append([label, f"{when} ({r['arm']})", f"{r['successes']}/{r['trials']}",
                         _fmt(r.get("human_action_ratio"), True) if "human_action_ratio" in r else "-",
                         str(r.get("help_requests", "-"))])
    if rows:
        seeds = (auto or sup)["seeds"]
        doc.p(f"Before the first round and after the last, on the same evaluation seeds {seeds[0]}-{seeds[1]}:")
        doc.table(["measure", "policy", "success", "human-action ratio", "help requests"], rows)
    if sup:
        fall = sup["relative_fall"]
        moved = f"rose by {_fmt(-fall, True)}" if fall < 0 else f"fell by {_fmt(fall, True)}"
        doc.p(f"Human-action ratio on the same scenes {moved} (target: a fall of a third): "
              f"{'met' if sup['fell_by_a_third'] else 'missed'}.")


def _part_rotation(doc: _Doc, part: dict, base: Path, fig_dir: Path) -> None:
    doc.h("Rotation-constraint validation (paper Fig. 5)")
    rows = []
    for mode, m in part["modes"].items():
        rows.append([mode, *(f"[{m['limits'][a][0]:g}, {m['limits'][a][1]:g}]" for a in ("alpha", "beta", "gamma")),
                     f"{m['max_violation_deg']:.2g}", _fmt(m["clipped_fraction"], True)])
    doc.table(["mode", "alpha limit [deg]", "beta limit [deg]", "gamma limit [deg]", "max violation [deg]",
               "samples clipped"], rows)
    doc.img(figures.rotation_plot(part, fig_dir / "rotation_constraints.png"),
            "operator (grey) vs constrained (blue) plane-projected angles; green band = Table I limits")


PARTS = {"eval": _part_eval, "table2": _part_table2, "csi": _part_csi, "delay": _part_delay,
         "uncertainty": _part_uncertainty, "sap": _part_sap, "rotation": _part_rotation}


def as_experiment(results: dict, base: Path) -> dict:
    """Wrap a single ``teleskill eval`` result as an experiment with one ``eval`` part."""
    if "parts" in results:
        return results
    arm = {"summary": results["summary"], "result_file": str(base / "results.json")}
    return {"config": results.get("config", {}), "software": results.get("software", {}),
            "parts": {"eval": {"arms": {results.get("config", {}).get("task", "eval"): arm}}}}


def write_report(results: dict, out_dir: str | Path, title: str = "teleskill evaluation report") -> tuple[Path, Path]:
    """Write ``out_dir/report.md``, ``out_dir/report.html`` and ``out_dir/figures/*.png``.

    Args:
        results: an experiment result (any subset of parts) or one eval result.
        out_dir: output folder; relative ``result_file`` paths are resolved against it.
        title: report title.

    Returns:
        ``(report.md, report.html)`` paths.
    """
    base = Path(out_dir)
    fig_dir = base / "figures"
    res = as_experiment(results, base)
    doc = _Doc()
    doc.h(title, 1)
    sw = res.get("software", {})
    doc.p("Software: " + (", ".join(f"{k} {v}" for k, v in sw.items()) or "unknown") + ".")
    doc.p("All numbers are measured in the MuJoCo simulation; the paper's numbers are from hardware with 10 trials "
          "per cell. Intervals are Wilson 95 % score intervals.")
    for name, fn in PARTS.items():
        part = res.get("parts", {}).get(name)
        if part is not None:
            fn(doc, part, base, fig_dir)
            if "wall_s" in part:
                doc.p(f"(part {name}: {part['wall_s']:.0f} s wall time)")
    base.mkdir(parents=True, exist_ok=True)
    md, ht = base / "report.md", base / "report.html"
    md.write_text(doc.markdown(base))
    ht.write_text(doc.html(title))
    return md, ht
