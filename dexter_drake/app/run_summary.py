"""What a run prints when it ends: headline metrics beside the paper's, the files, the next command.

`reproduce`, `explore` (and any command that runs experiments) end with
`run_summary(summaries, out)`: per experiment, the metrics the paper reports
(the rows of the results page, `app.report`, that carry a paper value) with
the measured value beside Hart (2009)'s, then where every file went and the
commands to run next (`dexter-drake report`, `dexter-drake plot`). A metric
the run does not define (a model that never quiesced) prints "-".
"""

from __future__ import annotations

import json
import shlex
from pathlib import Path
from typing import Mapping

from dexter_drake.app.report import _rows as report_rows
from dexter_drake.app.run_config import PAPER
from dexter_drake.app.trial_store import FOLDER, TrialStore

#: What the report prints where the paper gives no value.
NOT_REPORTED = "–"


def headline_rows(experiment: str, summary: Mapping) -> list[tuple[str, str, str]]:
    """(metric, Hart (2009), measured) for the metrics the paper reports, in the report's order."""
    rows = report_rows(experiment, PAPER.get(experiment, {}), {summary.get("mode", "run"): summary})
    return [(metric, paper, values[0].replace(NOT_REPORTED, "-")) for metric, paper, values in rows
            if paper != NOT_REPORTED and not metric.startswith("trials ×")]


def _table(rows: list[tuple[str, str, str]]) -> list[str]:
    header = ("metric", "Hart (2009)", "measured")
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(3)]
    fmt = "  {:<%d}  {:<%d}  {}" % (widths[0], widths[1])
    return [fmt.format(*header), fmt.format(*("-" * w for w in widths))] + [fmt.format(*r) for r in rows]


def _files(out: Path, experiments) -> list[str]:
    lines = []
    for name in experiments:
        folder = out / name
        files = sorted(p.name for p in folder.iterdir() if p.is_file()) if folder.is_dir() else []
        lines.append(f"  {folder}/: {', '.join(files) if files else '(nothing written)'}")
    store = out / FOLDER
    if store.is_dir():
        lines.append(f"  {store}/: {len(TrialStore(store).keys())} finished trials (a rerun reuses them; "
                     "--fresh recomputes)")
    return lines


def run_summary(summaries: Mapping[str, Mapping], out: Path | None, command: str = "reproduce") -> str:
    """The text printed at the end of a run of `summaries` ({experiment: summary.json dict}).

    Args:
        summaries: the run's summaries, by experiment.
        out: the output folder (None: nothing was written).
        command: the subcommand that ran (for the hint of how to keep the files).
    """
    lines: list[str] = []
    modes = set()
    for name, s in summaries.items():
        modes.add(s.get("mode", "sampled"))
        lines.append(f"{name} ({s.get('mode')} mode, {s.get('trials')} trials × {s.get('actions')} actions, "
                     f"seed {s.get('seed')})")
        rows = headline_rows(name, s)
        lines += _table(rows) if rows else ["  (the paper reports no figure for this scenario)"]
        lines.append("")
    if out is None:
        lines.append(f"files: none written; add --out DIR to `dexter-drake {command}` to keep "
                     "summary.json, trials.npz and the figures")
        return "\n".join(lines)
    out = Path(out)
    lines.append("files:")
    lines += _files(out, summaries)
    flag = {"sampled": "--sampled", "paper": "--paper", "physics": "--physics"}
    report = " ".join(f"{flag[m]} {shlex.quote(str(out))}" for m in sorted(modes) if m in flag)
    lines += ["next:",
              f"  dexter-drake report {report}   # the results page beside the paper: "
              f"{out / 'results.md'}",
              f"  dexter-drake plot {shlex.quote(str(out))}   # redraw the figures from summary.json and trials.npz"]
    return "\n".join(lines)


def json_lines(summaries: Mapping[str, Mapping]) -> str:
    """One JSON line per experiment: its habituation step, counts before quiescence and headline."""
    return "\n".join(json.dumps({"experiment": name, "habituation_step": s["habituation_step"],
                                 "actions_before_quiescence": s["actions_before_quiescence"],
                                 "headline": s["headline"]}, sort_keys=True)
                     for name, s in summaries.items())
