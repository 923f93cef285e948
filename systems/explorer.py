"""The model exploration program as a Drake LeafSystem (paper, Sec. III-A).

Port contract between the explorer, the affordance memories and "the world"
(the sampled world now; the simulated robot running schemas later). It is
event-driven by ids, not by time, so a world whose actions take a variable
amount of simulated time works unchanged:

* explorer output ``action_request`` (vector 2): ``[request_id, action]``.
  ``request_id`` counts the actions asked for so far (0, 1, 2, ...); ``action``
  indexes the explorer's ``action_names`` (behaviours, then NOOP last).
* world output ``action_outcome`` (abstract ``dexter_drake.sampled_world.Outcome``):
  ``request_id`` it answers (-1 before the first), ``action``, ``success`` (MMI
  reward came), ``features`` (f measured on sigma immediately before the action
  ran; empty for NOOP or a failed perception), ``defined`` (per behaviour: a
  stimulus is present now, else the "-" predicate) and ``context`` (per
  behaviour, the features it would measure now, NaN-padded to 7 columns).
  A world answers each request id once, whenever the action is done; a NOOP
  needs no interaction beyond time passing.
* memory output ``report`` (vector 8, see `affordance_memory.REPORT_*`): the
  last outcome id it processed, its sample count, whether that outcome updated
  it and the change in variance, the change the perceived context would
  cause, and the context's p-value under the model (for "surprise").
* explorer output ``normaliser`` (vector 1) may feed each memory's
  ``change_scale`` input, so a memory's own ``predicate`` output agrees with
  the explorer's normalised test.

The explorer polls every ``period`` seconds (offset after the memories'): when
the outcome of its pending request has arrived and every memory reports having
processed it, it runs `dexter_drake.exploration.explore_step` (reward, Q
update, predicates, next action) in an unrestricted update event and issues the
next request. The program state (Q table, detectors, normaliser) is abstract
state, so a Context is the whole truth and a trial reproduces bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from dexter_drake.exploration import (RNG_CHOICE, ExplorerConfig, ExplorerState, StepRecord,
                                      explore_step, first_action)
from dexter_drake.qlearning import rng_stream
from dexter_drake.sampled_world import Outcome
from dexter_drake.systems.affordance_memory import (REPORT_CHANGE, REPORT_CONTEXT_P,
                                                    REPORT_CONTEXT_P_DEFINED, REPORT_COUNT,
                                                    REPORT_OUTCOME_ID, REPORT_PREDICTED,
                                                    REPORT_PREDICTED_DEFINED, REPORT_SIZE,
                                                    REPORT_UPDATED)
from dexter_drake.systems.sampled_world import EXPLORER_OFFSET


class _ProgramState:
    """Abstract state of the explorer: the program, the last step's record and, for reward
    families that read models, the model snapshots seen at the last decision (immutable)."""

    __slots__ = ("program", "record", "models")

    def __init__(self, program: ExplorerState, record: StepRecord | None, models: tuple = ()):
        self.program = program
        self.record = record
        self.models = models

    def __deepcopy__(self, memo) -> "_ProgramState":
        # Never modified once in a Context (`_decide` builds a new one), so a clone shares it.
        return self


class ModelExplorer(LeafSystem):
    """Epsilon-greedy Q-learning over model predicates, with an intrinsic reward.

    Args:
        config: the program's parameters (actions, epsilon, rho, epsilon_m, ...).
        seed, trial: keys of the random streams (rng_stream(seed, trial, step, RNG_CHOICE)).
        period: poll period, s.
        agent_action: the actions come from the `agent_action` input instead
            of the program's epsilon-greedy choice (an outside agent, e.g. the
            Gymnasium environment, decides; the program still evaluates each
            action: reward, predicates, normaliser).

    Ports:
        action_outcome (input, abstract Outcome).
        model_report_<i> (inputs, 8 each): one per behaviour's memory.
        agent_action (input, 1; only with `agent_action`): the action to request
            next (an index of `action_names`; NaN or out of range: none).
        model_<i> (inputs, abstract GaussianAffordanceModel; only when the
            reward family reads models): each memory's `model` output.
        action_request (output, 2): [request_id, action].
        predicates (output, n): the program state, X=-2, "-"=-1, 0, 1.
        reward (output, 1): the intrinsic reward of the last evaluated action.
        normaliser (output, 1): the running maximum |Sigma-dot| (1 before any).
        step_record (output, abstract StepRecord or None): the last step.
    """

    def __init__(self, config: ExplorerConfig, seed: int, trial: int, period: float = 1.0,
                 agent_action: bool = False):
        super().__init__()
        self._config = config
        self._seed, self._trial = int(seed), int(trial)
        self._reward = config.make_reward()
        n = len(config.actions)
        self._outcome = self.DeclareAbstractInputPort("action_outcome", AbstractValue.Make(
            Outcome(-1, -1, False, (), ())))
        self._reports = [self.DeclareVectorInputPort(f"model_report_{i}", BasicVector(REPORT_SIZE))
                         for i in range(n)]
        self._models = []
        if getattr(self._reward, "needs_models", False):
            self._models = [self.DeclareAbstractInputPort(f"model_{i}", AbstractValue.Make(None))
                            for i in range(n)]
            self.DeclareInitializationUnrestrictedUpdateEvent(self._hold_models)
        initial = first_action(config, rng_stream(seed, trial, 0, RNG_CHOICE))
        self._state = self.DeclareAbstractState(AbstractValue.Make(_ProgramState(initial, None)))
        ticket = {self.abstract_state_ticket(self._state)}
        self._agent = (self.DeclareVectorInputPort("agent_action", BasicVector(1))
                       if agent_action else None)
        request_ticket = ticket | ({self._agent.ticket()} if self._agent else set())
        self.DeclareVectorOutputPort("action_request", 2, self._calc_action_request,
                                     prerequisites_of_calc=request_ticket)
        self.DeclareVectorOutputPort("predicates", n, self._calc_predicates,
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("reward", 1, self._calc_reward, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("normaliser", 1, self._calc_normaliser,
                                     prerequisites_of_calc=ticket)
        self.DeclareAbstractOutputPort("step_record", lambda: AbstractValue.Make(None),
                                       self._calc_step_record, prerequisites_of_calc=ticket)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=EXPLORER_OFFSET,
                                                    update=self._decide)

    @property
    def config(self) -> ExplorerConfig:
        return self._config

    def model_report_port(self, i: int):
        return self._reports[i]

    def model_port(self, i: int):
        """The `model_<i>` input, or None when the reward reads no models."""
        return self._models[i] if self._models else None

    def program(self, context) -> ExplorerState:
        """The program state held in `context` (read-only use)."""
        return context.get_abstract_state(self._state).get_value().program

    def record(self, context) -> StepRecord | None:
        return context.get_abstract_state(self._state).get_value().record

    def _hold_models(self, context, state):
        """At initialisation: the memories' initial models, the `before` of their first updates."""
        held = context.get_abstract_state(self._state).get_value()
        models = tuple(port.Eval(context) for port in self._models)
        state.get_mutable_abstract_state(self._state).set_value(
            _ProgramState(held.program, held.record, models))
        return EventStatus.Succeeded()

    def _decide(self, context, state):
        program = self.program(context)
        outcome: Outcome = self._outcome.Eval(context)
        if outcome.request_id != program.step:
            return EventStatus.DidNothing()  # the world has not answered yet
        reports = [port.Eval(context) for port in self._reports]
        if any(int(r[REPORT_OUTCOME_ID]) != program.step for r in reports):
            return EventStatus.DidNothing()  # a memory has not learned from it yet
        if self._agent is not None:  # evaluate the action the world ran (the agent's)
            program = dataclasses.replace(program, action=int(outcome.action))
        a = program.action
        success, raw, count = False, float("nan"), 0
        if a < len(reports):
            r = reports[a]
            success = bool(r[REPORT_UPDATED])
            raw = float(r[REPORT_CHANGE]) if success else float("nan")
            count = int(r[REPORT_COUNT])
        predicted = [float(r[REPORT_PREDICTED]) if r[REPORT_PREDICTED_DEFINED] else float("nan")
                     for r in reports]
        context_p = [float(r[REPORT_CONTEXT_P]) if r[REPORT_CONTEXT_P_DEFINED] else float("nan")
                     for r in reports]
        defined = list(outcome.defined) if len(outcome.defined) == len(reports) else [True] * len(reports)
        rng = rng_stream(self._seed, self._trial, program.step + 1, RNG_CHOICE)
        models, models_kw = (), {}
        if self._models:
            held = context.get_abstract_state(self._state).get_value().models
            models = tuple(port.Eval(context) for port in self._models)
            if success and held:
                after = models[a]
                models_kw = {"before": held[a], "after": after,
                             "features": after.scale(outcome.features)}
        new, record = explore_step(program, self._config, success=success, raw_change=raw,
                                   defined=defined, rng=rng, model_count=count, predicted=predicted,
                                   context_p=context_p, reward_fn=self._reward, **models_kw)
        state.get_mutable_abstract_state(self._state).set_value(_ProgramState(new, record, models))
        return EventStatus.Succeeded()

    def _calc_action_request(self, context, output):
        p = self.program(context)
        output.SetFromVector([p.step, p.action if self._agent is None else self._agent_choice(context)])

    def _agent_choice(self, context) -> int:
        """The agent's action (-1: none given, which no world runs)."""
        v = float(self._agent.Eval(context)[0]) if self._agent.HasValue(context) else float("nan")
        return int(v) if np.isfinite(v) and 0 <= v <= self._config.noop else -1

    def _calc_predicates(self, context, output):
        rec = self.record(context)
        if rec is None:
            output.SetFromVector(np.full(len(self._config.actions), -2.0))
        else:
            output.SetFromVector(np.asarray(rec.predicates, float))

    def _calc_reward(self, context, output):
        rec = self.record(context)
        output.SetAtIndex(0, 0.0 if rec is None else rec.reward)

    def _calc_normaliser(self, context, output):
        if self._config.quiescence_on == "raw" or self._config.normalisation == "none":
            output.SetAtIndex(0, 1.0)  # the memories' predicates test the raw change
            return
        z = self.program(context).normaliser
        output.SetAtIndex(0, z if z > 0.0 else 1.0)

    def _calc_step_record(self, context, output):
        output.set_value(self.record(context))

