"""A trial's per-step record as preallocated columns, filled as the trial runs.

Keeping every `exploration.StepRecord` object costs about 1.4 kB per action (an
object, a tuple and a small array each); the summary and `trials.npz` need only
five numbers per step and model. These columns hold exactly those, allocated
once for the whole trial: 17 + 16 n bytes per action for n models (65 B for the
paper's three behaviours), and nothing else grows with the number of actions.
"""

from __future__ import annotations

import numpy as np


class StepColumns:
    """Per-step arrays of one trial of `actions` actions and `n` models.

    Attributes:
        action, success, reward: (actions,) per step.
        change, predicates: (actions, n) per step and model.
        count: steps recorded so far.
        last_step: the `step` of the latest record (-1: none).
    """

    def __init__(self, actions: int, n: int):
        self.action = np.zeros(actions, np.int64)
        self.success = np.zeros(actions, bool)
        self.reward = np.zeros(actions)
        self.change = np.zeros((actions, n))
        self.predicates = np.zeros((actions, n), np.int64)
        self.count = 0
        self.last_step = -1

    def __len__(self) -> int:
        return self.count

    def append(self, record) -> None:
        """Stores a `StepRecord` (step, action, success, reward, change, predicates)."""
        k = self.count
        if k >= self.action.shape[0]:
            raise IndexError(f"StepColumns: more than {self.action.shape[0]} steps")
        self.action[k] = record.action
        self.success[k] = record.success
        self.reward[k] = record.reward
        self.change[k] = record.change
        self.predicates[k] = record.predicates
        self.count = k + 1
        self.last_step = record.step

    def arrays(self) -> dict[str, np.ndarray]:
        """The filled part of each column (views, no copy)."""
        k = self.count
        return {"action": self.action[:k], "success": self.success[:k], "reward": self.reward[:k],
                "change": self.change[:k], "predicates": self.predicates[:k]}
