"""`docs/results.md` from result folders: sampled, paper-mode and physics runs beside the paper.

Each result folder is an `--out` folder of `dexter-drake reproduce` (one
sub-folder per experiment holding `summary.json` and `fig_*.png`). The report
puts, per experiment, the paper's reported figures (`run_config.PAPER`) beside
each mode's measured ones, the physics costs (wall time per action, real-time
factor, MMI success rates), whether physics shows the sampled world's
orderings, and the figures (copied next to the report so the Markdown is
self-contained). Missing modes or experiments are reported as missing, never
invented.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from dexter_drake.atomic_io import write_bytes, write_text
from dexter_drake.errors import ConfigError

MODES_ORDER = ("sampled", "paper", "physics")
EXPERIMENTS = ("table", "three-objects", "novel-surprise")
FIGURES = ("fig_reward.png", "fig_variance_change.png", "fig_quiescence.png")


def load_summaries(folder: str | Path, flag: str) -> dict[str, dict]:
    """{experiment: summary} of a result folder; ConfigError if it is not one."""
    root = Path(folder)
    if not root.is_dir():
        raise ConfigError(str(root), flag, "no such result folder")
    out = {}
    for exp in EXPERIMENTS:
        path = root / exp / "summary.json"
        if path.is_file():
            try:
                out[exp] = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise ConfigError(str(path), flag, f"unreadable summary: {e}") from None
    if not out:
        raise ConfigError(str(root), flag, f"no <experiment>/summary.json for any of {', '.join(EXPERIMENTS)}")
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3g}"
    if isinstance(v, (list, tuple)):
        return "–".join(_fmt(x) for x in v) if len(v) == 2 and all(isinstance(x, (int, float)) for x in v) \
            else ", ".join(_fmt(x) for x in v)
    if isinstance(v, dict):
        return "; ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    return str(v)


def _rows(experiment: str, paper: Mapping, runs: Mapping[str, dict]) -> list[tuple[str, str, list[str]]]:
    """(metric, paper value, [value per mode]) rows of an experiment's table."""
    modes = [m for m in MODES_ORDER if m in runs]

    def each(fn):
        out = []
        for m in modes:
            try:
                out.append(_fmt(fn(runs[m])))
            except (KeyError, TypeError, IndexError):
                out.append("–")
        return out

    rows = [("trials × actions", "25 × 100", each(lambda s: f"{s['trials']} × {s['actions']}")),
            ("habituation step (mean r_aff stays < 0.05)", _fmt(paper.get("habituation_actions")),
             each(lambda s: s["habituation_step"]))]
    names = next(iter(runs.values()))["action_names"][:-1]
    pq = paper.get("actions_before_quiescence", {})
    for n in names:
        rows.append((f"executions before quiescence, {n}", _fmt(pq.get(n)),
                     each(lambda s, n=n: s["actions_before_quiescence"][n])))
    for n in names:
        rows.append((f"executions before settled quiescence, {n}", "–",
                     each(lambda s, n=n: s["actions_before_settled_quiescence"][n])))
    for n in names:
        rows.append((f"executions per trial, {n}", "–", each(lambda s, n=n: s["mean_executions"][n])))
    if experiment == "table":
        rows.append(("REACHTOUCH's change overtakes SEARCHTRACK's at step",
                     _fmt(paper.get("reachtouch_overtakes_searchtrack_after_actions")),
                     each(lambda s: s["headline"]["reachtouch_overtakes_searchtrack_at_step"])))
    if experiment == "three-objects":
        rows.append(("order by executions before quiescence", "red < yellow < blue",
                     each(lambda s: " < ".join(x.split("(")[1].rstrip(")") for x in s["headline"]["order_by_count"]))))
    if experiment == "novel-surprise":
        rows.append(("selection in actions 26-35 (novel blue)", "blue engaged",
                     each(lambda s: s["headline"]["novelty_selection_26_35"])))
        rows.append(("red selection 41-50 → 51-60 (surprise)", "red re-engaged",
                     each(lambda s: s["headline"]["surprise_red_selection"])))
    sel = {m: runs[m]["selection_rate"] for m in modes}
    rows.append(("NOOP share of all actions", "grows as models habituate",
                 [_fmt(sum(v for v in sel[m]["NOOP"] if v is not None) / max(len(sel[m]["NOOP"]), 1))
                  for m in modes]))
    return rows


def orderings(experiment: str, summary: Mapping) -> dict[str, Any]:
    """The qualitative results the paper reports for an experiment, which two worlds should share.

    table: REACHTOUCH's variance change overtakes SEARCHTRACK's (Fig. 3b; the
    paper gives no order of their quiescence); three-objects: the order of
    executions before quiescence;
    novel-surprise: the novel blue ball selected more than red in actions
    26-35, red selected more in 51-60 than in 41-50 and the mean reward
    higher there (surprise, after red is displaced at action 50). A value
    is None when the run does not define it (a model never quiesced).
    """
    h = summary.get("headline", {})
    names = list(summary.get("action_names", []))[:-1]
    out: dict[str, Any] = {}
    if experiment == "three-objects":
        out["order_by_count"] = h.get("order_by_count")
    if experiment == "table":
        out["reachtouch_overtakes_searchtrack"] = h.get("reachtouch_overtakes_searchtrack_at_step") is not None
    if experiment == "novel-surprise" and len(names) >= 2:
        red, blue = names[0], names[1]
        nov, sur = h.get("novelty_selection_26_35"), h.get("surprise_red_selection")
        out["novel_blue_selected_over_red"] = None if not nov else nov[blue] > nov[red]
        out["surprise_red_selected_more"] = None if not sur else sur["51_60"] > sur["41_50"]
        rew = h.get("surprise_mean_reward")
        out["surprise_reward_rises"] = None if not rew else rew["51_60"] > rew["41_50"]
    return out


def orderings_agree(experiment: str, a: Mapping, b: Mapping) -> dict[str, bool | None]:
    """Per ordering of `orderings`: the same in summaries a and b (None: undefined in one)."""
    oa, ob = orderings(experiment, a), orderings(experiment, b)
    return {k: None if oa[k] is None or ob.get(k) is None else oa[k] == ob[k] for k in oa}


def _orderings_agree(experiment: str, runs: Mapping[str, dict]) -> str | None:
    """Physics vs sampled, as a sentence for the report."""
    if "physics" not in runs or "sampled" not in runs:
        return None
    agree = orderings_agree(experiment, runs["physics"], runs["sampled"])
    op, osm = orderings(experiment, runs["physics"]), orderings(experiment, runs["sampled"])
    if all(v is True for v in agree.values()):
        return "yes (" + ", ".join(agree) + ")"
    parts = [f"{k}: physics {op[k]}, sampled {osm[k]}" for k, v in agree.items() if v is not True]
    return "no (" + "; ".join(parts) + ")"


def render(runs_by_mode: Mapping[str, Mapping[str, dict]], figures: Mapping[tuple[str, str], list[str]],
           sources: Mapping[str, str]) -> str:
    """The Markdown text of the report."""
    from dexter_drake.app.run_config import PAPER

    lines = ["# Results: the paper's three experiments in three worlds", "",
             "Generated by `dexter-drake report` from result folders "
             + ", ".join(f"`{m}`: `{sources[m]}`" for m in MODES_ORDER if m in sources) + ".",
             "Do not edit by hand; rerun the command.", "",
             "* **sampled**: every trial in the sampled world (the paper's \"realistic Dexter simulator\", "
             "shipped calibration).",
             "* **paper**: the paper's protocol: trial 0 on the simulated robot, the sampled world refitted "
             "from it (`calibration_fitted.yaml`), the other trials sampled.",
             "* **physics**: every trial on the simulated robot (schemas on the MultibodyPlant, features from "
             "perception of rendered images, MMI from contact).", "",
             "Hart (2009): the paper's numbers, Sec. IV-B and Figs. 3-5; \"–\" means not reported or not run.", ""]
    for exp in EXPERIMENTS:
        runs = {m: runs_by_mode[m][exp] for m in MODES_ORDER if m in runs_by_mode and exp in runs_by_mode[m]}
        if not runs:
            continue
        modes = list(runs)
        header = {"sampled": "sampled", "paper": "paper mode", "physics": "physics"}
        lines += [f"## {exp}", "", "| metric | Hart (2009) | " + " | ".join(header[m] for m in modes) + " |",
                  "|---|---|" + "---|" * len(modes)]
        for metric, paper_value, values in _rows(exp, PAPER.get(exp, {}), runs):
            lines.append(f"| {metric} | {paper_value} | " + " | ".join(values) + " |")
        lines.append("")
        lines.append("Runs: " + "; ".join(
            f"`dexter-drake reproduce --experiment {exp} --mode {m} --trials {r['trials']} --actions "
            f"{r['actions']} --seed {r['seed']}`" for m, r in runs.items()) + ".")
        lines.append("")
        agree = _orderings_agree(exp, runs)
        if agree is not None:
            lines += [f"Physics shows the sampled world's ordering: **{agree}**.", ""]
        for m in modes:
            ph = runs[m].get("physics")
            if not ph:
                continue
            lines.append(f"Physics cost ({m} mode, trials {ph['trials']}): {ph['wall_s_per_action']} s wall "
                         f"per action, real-time factor {ph['real_time_factor']}, schema policies: "
                         f"{', '.join(ph['policy_source'])}.")
            lines.append("")
            fit = runs[m].get("fitted_calibration")
            if fit:
                parts = [f"{k.upper()} success in range {_fmt(fit[k]['success_in_range'])}, out of range "
                         f"{_fmt(fit[k]['success_out_of_range'])}" for k in ("searchtrack", "reachtouch") if k in fit]
                lines.append(f"Calibration fitted from the physics trial (`calibration_fitted.yaml`): "
                             + "; ".join(parts) + ".")
                lines.append("")
            lines.append("| behaviour | executions | MMI success rate | features defined |")
            lines.append("|---|---|---|---|")
            for b, r in ph["behaviours"].items():
                lines.append(f"| {b} | {r['executions']} | {_fmt(r['mmi_success_rate'])} | "
                             f"{_fmt(r['features_defined_rate'])} |")
            lines.append("")
        for m in modes:
            figs = figures.get((m, exp), [])
            if figs:
                lines.append(f"{m}: " + " ".join(f"![{exp} {m} {Path(f).stem}]({f})" for f in figs))
                lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def write_report(folders: Mapping[str, str | Path], out: str | Path) -> str:
    """Writes the report (and copies of the figures beside it); returns the Markdown.

    Args:
        folders: {mode: result folder} for any of "sampled", "paper", "physics".
        out: the Markdown file, e.g. docs/results.md; figures go to
            <out stem>/<mode>/<experiment>/ next to it.
    """
    if not folders:
        raise ConfigError("<command line>", "--sampled/--paper/--physics", "give at least one result folder")
    runs = {m: load_summaries(f, f"--{m}") for m, f in folders.items()}
    out = Path(out)
    figures: dict[tuple[str, str], list[str]] = {}
    for m, folder in folders.items():
        for exp in runs[m]:
            rel = []
            for name in FIGURES:
                src = Path(folder) / exp / name
                if src.is_file():
                    dest = out.parent / out.stem / m / exp / name
                    write_bytes(dest, src.read_bytes())
                    rel.append(str(dest.relative_to(out.parent)))
            figures[(m, exp)] = rel
    text = render(runs, figures, {m: str(f) for m, f in folders.items()})
    write_text(out, text)
    return text

