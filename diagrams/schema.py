"""Wiring schemas into diagrams, and running them on a live Simulator.

`SchemaExecutor` runs one execution of a top-level `SchemaPolicy` at a time on
a live Context without restarting the Simulator: it sets the diagram's `run`
input to a new execution number, advances until the schema's outcome is set,
and reads the outcome, the MMI reward and the duration. Learning is the same
loop with a learning SchemaPolicy: the Q updates happen in its events, and the
learner stays in the Context between executions.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

from dexter_drake.schema import Outcome
from dexter_drake.schema_learning import RunState, Transition
from dexter_drake.systems.schema_policy import SchemaPolicy


@dataclasses.dataclass
class ExecutionResult:
    """What one schema execution did.

    Attributes:
        schema: e.g. "REACHTOUCH(red)".
        outcome: success, failure or undefined.
        mmi_reward: MMI reward collected.
        duration_s: simulated time from start to end, s.
        wall_s: wall-clock time of the execution, s.
        episode: the execution number.
        arm: the arm bound by REACHTOUCH ("" otherwise).
        features: the paper's f measured on sigma just before the start.
        transitions: the decision steps taken.
    """

    schema: str
    outcome: Outcome
    mmi_reward: float
    duration_s: float
    wall_s: float
    episode: int
    arm: str = ""
    features: list[float] = dataclasses.field(default_factory=list)
    transitions: list[Transition] = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        """The one-line JSON of `dexter-drake run-schema --json`."""
        return {"schema": self.schema, "outcome": self.outcome.value, "mmi_reward": self.mmi_reward,
                "duration_s": round(self.duration_s, 6), "arm": self.arm,
                "features": [float(x) for x in self.features]}


class SchemaExecutor:
    """Runs executions of a schema on a live Simulator.

    Args:
        simulator: a Simulator of the diagram that holds `policy`.
        policy: the top-level SchemaPolicy.
        run_port: the diagram's input port wired to `policy`'s `run` input.
        poll: simulated time between checks of the outcome, s.
        slack: extra simulated time allowed beyond the schema's time limit, s.
    """

    def __init__(self, simulator, policy: SchemaPolicy, run_port, *, poll: float = 0.2,
                 slack: float = 1.0):
        self._simulator = simulator
        self._policy = policy
        self._run_port = run_port
        self._poll = poll
        self._slack = slack

    @property
    def policy(self) -> SchemaPolicy:
        return self._policy

    def policy_context(self):
        return self._policy.GetMyContextFromRoot(self._simulator.get_context())

    def run_state(self) -> RunState:
        return self._policy.run_state(self.policy_context())

    def start(self, episode: int | None = None) -> int:
        """Starts execution `episode` (default: the next number) at the current time."""
        if episode is None:
            episode = self.run_state().episode + 1
        self._run_port.FixValue(self._simulator.get_mutable_context(), [float(episode)])
        return int(episode)

    def stop(self) -> None:
        """Stops the schema (its predicate becomes X at the next decision tick)."""
        self._run_port.FixValue(self._simulator.get_mutable_context(), [0.0])

    def advance(self, dt: float | None = None) -> RunState:
        """Advances the simulation by `dt` (default: one poll) and returns the run state."""
        context = self._simulator.get_context()
        self._simulator.AdvanceTo(context.get_time() + (self._poll if dt is None else dt))
        return self.run_state()

    def run(self, name: str, episode: int | None = None, *, arm: Callable[[], str] | None = None,
            features: list[float] | None = None) -> ExecutionResult:
        """Runs one execution to its end and returns what happened."""
        wall = time.perf_counter()
        episode = self.start(episode)
        t0 = self._simulator.get_context().get_time()
        limit = self._policy.params.limit(self._policy.spec) + self._slack
        while True:
            run = self.advance()
            if run.episode == episode and not run.running and run.outcome is not None:
                break
            if self._simulator.get_context().get_time() - t0 > limit:
                break
        run = self.run_state()
        outcome = run.outcome if run.outcome is not None else Outcome.FAILURE
        end = run.ended_at if run.outcome is not None else self._simulator.get_context().get_time()
        return ExecutionResult(schema=name, outcome=outcome, mmi_reward=run.mmi_reward,
                               duration_s=end - run.started_at, wall_s=time.perf_counter() - wall,
                               episode=episode, arm=arm() if arm else "", features=features or [],
                               transitions=list(run.history))
