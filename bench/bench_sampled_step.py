"""The sampled world's cost per action (issue 15: at most 200 µs in the plain loop, 500 µs in
the Diagram, three objects), against a baseline tree measured in the same run.

Rows: CPU time per action of the plain loop (`dexter_drake.exploration_loop.run_trial_plain`,
also importable from `bench.plain_loop`) and of the Diagram
(`diagrams.sampled_exploration.run_trial`) on `three-objects`, seed 1, 100 actions a trial.
With `BENCH_BASELINE_TREE` set to a checkout of an earlier commit (e.g. `git worktree add
/tmp/base 3d93ec7`), the same measurement runs there too, in a subprocess, alternating with
this tree's in rounds so that both see the same load, and each row gets the baseline and
the ratio. Process CPU time, not wall time: the shared machine's load inflates wall time by
the number of processes per core; it also inflates CPU time (cache and frequency sharing),
so compare rows of one run and quote the ratios.

    BENCH_BASELINE_TREE=/tmp/base python -m bench.run --only sampled_step [--quick]

A baseline tree without git metadata (`git archive <commit> | tar -x -C /tmp/base`) is named
by `BENCH_BASELINE_COMMIT`; the rows "this tree" and "baseline tree" record both commits.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

SCENARIO = "three-objects"
ACTIONS = 100

_MEASURE = r"""
import json, os, sys, time
# An editable install maps dexter_drake.systems / .diagrams / .models to the installed
# tree's folders: point them at the tree measured (the working directory).
tree = os.getcwd()
for module in list(sys.modules.values()):
    mapping = getattr(module, "MAPPING", None)
    if getattr(module, "__name__", "").startswith("__editable__") and isinstance(mapping, dict):
        root = os.path.dirname(mapping["dexter_drake"])
        for table in (mapping, getattr(module, "NAMESPACES", {})):
            for key, value in table.items():
                table[key] = ([v.replace(root, tree, 1) for v in value] if isinstance(value, list)
                              else value.replace(root, tree, 1))
import dexter_drake.systems, dexter_drake.diagrams
assert dexter_drake.systems.__file__.startswith(tree), dexter_drake.systems.__file__
from bench.plain_loop import run_trial_plain
from dexter_drake.app.run_config import explorer_config
from dexter_drake.diagrams.sampled_exploration import run_trial
from dexter_drake.sampled_world import paper_calibration
from dexter_drake.scenario import resolve_scenario

scenario, actions, trials = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
sc = resolve_scenario(scenario)
config, model_config = explorer_config(sc)
cal = paper_calibration()
run_trial(sc, cal, config, model_config, 0, 0, 10)  # warm-up: imports, caches
run_trial_plain(sc, cal, config, model_config, 0, 0, 10)
out = {}
for name, fn in (("plain", run_trial_plain), ("diagram", run_trial)):
    start = time.process_time()
    for t in range(trials):
        fn(sc, cal, config, model_config, 1, t, actions)
    out[name] = (time.process_time() - start) / (trials * actions)
print(json.dumps(out))
"""


def _measure(tree: str, trials: int) -> dict[str, float]:
    """Per-action CPU seconds of the plain loop and the Diagram, measured in `tree`."""
    env = dict(os.environ, PYTHONPATH=tree)
    done = subprocess.run([sys.executable, "-c", _MEASURE, SCENARIO, str(ACTIONS), str(trials)],
                          cwd=tree, env=env, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _empty_diagram_per_action(trials: int) -> float:
    """CPU seconds per action of a Diagram shaped like the sampled exploration's (a world
    answering in an abstract output port computed from the request, three memories polling at
    offset 0 and an explorer at 0.5, with discrete state of the same sizes, the reports and the
    request as state output ports, and a monitor) whose events do nothing but read their inputs
    and write one entry: Drake's own cost of the event structure."""
    from pydrake.common.value import AbstractValue
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import BasicVector, DiagramBuilder, EventStatus, LeafSystem

    done = EventStatus.Succeeded()

    class World(LeafSystem):
        def __init__(self):
            super().__init__()
            self.request = self.DeclareVectorInputPort("request", BasicVector(2))
            self.DeclareAbstractOutputPort("outcome", lambda: AbstractValue.Make(0), self.answer,
                                           prerequisites_of_calc={self.request.ticket()})

        def answer(self, context, output):
            output.set_value(int(self.request.Eval(context)[0]) + 1)

    class Memory(LeafSystem):
        def __init__(self):
            super().__init__()
            self.outcome = self.DeclareAbstractInputPort("outcome", AbstractValue.Make(0))
            self.x = self.DeclareDiscreteState(70)
            self.report = self.DeclareDiscreteState(8)
            self.DeclareStateOutputPort("report", self.report)
            self.DeclarePeriodicDiscreteUpdateEvent(1.0, 0.0, self.update)

        def update(self, context, discrete_state):
            discrete_state.get_mutable_value(self.x)[0] = self.outcome.Eval(context)
            discrete_state.get_mutable_value(self.report)[0] = discrete_state.get_mutable_value(self.x)[0]
            return done

    class Explorer(LeafSystem):
        def __init__(self):
            super().__init__()
            self.outcome = self.DeclareAbstractInputPort("outcome", AbstractValue.Make(0))
            self.reports = [self.DeclareVectorInputPort(f"report_{i}", BasicVector(8)) for i in range(3)]
            self.x = self.DeclareDiscreteState(338)
            self.record = self.DeclareDiscreteState(12)
            self.request = self.DeclareDiscreteState(2)
            self.DeclareStateOutputPort("request", self.request)
            self.DeclarePeriodicDiscreteUpdateEvent(1.0, 0.5, self.update)

        def update(self, context, discrete_state):
            for port in self.reports:
                port.Eval(context)
            discrete_state.get_mutable_value(self.x)[0] = self.outcome.Eval(context)
            discrete_state.get_mutable_value(self.record)[0] = 1.0
            discrete_state.get_mutable_value(self.request)[0] = self.outcome.Eval(context)
            return done

    builder = DiagramBuilder()
    world, explorer = builder.AddSystem(World()), builder.AddSystem(Explorer())
    for i in range(3):
        memory = builder.AddSystem(Memory())
        builder.Connect(world.get_output_port(), memory.get_input_port())
        builder.Connect(memory.get_output_port(), explorer.reports[i])
    builder.Connect(world.get_output_port(), explorer.outcome)
    builder.Connect(explorer.get_output_port(), world.request)
    diagram = builder.Build()
    explorer_context = [None]

    def monitor(context):
        explorer_context[0].get_discrete_state(1).get_value()  # the run's poll of the step state

    start = time.process_time()
    for _ in range(trials):
        simulator = Simulator(diagram)
        explorer_context[0] = explorer.GetMyContextFromRoot(simulator.get_context())
        simulator.set_monitor(monitor)
        simulator.Initialize()
        simulator.AdvanceTo(ACTIONS - 0.375)
    return (time.process_time() - start) / (trials * ACTIONS)


def _plain_parts(trials: int) -> dict[str, float]:
    """Where the plain loop's time goes, this tree only: the shares (%) of a run's time spent
    inside the world's outcomes, the models' updates, the surprise checks (`context_surprise`)
    and the rest of `explore_step`, timed by wrapping each call (perf_counter: a wrapper adds
    about 1 µs a call, a few % of the run), and the remainder (the loop itself, the step
    records, a trial's set-up, the first use of each cached block of seed words)."""
    import dexter_drake.exploration_loop as loop
    from dexter_drake.affordance import GaussianAffordanceModel
    from dexter_drake.app.run_config import explorer_config
    from dexter_drake.sampled_world import SampledWorld, paper_calibration
    from dexter_drake.scenario import resolve_scenario

    scenario = resolve_scenario(SCENARIO)
    config, model_config = explorer_config(scenario)
    calibration = paper_calibration()
    spent = {"world outcomes": 0.0, "model updates": 0.0, "surprise checks": 0.0, "explore_step": 0.0}
    wrapped = [(SampledWorld, "outcome", "world outcomes"), (GaussianAffordanceModel, "update", "model updates"),
               (GaussianAffordanceModel, "context_surprise", "surprise checks"), (loop, "explore_step", "explore_step")]
    originals = [getattr(owner, name) for owner, name, _ in wrapped]

    def timed(fn, part):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[part] += time.perf_counter() - start
        return call

    loop.run_trial_plain(scenario, calibration, config, model_config, 0, 0, 10)  # warm-up
    for (owner, name, part), fn in zip(wrapped, originals):
        setattr(owner, name, timed(fn, part))
    try:
        start = time.perf_counter()
        for t in range(trials):
            loop.run_trial_plain(scenario, calibration, config, model_config, 2, t, ACTIONS)
        total = time.perf_counter() - start
    finally:
        for (owner, name, _), fn in zip(wrapped, originals):
            setattr(owner, name, fn)
    spent["explore_step"] -= spent["surprise checks"]  # (its surprise checks are read inside it)
    spent["the rest"] = total - sum(spent.values())
    return {k: 100.0 * v / total for k, v in spent.items()}


def _commit(tree: str) -> str:
    """The tree's git commit (short), or "unknown" outside a git checkout."""
    done = subprocess.run(["git", "-C", tree, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return done.stdout.strip() if done.returncode == 0 else "unknown"


def run(quick: bool) -> list[dict]:
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    base_tree = os.environ.get("BENCH_BASELINE_TREE")
    rounds, trials = (1, 2) if quick else (3, 8)
    now, base = {"plain": 0.0, "diagram": 0.0}, {"plain": 0.0, "diagram": 0.0}
    start = time.perf_counter()
    for _ in range(rounds):
        for k, v in _measure(here, trials).items():
            now[k] += v / rounds
        if base_tree:
            for k, v in _measure(base_tree, trials).items():
                base[k] += v / rounds
    rows = []
    targets = {"plain": "<= 200 (issue 15)", "diagram": "<= 500 (issue 15)"}
    labels = {"plain": "plain loop", "diagram": "Diagram"}
    for k in ("plain", "diagram"):
        row = {"name": f"{SCENARIO}: {labels[k]}, CPU per action", "value": now[k] * 1e6, "unit": "us",
               "target": targets[k]}
        if base_tree:
            row.update(baseline=base[k] * 1e6, ratio=now[k] / base[k])
        rows.append(row)
    rows.append({"name": "a Diagram of the same shape whose events do nothing, CPU per action",
                 "value": _empty_diagram_per_action(trials) * 1e6, "unit": "us"})
    for part, share in _plain_parts(trials).items():
        rows.append({"name": f"plain loop, this tree, seed 2: share of its time in {part}", "value": share,
                     "unit": "%"})
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    rows.append({"name": "load average (1 min) at the end", "value": load, "unit": "",
                 "baseline": None, "ratio": None, "target": None})
    rows.append({"name": "wall time of the measurement", "value": time.perf_counter() - start, "unit": "s"})
    rows.append({"name": "this tree", "value": _commit(here), "unit": "commit"})
    if base_tree:
        rows.append({"name": "baseline tree", "value": os.environ.get("BENCH_BASELINE_COMMIT") or _commit(base_tree),
                     "unit": "commit"})
    return rows
