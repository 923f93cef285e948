"""The one progress display of every multi-trial command: trials done / total, the
cost per unit of work, and the time left, on stderr.

It counts actions as well as trials, because a robot trial takes minutes and its
actions arrive one by one (from pool and cluster workers too, see
`dexter_drake.app.runner`), while a sampled trial takes a fraction of a second.
The rate is shown in the unit that is readable: seconds per action when an action
takes a second or more (the robot), otherwise trials per second (the sampled world).

On a terminal it redraws one line in place (at most `tty_interval` apart); when
stderr is a file or a pipe it writes whole lines, at most one per `log_interval`
seconds, plus the first and the last, so a log holds no carriage-return frames.
Trials taken from the trial store count as done from the start and are left out
of the rate.

Hand-written on purpose: the design card allows the core no package beyond drake,
numpy, scipy, pydot and matplotlib, and a display library (tqdm, rich) as an
optional extra would make the display differ between installs; what is needed
here is one line of text.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import TextIO


def clock(seconds: float | None) -> str:
    """Seconds as H:MM:SS ("?" when unknown)."""
    if seconds is None:
        return "?"
    s = int(round(max(seconds, 0.0)))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


class Progress:
    """Progress of a set of tasks (trials), each of a known number of actions.

    Thread-safe: pool and cluster workers' per-action reports arrive on other threads.

    Args:
        actions: actions per task, in task order.
        label: what runs (e.g. the experiment's name).
        stored: indices of the tasks already done (taken from the trial store).
        stream: where to write (default sys.stderr).
        enabled: False draws nothing (`--quiet`).
        log_interval: s between lines when `stream` is not a terminal.
        tty_interval: s between redraws on a terminal.
        width: characters of the bar.
    """

    def __init__(self, actions: list[int], label: str, stored: frozenset[int] | set[int] = frozenset(),
                 stream: TextIO | None = None, enabled: bool = True, log_interval: float = 5.0,
                 tty_interval: float = 0.1, width: int = 24):
        self.actions = [int(a) for a in actions]
        self.label, self.enabled, self.width = label, enabled, width
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = tty_interval if self.tty else log_interval
        self.stored = frozenset(stored)
        self.steps = [a if i in self.stored else 0 for i, a in enumerate(self.actions)]
        self.finished = set(self.stored)
        self._lock = threading.Lock()
        self._start = time.perf_counter()
        self._last_draw = -float("inf")
        self._drawn: tuple[int, int] | None = None
        self._closed = False
        self._draw(force=True)

    # -- what workers report -------------------------------------------------
    def step(self, task: int, actions_done: int) -> None:
        """Task `task` has finished `actions_done` of its actions (reports may arrive out of order)."""
        with self._lock:
            if task in self.finished:
                return
            self.steps[task] = max(self.steps[task], min(int(actions_done), self.actions[task]))
            self._draw()

    def done(self, task: int) -> None:
        """Task `task` has finished (all its actions)."""
        with self._lock:
            self.finished.add(task)
            self.steps[task] = self.actions[task]
            self._draw()

    def close(self) -> None:
        """Draws the final state and ends the line."""
        with self._lock:
            if self._closed:
                return
            if not self.tty and self._drawn == self._state():
                self._closed = True  # the last line written already shows this state
            else:
                self._draw(force=True)
                self._closed = True
            if self.enabled and self.tty:
                self.stream.write("\n")
                self.stream.flush()

    # -- what is shown -------------------------------------------------------
    def line(self) -> str:
        """The current state as one line of text (no newline)."""
        total, done = len(self.actions), len(self.finished)
        all_actions, actions = sum(self.actions), sum(self.steps)
        stored_actions = sum(self.actions[i] for i in self.stored)
        elapsed = time.perf_counter() - self._start
        run_actions = actions - stored_actions
        run_trials = done - len(self.stored)
        fill = int(round(self.width * actions / all_actions)) if all_actions else self.width
        parts = [f"{self.label} [{'#' * fill}{'.' * (self.width - fill)}] {done}/{total} trials",
                 f"{actions}/{all_actions} actions"]
        if run_actions > 0 and elapsed > 0:
            per_action = elapsed / run_actions
            if per_action >= 1.0:
                parts.append(f"{per_action:.1f} s/action")
            elif run_trials > 0:
                parts.append(f"{run_trials / elapsed:.1f} trials/s")
            else:
                parts.append(f"{1.0 / per_action:.0f} actions/s")
            left = (all_actions - actions) * per_action
        else:
            left = None if actions < all_actions else 0.0
        parts.append(f"elapsed {clock(elapsed)}")
        parts.append(f"left {clock(left)}")
        if self.stored:
            parts.append(f"({len(self.stored)} from the trial store)")
        return "  ".join(parts)

    def _state(self) -> tuple[int, int]:
        return len(self.finished), sum(self.steps)

    def _draw(self, force: bool = False) -> None:
        if not self.enabled or self._closed:
            return
        now = time.perf_counter()
        if not force and now - self._last_draw < self.interval:
            return
        self._last_draw, self._drawn = now, self._state()
        text = self.line()
        if self.tty:
            self.stream.write("\r" + text + "\033[K")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()
