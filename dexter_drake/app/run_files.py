"""A run's result folder written from its trials without building it in memory.

`write_trials_run` streams `trials.npz` from the trials' per-step arrays into a
scratch file beside the folder (`npz_stream`: one chunk in memory at a time), draws
the figures from what they need (the per-step rewards and changes of an unbinned
run; a binned summary's own curves otherwise) and hands all of it to
`result_folder.write_run`, which moves the scratch file in and lists its sha256.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from dexter_drake.app.figures import Event, figures
from dexter_drake.app.result_folder import write_run
from dexter_drake.atomic_io import scratch_path
from dexter_drake.npz_stream import write_npz_stream

#: The trial arrays the figures read (`figures.draw`).
FIGURE_ARRAYS = ("reward", "change", "first_quiescence_execution")


def figure_arrays(summary: Mapping, results: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """The stacked trial arrays the figures use: all three for an unbinned summary, only
    the quiescence counts (small) for a binned one, whose curves come from the summary."""
    keys = FIGURE_ARRAYS if int(summary.get("curve_bin", 1)) == 1 else FIGURE_ARRAYS[2:]
    return {k: np.stack([r[k] for r in results]) for k in keys if k in results[0]}


def write_trials_run(folder: Path, names: Sequence[str], results: Sequence[Mapping[str, np.ndarray]],
                     summary: Mapping, events: Sequence[Event] = (), other: Mapping[str, bytes] | None = None) -> dict:
    """Writes `folder` whole: trials.npz (per-trial arrays stacked, action_names first),
    the figures, `other` files (name -> bytes) and summary.json; returns the summary as written."""
    scratch = scratch_path(folder, "trials.npz")
    try:
        write_npz_stream(scratch, {"action_names": np.array(names), **{k: [r[k] for r in results]
                                                                       for k in results[0]}})
        files = {"trials.npz": scratch, **figures(summary, figure_arrays(summary, results), events),
                 **(other or {})}
        return write_run(folder, files, summary)
    finally:
        scratch.unlink(missing_ok=True)
