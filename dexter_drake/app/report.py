"""`docs/results.md` from result folders: sampled, paper-mode and physics runs beside the paper.

Each result folder is an `--out` folder of `dexter-drake reproduce` (one
sub-folder per experiment holding `summary.json` and `fig_*.png`); each claims
folder an `--out` folder of `dexter-drake claims` (`claims.json`, `run.json`,
optionally `mechanism.json` and `ablation_*.json`). Their summaries, claims and
figures are copied under `docs/results/` beside the report, so the committed
report cites only committed files, and with no folder given the report is
rebuilt from those copies (`dexter-drake report`). The report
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
RUN_FILES = ("claims.json", "run.json", "mechanism.json", "ablation_readings.json", "ablation_tuning.json")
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


def load_claims(folder: str | Path, flag: str = "--claims") -> dict[str, Any]:
    """{file stem: parsed JSON} of a claims folder (claims.json and run.json, or an ablation file)."""
    root = Path(folder)
    has_run = (root / "claims.json").is_file() and (root / "run.json").is_file()
    if not has_run and not any((root / f).is_file() for f in RUN_FILES[3:]):
        raise ConfigError(str(root), flag, "no claims.json and run.json, nor ablation_*.json "
                          "(a `dexter-drake claims --out` folder)")
    out = {}
    for name in RUN_FILES:
        path = root / name
        if path.is_file():
            try:
                out[Path(name).stem] = json.loads(path.read_text())
            except (OSError, ValueError) as e:
                raise ConfigError(str(path), flag, f"unreadable: {e}") from None
    return out


def _claims_section(claims_runs: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The claims tables (one per claims run), the mechanism and the ablation rows."""
    from dexter_drake.app.claims import table

    if not claims_runs:
        return []
    lines = ["## The claims over many seeds", "",
             "Each claim of Hart (2009) measured on every seed's run (one seed: 25 trials x 100 actions, the "
             "paper's experiment), the estimate the mean over seeds with its 95 % bootstrap interval (over "
             "seeds; over trials for a one-seed run), the seeds in which it holds, the one-sided test of its "
             "direction (Wilcoxon over seeds, Holm-corrected over the run's claims) and the verdict "
             "(`dexter_drake/claims.py`, `dexter_drake/claims_stats.py`; rules in docs/interpretation.md).", ""]
    for name, data in claims_runs.items():
        if "run" not in data:
            lines += [f"### {name}", ""]
            for key in ("ablation_readings", "ablation_tuning"):
                if key in data:
                    lines += _ablation_lines(key, data[key])
            continue
        run = data["run"]
        lines += [f"### {name}: {run['mode']} mode, seeds {_seed_text(run['seeds'])}, {run['trials']} trials x "
                  f"{run['actions']} actions", "", f"`{run['command']}`" + (f" ({run['note']})" if run.get("note") else ""),
                  "", table(data["claims"], markdown=True), ""]
        mech = data.get("mechanism")
        if mech:
            lines += ["Quiescence events (first quiescence of each model in each trial): the share caused by the "
                      "shared normaliser (another model set the running maximum and the change over the model's "
                      "own largest change exceeds epsilon_m), the mean sample count, the share at the model's "
                      "second sample.", "", "| experiment | model | first events | by the normaliser | own "
                      "convergence | mean samples | at 2nd sample |", "|---|---|---|---|---|---|---|"]
            for exp, models in mech.items():
                for m, r in models.items():
                    lines.append(f"| {exp} | {m} | {r['first_events']} | {_fmt(r['share_by_normaliser_first'])} | "
                                 f"{_fmt(r['share_own_convergence_first'])} | {_fmt(r['first_count_mean'])} | "
                                 f"{_fmt(r['first_at_second_sample'])} |")
            lines.append("")
        for key in ("ablation_readings", "ablation_tuning"):
            if key in data:
                lines += _ablation_lines(key, data[key])
    return lines


def _seed_text(seeds: list[int]) -> str:
    return f"{seeds[0]}-{seeds[-1]}" if seeds == list(range(seeds[0], seeds[-1] + 1)) else ", ".join(map(str, seeds))


_ABLATION_CLAIMS = ("table.habituation", "three.habituation", "three.order", "three.counts.red",
                    "three.counts.yellow", "three.counts.blue", "novel.novelty", "novel.surprise")


def _ablation_lines(key: str, data: Mapping) -> list[str]:
    stages = ([("readings of the mechanism", data)] if key == "ablation_readings" else
              [("stage 1, the reading", data["stage1_readings"]),
               ("stage 2, initial Q and the rate filter", data["stage2_q_and_filter"])])
    first = stages[0][1]
    lines = [f"`dexter-drake claims --ablation {key.split('_', 1)[1]} --seeds {_seed_text(first['seeds'])} "
             f"--trials {first['trials']} --actions {first['actions']}`", ""]
    for title, stage in stages:
        lines += [f"Ablation, {title} (seeds {_seed_text(stage['seeds'])}; estimate [95 % CI] and verdict; "
                  f"score: claims reproduced, (claim, seed) pairs holding; best: **{stage['best']}**):", "",
                  "| row | overrides | score | " + " | ".join(_ABLATION_CLAIMS) + " |",
                  "|---|---|---|" + "---|" * len(_ABLATION_CLAIMS)]
        for name, row in stage["rows"].items():
            by_id = {c["id"]: c for c in row["claims"]}
            cells = []
            for cid in _ABLATION_CLAIMS:
                c = by_id.get(cid)
                cells.append("–" if c is None else f"{_fmt(c['estimate'])} [{_fmt(c['ci_low'])}, "
                             f"{_fmt(c['ci_high'])}] {c['verdict']}")
            over = ", ".join(f"{k}={v}" for k, v in row["overrides"].items()) or "(shipped)"
            lines.append(f"| {name} | {over} | {row['score'][0]}, {row['score'][1]} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def render(runs_by_mode: Mapping[str, Mapping[str, dict]], figures: Mapping[tuple[str, str], list[str]],
           sources: Mapping[str, str], claims_runs: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    """The Markdown text of the report."""
    from dexter_drake.app.run_config import PAPER

    lines = ["# Results: the paper's three experiments in three worlds", "",
             "Generated by `dexter-drake report` from the runs committed under `docs/results/` (each named "
             "below by the command that made it). Do not edit by hand; rerun the command.", "",
             "* **sampled**: every trial in the sampled world (the paper's \"realistic Dexter simulator\", "
             "shipped calibration).",
             "* **paper**: the paper's protocol: trial 0 on the simulated robot, the sampled world's success "
             "rates and velocity and size noise refitted from it (`calibration_fitted.yaml`; the position "
             "noise stays hand-set), the other trials sampled.",
             "* **physics**: every trial on the simulated robot (schemas on the MultibodyPlant, features from "
             "perception of rendered images, MMI from contact).", "",
             "Hart (2009): the paper's numbers, Sec. IV-B and Figs. 3-5; \"–\" means not reported or not run.", ""]
    missing = [m for m in MODES_ORDER if m not in runs_by_mode]
    if missing:
        lines += [f"Not in this report (no committed run): {', '.join(missing)} mode. `dexter-drake reproduce "
                  f"--mode {missing[0]} --out DIR` and `dexter-drake claims --mode {missing[0]} --seeds 0 --out DIR` "
                  "make one; `dexter-drake report --{0} DIR` adds it.".format(missing[0]), ""]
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
            f"{r['actions']} --seed {r['seed']}` (`docs/results/{m}/{exp}/summary.json`)"
            for m, r in runs.items()) + ".")
        lines.append("")
        agree = _orderings_agree(exp, runs)
        if agree is not None:
            lines += [f"Physics shows the sampled world's ordering: **{agree}**.", ""]
        for m in modes:
            ph = runs[m].get("physics")
            if not ph:
                continue
            sim = f" ({ph['sim_s_per_action']} s simulated)" if "sim_s_per_action" in ph else ""
            lines.append(f"Physics cost ({m} mode, trials {ph['trials']}): {ph['wall_s_per_action']} s wall "
                         f"per action{sim}, real-time factor {ph['real_time_factor']}, schema policies: "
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
    lines += _claims_section(claims_runs or {})
    return "\n".join(lines).rstrip() + "\n"


def _copy(src: Path, dest: Path) -> None:
    if src.resolve() != dest.resolve():
        write_bytes(dest, src.read_bytes())


def write_report(folders: Mapping[str, str | Path], out: str | Path,
                 claims: Mapping[str, str | Path] | None = None) -> str:
    """Writes the report (and copies of the summaries, figures and claims beside it); returns the Markdown.

    Args:
        folders: {mode: result folder} for any of "sampled", "paper", "physics".
        out: the Markdown file, e.g. docs/results.md; copies go to <out stem>/<mode>/<experiment>/
            and <out stem>/claims/<name>/ next to it.
        claims: {name: `dexter-drake claims --out` folder}.
        With neither folders nor claims, the report is rebuilt from those copies.
    """
    out = Path(out)
    home = out.parent / out.stem
    claims = dict(claims or {})
    if not folders and not claims:
        folders = {m: home / m for m in MODES_ORDER if (home / m).is_dir() and any((home / m).glob("*/summary.json"))}
        claims = {p.name: p for p in sorted((home / "claims").glob("*"))
                  if any((p / f).is_file() for f in ("claims.json", *RUN_FILES[3:]))}
    if not folders and not claims:
        raise ConfigError("<command line>", "--sampled/--paper/--physics/--claims",
                          f"give at least one result folder (none committed under {home})")
    runs = {m: load_summaries(f, f"--{m}") for m, f in folders.items()}
    claims_runs = {name: load_claims(f) for name, f in claims.items()}
    figures: dict[tuple[str, str], list[str]] = {}
    for m, folder in folders.items():
        for exp in runs[m]:
            rel = []
            _copy(Path(folder) / exp / "summary.json", home / m / exp / "summary.json")
            for name in FIGURES:
                src = Path(folder) / exp / name
                if src.is_file():
                    dest = home / m / exp / name
                    _copy(src, dest)
                    rel.append(str(dest.relative_to(out.parent)))
            figures[(m, exp)] = rel
    for name, folder in claims.items():
        for f in RUN_FILES:
            if (Path(folder) / f).is_file():
                _copy(Path(folder) / f, home / "claims" / name / f)
    text = render(runs, figures, {m: str(f) for m, f in folders.items()}, claims_runs)
    write_text(out, text)
    return text
