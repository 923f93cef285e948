"""The model exploration program as a Drake LeafSystem (paper, Sec. III-A).

Port contract between the explorer, the affordance memories and "the world"
(the sampled world now; the simulated robot running schemas later). It is
event-driven by ids, not by time, so a world whose actions take a variable
amount of simulated time works unchanged:

* explorer output ``action_request`` (vector 2): ``[request_id, action]``.
  ``request_id`` counts the actions asked for so far (0, 1, 2, ...); ``action``
  indexes the explorer's ``action_names`` (behaviours, then NOOP last).
* world output ``action_outcome`` (abstract ``dexter_drake.sampled_world.ActionOutcome``):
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
* explorer output ``quiescence_<i>`` (vector `predicate.STATE_SIZE`) feeds
  memory i's ``quiescence`` input: the one quiescence detector of model i
  (normalised, filtered, held) lives in the program, and the memory's
  ``predicate`` output reads it.

The explorer polls every ``period`` seconds (offset after the memories'): when
the outcome of its pending request has arrived and every memory reports having
processed it, it runs `dexter_drake.exploration.explore_step` (reward, Q
update, predicates, next action) in a periodic discrete update event and
issues the next request. The program (Q table, detectors, normaliser, counts)
and its last step are numeric discrete state, laid out by
`dexter_drake.exploration.program_layout` and `record_layout` and exposed on
the state output ports ``program_state`` and ``step_state``; the random draws
come from rng_stream(seed, trial, step, ...), so no generator state exists. A
Context is the whole truth: a copy of it replays the rest of a trial bit for bit.

The one exception: a reward family that reads models (``needs_models``, e.g.
learning progress) also needs the models seen at the last decision (the
``before`` of the next update) and each action's history of prediction errors,
which grows with every update; no fixed vector holds them, so they are
abstract state, and for those families the decision is an unrestricted update
event (it writes the same discrete state and that record). The paper's r_aff
reads no models: its explorer has no abstract state.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from dexter_drake.exploration import (RNG_CHOICE, ExplorerConfig, ExplorerState, StepRecord,
                                      explore_step, first_action, needs_models, program_changes_into,
                                      program_from_vector, program_layout, program_to_vector,
                                      record_from_vector, record_layout, record_to_vector)
from dexter_drake.predicate import STATE_SIZE
from dexter_drake.qlearning import ReusedStream, rng_stream
from dexter_drake.sampled_world import ActionOutcome
from dexter_drake.systems.affordance_memory import (REPORT_CHANGE, REPORT_CONTEXT_P,
                                                    REPORT_CONTEXT_P_DEFINED, REPORT_COUNT,
                                                    REPORT_OUTCOME_ID, REPORT_PREDICTED,
                                                    REPORT_PREDICTED_DEFINED, REPORT_SIZE,
                                                    REPORT_UPDATED)
from dexter_drake.systems.sampled_world import EXPLORER_OFFSET


class ModelExplorer(LeafSystem):
    """Epsilon-greedy Q-learning over model predicates, with an intrinsic reward.

    Args:
        config: the program's parameters (actions, epsilon, rho, epsilon_m, ...).
        seed, trial: keys of the random streams (rng_stream(seed, trial, step, RNG_CHOICE)): the
            defaults of the numeric parameter [seed, trial] (`set_trial`: one Diagram, many trials).
        period: poll period, s.
        agent_action: the actions come from the `agent_action` input instead
            of the program's epsilon-greedy choice (an outside agent, e.g. the
            Gymnasium environment, decides; the program still evaluates each
            action: reward, predicates, normaliser).
        offset: the poll's offset in the period, s (default `EXPLORER_OFFSET`,
            after the memories').

    Ports:
        action_outcome (input, abstract ActionOutcome).
        model_report_<i> (inputs, 8 each): one per behaviour's memory.
        agent_action (input, 1; only with `agent_action`): the action to request
            next (an index of `action_names`; NaN or out of range: none).
        model_<i> (inputs, abstract GaussianAffordanceModel; only when the
            reward family or the quiescence test reads models,
            `exploration.needs_models`): each memory's `model` output.
        action_request (output, 2): [request_id, action]; a state output port of its own
            discrete group, written with the program (an agent's: computed from its input).
        predicates (output, n): the program state, X=-2, "-"=-1, 0, 1.
        reward (output, 1): the intrinsic reward of the last evaluated action.
        normaliser (output, 1): the running maximum |Sigma-dot| (1 before any).
        quiescence_<i> (outputs, `predicate.STATE_SIZE` each): model i's
            quiescence-detector state (for memory i's `predicate`).
        step_record (output, abstract StepRecord or None): the last step.
        program_state, step_state (state outputs): the discrete state groups,
            `exploration.program_layout(config)` and `record_layout(n)`.
    """

    def __init__(self, config: ExplorerConfig, seed: int, trial: int, period: float = 1.0,
                 agent_action: bool = False, offset: float = EXPLORER_OFFSET):
        super().__init__()
        self._config = config
        self._keys = self.DeclareNumericParameter(BasicVector([float(seed), float(trial)]))
        self._reward = config.make_reward()
        n = len(config.actions)
        self._outcome = self.DeclareAbstractInputPort("action_outcome", AbstractValue.Make(
            ActionOutcome(-1, -1, False, (), ())))
        self._reports = [self.DeclareVectorInputPort(f"model_report_{i}", BasicVector(REPORT_SIZE))
                         for i in range(n)]
        self._models = []
        self._held = None
        if needs_models(config, self._reward):
            self._models = [self.DeclareAbstractInputPort(f"model_{i}", AbstractValue.Make(None))
                            for i in range(n)]
            self._held = self.DeclareAbstractState(AbstractValue.Make(_ModelRecord((), ((),) * n)))
            self.DeclareInitializationUnrestrictedUpdateEvent(self._hold_models)
        initial = first_action(config, rng_stream(seed, trial, 0, RNG_CHOICE))
        self._choice = ReusedStream()  # each decision's rng_stream(seed, trial, step, RNG_CHOICE)
        self.program_layout, self.record_layout = program_layout(config), record_layout(n)
        self._at_step = self.program_layout.offset("step")
        # The last program unpacked or written, keyed by its vector's bytes (a Context stays
        # the whole truth: this only spares unpacking the same numbers again).
        self._known_program: tuple[bytes, ExplorerState] | None = None
        self._program = self.DeclareDiscreteState(program_to_vector(initial, config))
        self._record = self.DeclareDiscreteState(record_to_vector(None, n))
        program, record = {self.discrete_state_ticket(self._program)}, \
            {self.discrete_state_ticket(self._record)}
        self._agent = (self.DeclareVectorInputPort("agent_action", BasicVector(1))
                       if agent_action else None)
        if self._agent is None:  # [step, action] of the program, kept as its own group (read each step)
            self._request = self.DeclareDiscreteState(np.array([initial.step, initial.action], float))
            self.DeclareStateOutputPort("action_request", self._request)
        else:
            self._request = None
            self.DeclareVectorOutputPort("action_request", 2, self._calc_action_request,
                                         prerequisites_of_calc=program | {self._agent.ticket()})
        self.DeclareVectorOutputPort("predicates", n, self._calc_predicates,
                                     prerequisites_of_calc=record)
        self.DeclareVectorOutputPort("reward", 1, self._calc_reward, prerequisites_of_calc=record)
        self.DeclareVectorOutputPort("normaliser", 1, self._calc_normaliser,
                                     prerequisites_of_calc=program)
        for i in range(n):
            self.DeclareVectorOutputPort(f"quiescence_{i}", STATE_SIZE,
                                         lambda context, output, i=i: self._calc_quiescence(
                                             context, output, i), prerequisites_of_calc=program)
        self._step_record = self.DeclareAbstractOutputPort(
            "step_record", lambda: AbstractValue.Make(None), self._calc_step_record,
            prerequisites_of_calc=record)
        self.DeclareStateOutputPort("program_state", self._program)
        self.DeclareStateOutputPort("step_state", self._record)
        if self._models:
            self.DeclarePeriodicUnrestrictedUpdateEvent(period_sec=period, offset_sec=offset,
                                                        update=self._decide_with_models)
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(period_sec=period, offset_sec=offset,
                                                    update=self._decide)

    @property
    def config(self) -> ExplorerConfig:
        return self._config

    def set_trial(self, context, seed: int, trial: int) -> None:
        """Makes `context` (this system's) the start of trial `trial` of seed `seed`: its
        parameters, the initial program with its first action, and no step yet."""
        context.get_mutable_numeric_parameter(self._keys).SetFromVector([float(seed), float(trial)])
        initial = first_action(self._config, rng_stream(int(seed), int(trial), 0, RNG_CHOICE))
        context.SetDiscreteState(self._program, program_to_vector(initial, self._config))
        context.SetDiscreteState(self._record, record_to_vector(None, len(self._config.actions)))
        if self._request is not None:
            context.SetDiscreteState(self._request, np.array([initial.step, initial.action], float))

    def model_report_port(self, i: int):
        return self._reports[i]

    def model_port(self, i: int):
        """The `model_<i>` input, or None when the reward reads no models."""
        return self._models[i] if self._models else None

    def program(self, context) -> ExplorerState:
        """The program state held in `context` (a copy, unpacked from the discrete state)."""
        errors = None if self._held is None else context.get_abstract_state(self._held).get_value().errors
        return program_from_vector(self._vector(context, self._program), self._config, errors)

    def _program_now(self, context, v: np.ndarray) -> ExplorerState:
        """`program(context)`, not to be changed, `v` its program vector: the last one unpacked
        or written is reused while the vector (and, with models, the error histories) are the same."""
        key = v.tobytes()
        known = self._known_program
        if known is not None and known[0] == key and (
                self._held is None
                or context.get_abstract_state(self._held).get_value().errors is known[1].errors):
            return known[1]
        errors = None if self._held is None else context.get_abstract_state(self._held).get_value().errors
        program = program_from_vector(v, self._config, errors)
        self._known_program = (key, program)
        return program

    def record(self, context) -> StepRecord | None:
        """The last step held in `context` (None before the first): the `step_record` output,
        which Drake's cache keeps until the step state changes (so its arrays are read-only)."""
        return self._step_record.Eval(context)

    def record_vector(self, context) -> np.ndarray:
        """The last step as held in `context`: the `step_state` group (`record_layout(n)`; read
        it at once, it is the Context's own memory). Cheaper to poll than `record`."""
        return context.get_discrete_state(self._record).get_value()

    @staticmethod
    def _vector(context, group) -> np.ndarray:
        return context.get_discrete_state(group).get_value()

    def _hold_models(self, context, state):
        """At initialisation: the memories' initial models, the `before` of their first updates."""
        held = context.get_abstract_state(self._held).get_value()
        models = tuple(port.Eval(context) for port in self._models)
        state.get_mutable_abstract_state(self._held).set_value(_ModelRecord(models, held.errors))
        return EventStatus.Succeeded()

    def _decide(self, context, discrete_state):
        return self._step(context, discrete_state, None)

    def _decide_with_models(self, context, state):
        return self._step(context, state.get_mutable_discrete_state(), state)

    def _step(self, context, discrete_state, state):
        """One decision: writes the discrete state (and, with models, the model record in `state`)."""
        v = self._vector(context, self._program)
        step = int(v[self._at_step])
        outcome: ActionOutcome = self._outcome.Eval(context)
        if outcome.request_id != step:
            return _DID_NOTHING  # the world has not answered yet
        reports = [port.Eval(context) for port in self._reports]
        if any(int(r[REPORT_OUTCOME_ID]) != step for r in reports):
            return _DID_NOTHING  # a memory has not learned from it yet
        program = self._program_now(context, v)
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
        seed, trial = context.get_numeric_parameter(self._keys).get_value().tolist()
        rng = self._choice.at(int(seed), int(trial), program.step + 1, RNG_CHOICE)
        models, models_kw = (), {}
        if self._models:
            held = context.get_abstract_state(self._held).get_value().models
            models = tuple(port.Eval(context) for port in self._models)
            if success and held:
                after = models[a]
                models_kw = {"before": held[a], "after": after,
                             "features": after.scale(outcome.features)}
        new, record = explore_step(program, self._config, success=success, raw_change=raw,
                                   defined=defined, rng=rng, model_count=count, predicted=predicted,
                                   context_p=context_p, reward_fn=self._reward, **models_kw)
        out = discrete_state.get_mutable_value(self._program)  # holds `program`
        program_changes_into(out, program, new, self._config)  # (but an agent's action: rewritten)
        self._known_program = (out.tobytes(), new)
        discrete_state.set_value(self._record, record_to_vector(record, len(reports)))
        if self._request is not None:
            discrete_state.set_value(self._request, np.array([new.step, new.action], float))
        if state is not None:
            state.get_mutable_abstract_state(self._held).set_value(_ModelRecord(models, new.errors))
        return _SUCCEEDED

    def _calc_action_request(self, context, output):  # (an agent's: the program's own is state)
        v = self._vector(context, self._program)
        output.SetFromVector([float(v[self._at_step]), self._agent_choice(context)])

    def _agent_choice(self, context) -> int:
        """The agent's action (-1: none given, which no world runs)."""
        v = float(self._agent.Eval(context)[0]) if self._agent.HasValue(context) else float("nan")
        return int(v) if np.isfinite(v) and 0 <= v <= self._config.noop else -1

    def _calc_predicates(self, context, output):
        v = self._vector(context, self._record)
        if self.record_layout.scalar(v, "has_record") < 0.5:
            output.SetFromVector(np.full(len(self._config.actions), -2.0))
        else:
            output.SetFromVector(self.record_layout.get(v, "predicates"))

    def _calc_reward(self, context, output):
        v = self._vector(context, self._record)
        has = self.record_layout.scalar(v, "has_record") > 0.5
        output.SetAtIndex(0, self.record_layout.scalar(v, "reward") if has else 0.0)

    def _calc_normaliser(self, context, output):
        if self._config.quiescence_on == "raw" or self._config.normalisation == "none":
            output.SetAtIndex(0, 1.0)  # the program tests the raw change
            return
        z = self.program_layout.scalar(self._vector(context, self._program), "normaliser")
        output.SetAtIndex(0, z if z > 0.0 else 1.0)

    def _calc_quiescence(self, context, output, i: int):
        output.SetFromVector(self.program_layout.get(self._vector(context, self._program),
                                                     "detectors")[i])

    def _calc_step_record(self, context, output):
        rec = record_from_vector(self._vector(context, self._record), len(self._config.actions))
        if rec is not None:
            rec.change.flags.writeable = False
        output.set_value(rec)


#: Event statuses (values: one object serves every event).
_SUCCEEDED, _DID_NOTHING = EventStatus.Succeeded(), EventStatus.DidNothing()


class _ModelRecord:
    """Abstract state of an explorer whose reward reads models (variable length, immutable).

    Attributes:
        models: the memories' models seen at the last decision (the `before` of the next update).
        errors: per action, the prediction errors of its updates so far (`ExplorerState.errors`).
    """

    __slots__ = ("models", "errors")

    def __init__(self, models: tuple, errors: tuple):
        self.models, self.errors = models, errors

    def __deepcopy__(self, memo) -> "_ModelRecord":
        return self  # never modified once in a Context: a clone shares it
