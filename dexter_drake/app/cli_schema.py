"""`dexter-drake learn-schema` and `dexter-drake run-schema`: schemas on the simulated robot.

    dexter-drake learn-schema searchtrack|reachtouch --colour C [--episodes N] [--seed S]
                 --out FILE [--mode robot|recorded] [--scenario FILE] [--transitions FILE]
                 [--curve FILE.png]
    dexter-drake run-schema "REACHTOUCH(red)" [--scenario FILE] [--seed S] [--json]
                 [--record FILE.html] [--policy FILE | --fig2] [--placement X,Y,Z]

`learn-schema` learns a schema from scratch with Q-learning and the MMI reward
and writes the policy JSON (states, actions, Q values, seed, versions) and the
learning curve. Mode `robot` (the default) runs every episode on the simulated
station with the real controllers and predicates; mode `recorded` is the
faster, explicitly named alternative: Q-learning on the predicate transitions
recorded on the robot (those stored in a policy file's `recorded_transitions`,
by default the shipped policy's).

`run-schema` runs one schema execution until it ends and prints the outcome;
`--json` prints one line {"schema", "outcome", "mmi_reward", "duration_s",
"arm", "features"}.

This module also registers `dexter-drake graph schema searchtrack|reachtouch`
(the learned transition graph, like Fig. 2) with `cli_station`'s graph targets.
pydrake is imported inside functions.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from dexter_drake.errors import ConfigError

SCHEMA_NAMES = ("searchtrack", "reachtouch")

LEARN_DESCRIPTION = """\
Learns a schema from scratch with Q-learning and the MMI reward; writes the
policy JSON (states, actions, Q values, seed, versions) and the learning curve.

modes:
  robot     every episode on the simulated station with the real controllers
            and predicates (the default; minutes)
  recorded  Q-learning on the predicate transitions recorded on the robot
            (a policy file's recorded_transitions, by default the shipped
            policy's; seconds)

example:
  dexter-drake learn-schema reachtouch --colour red --mode recorded --out rt.json"""


class _DotDiagram:
    """Presents a pydot graph where `dexter-drake graph` expects a Diagram."""

    def __init__(self, graph):
        self._graph = graph

    def GetGraphvizString(self, max_depth: int = -1) -> str:  # noqa: N802 (Drake's name)
        del max_depth
        return self._graph.to_string()


def _register_graph_targets() -> None:
    try:
        from dexter_drake.app.cli_station import register_graph_target
    except ImportError:  # pragma: no cover - the station CLI is part of the package
        return
    from dexter_drake.schema_graph import schema_graph_dot

    for name in SCHEMA_NAMES:
        register_graph_target(f"schema {name}", lambda scenario, n=name: _DotDiagram(schema_graph_dot(n)))


def register(subparsers) -> None:
    from dexter_drake.colours import COLOURS

    learn = subparsers.add_parser(
        "learn-schema", help="learn SEARCHTRACK or REACHTOUCH with the MMI",
        formatter_class=argparse.RawDescriptionHelpFormatter, description=LEARN_DESCRIPTION)
    learn.add_argument("schema", choices=SCHEMA_NAMES, help="the schema to learn (Fig. 2)")
    learn.add_argument("--colour", required=True, choices=sorted(COLOURS), help="the schema's colour class")
    learn.add_argument("--episodes", type=int, default=None,
                       help="learning episodes (default: 150 recorded, 60 robot)")
    learn.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    learn.add_argument("--out", required=True, help="policy JSON to write")
    learn.add_argument("--mode", choices=("robot", "recorded"), default="robot",
                       help="robot: the simulated station (default); recorded: Q-learning on "
                            "predicate transitions recorded on the robot")
    learn.add_argument("--scenario", default=None, help="a shipped scenario name or a YAML file")
    learn.add_argument("--transitions", default=None, metavar="FILE",
                       help="recorded mode: policy JSON whose recorded_transitions to learn on "
                            "(default: the shipped policy's)")
    learn.add_argument("--curve", default=None, metavar="FILE.png",
                       help="learning-curve plot (default: next to --out)")
    learn.set_defaults(func=_cmd_learn)

    run = subparsers.add_parser("run-schema", help="run one schema on the simulated robot until it ends",
                                description="Runs one schema execution on the simulated station until "
                                            "it ends and prints its outcome, MMI reward and duration.")
    run.add_argument("behaviour", help='e.g. "REACHTOUCH(red)" or "SEARCHTRACK(green)"')
    run.add_argument("--scenario", default=None, help="a shipped scenario name or a YAML file")
    run.add_argument("--seed", type=int, default=0, help="seed of the start pose (default 0)")
    run.add_argument("--json", action="store_true", help="print one JSON line")
    run.add_argument("--record", default=None, metavar="FILE.html", help="write a Meshcat replay")
    run.add_argument("--policy", default=None, metavar="FILE",
                     help="policy JSON (default: the shipped learned policy)")
    run.add_argument("--fig2", action="store_true",
                     help="run Fig. 2's policy written as a Q table instead of a learned one")
    run.add_argument("--placement", default=None, metavar="X,Y,Z",
                     help="REACHTOUCH: put the target ball here first (m, world)")
    run.set_defaults(func=_cmd_run)
    _register_graph_targets()


def _cmd_learn(args: argparse.Namespace) -> int:
    from dexter_drake.app.result_folder import check_output_folder
    from dexter_drake.policy_io import SchemaPolicy, load_policy, save_policy, shipped_policy_path, versions
    from dexter_drake.schema import get_schema
    from dexter_drake.schema_learning import (LearningParams, TransitionModel, greedy_transition_counts,
                                              learn_on_model, plot_learning_curve)

    spec = get_schema(args.schema)
    episodes = args.episodes if args.episodes is not None else (150 if args.mode == "recorded" else 60)
    if episodes <= 0:
        raise ConfigError("<command line>", "--episodes", f"must be > 0, got {episodes}")
    out = Path(args.out)
    if out.suffix != ".json":
        raise ConfigError("<command line>", "--out", "must be a .json file")
    check_output_folder(out.parent)
    params = LearningParams()
    recorded_rows: list[dict] = []
    if args.mode == "recorded":
        source = Path(args.transitions) if args.transitions else shipped_policy_path(spec.name)
        source_policy = load_policy(source, expect_schema=spec.name)
        if not source_policy.recorded:
            raise ConfigError(str(source), "recorded_transitions", "is empty: record robot runs first "
                                                                   "(learn-schema --mode robot)")
        try:
            model = TransitionModel.from_json(spec, source_policy.recorded)
        except (KeyError, ValueError) as e:
            raise ConfigError(str(source), "recorded_transitions", str(e)) from None
        result = learn_on_model(spec, model, episodes, args.seed, params)
        learner, curve, transitions = result.learner, result.curve, result.transitions
        recorded_rows = source_policy.recorded
        scenario_name = source_policy.scenario
    else:
        from dexter_drake.diagrams.schema_runs import learn_on_robot

        robot = learn_on_robot(spec, args.colour, args.scenario, episodes, args.seed, params,
                               progress=sys.stderr.isatty())
        learner, curve, transitions = robot.learner, robot.curve, robot.transitions
        recorded_rows = TransitionModel.from_transitions(spec, transitions).to_json(spec)
        scenario_name = robot.scenario
    policy = SchemaPolicy(spec=spec, learner=learner, colour=args.colour, seed=args.seed,
                          episodes=episodes, mode=args.mode, params=params, curve=list(curve),
                          transitions=greedy_transition_counts(spec, transitions, learner),
                          recorded=recorded_rows, versions=versions(), scenario=scenario_name)
    save_policy(out, policy)
    curve_path = Path(args.curve) if args.curve else out.with_suffix(".png")
    plot_learning_curve({f"{spec.name}({args.colour})": curve}, curve_path,
                        title=f"{spec.name}: MMI reward per episode ({args.mode}, seed {args.seed})")
    verdict = "matches Fig. 2" if policy.matches_fig2 else "does NOT match Fig. 2"
    print(f"wrote {out} and {curve_path}: {spec.name} greedy policy {verdict}")
    for state, action in policy.greedy.items():
        if state in spec.reference_policy:
            print(f"  ({state}) -> {spec.action_label(action)}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from dexter_drake.policy_io import load_policy, load_shipped_policy
    from dexter_drake.scenario import parse_behaviour

    try:
        name, colour = parse_behaviour(args.behaviour)
    except ValueError as e:
        raise ConfigError("<command line>", "behaviour", str(e)) from None
    if args.fig2 and args.policy:
        raise ConfigError("<command line>", "--fig2", "give either --fig2 or --policy")
    if args.fig2:
        from dexter_drake.policy_io import SchemaPolicy
        from dexter_drake.schema import get_schema
        from dexter_drake.schema_learning import reference_learner

        spec = get_schema(name)
        policy = SchemaPolicy(spec, reference_learner(spec), colour, 0, 0, "model")
    else:
        policy = load_policy(args.policy, expect_schema=name) if args.policy else load_shipped_policy(name)
    if args.record and not args.record.endswith(".html"):
        raise ConfigError("<command line>", "--record", "must be an .html file")
    placement = None
    if args.placement:
        try:
            placement = [float(x) for x in args.placement.split(",")]
        except ValueError:
            placement = []
        if len(placement) != 3 or not all(map(math.isfinite, placement)):
            raise ConfigError("<command line>", "--placement", "must be three finite numbers x,y,z (m)")
    from dexter_drake.diagrams.schema_runs import run_on_robot

    result = run_on_robot(policy, colour, args.scenario, seed=args.seed, record=args.record,
                          placement=placement)
    if args.json:
        print(json.dumps(result.to_json(), allow_nan=False))
    else:
        arm = f" with the {result.arm.replace('_', ' ')}" if result.arm else ""
        print(f"{result.schema}: {result.outcome.value}{arm}; MMI reward {result.mmi_reward:g}; "
              f"{result.duration_s:.2f} s simulated in {result.wall_s:.2f} s")
    return 0
