"""A schema's transition graph, drawn with pydot like the paper's Fig. 2.

Nodes are predicate states, e.g. (0-); edges are the transitions observed under
the greedy action of each state, labelled with that control law (c_saccade ◁
c_track), or SEARCHTRACK for the sub-schema; the rewarding transition is marked
with the MMI reward; final states are drawn by outcome (success: double circle;
failure or undefined: box). When a policy has no recorded transitions (or when
no learned policy ships), the graph is Fig. 2's reference graph from
`dexter_drake.schema`.

`schema_graph_dot(name_or_policy_file)` is what `dexter-drake graph schema NAME`
draws.
"""

from __future__ import annotations

from pathlib import Path

import pydot

from dexter_drake.mmi import mmi_reward
from dexter_drake.policy_io import SchemaPolicy, load_policy, shipped_policy_path
from dexter_drake.schema import Outcome, SchemaSpec, get_schema

_OUTCOME_STYLE = {
    Outcome.SUCCESS: {"shape": "doublecircle", "color": "darkgreen"},
    Outcome.FAILURE: {"shape": "box", "color": "firebrick"},
    Outcome.UNDEFINED: {"shape": "box", "style": "dashed", "color": "grey40"},
}


def _node_id(state: str) -> str:
    return "s_" + state.replace("-", "m")


def transition_graph(spec: SchemaSpec, edges: list[tuple[str, str, str]], title: str) -> pydot.Dot:
    """Draws `edges` (from state, action name, to state) of `spec`."""
    graph = pydot.Dot(graph_type="digraph", rankdir="LR", label=title, labelloc="t", fontsize="14")
    graph.set_node_defaults(shape="circle", fontname="Helvetica", fontsize="12")
    graph.set_edge_defaults(fontname="Helvetica", fontsize="10")
    states = []
    for s, _, t in edges:
        for x in (s, t):
            if x not in states:
                states.append(x)
    if spec.initial_state not in states:
        states.insert(0, spec.initial_state)
    for state in states:
        attrs = {"label": f"({state})"}
        rule = spec.outcome(state)
        if rule is not None:
            attrs.update(_OUTCOME_STYLE[rule.outcome])
            attrs["xlabel"] = rule.outcome.value
            attrs["tooltip"] = rule.reason
        if state == spec.initial_state:
            attrs["penwidth"] = "2"
        graph.add_node(pydot.Node(_node_id(state), **attrs))
    for s, action, t in edges:
        attrs = {"label": spec.action_label(action)}
        members = spec.actions[spec.action_index(action)].members
        if any(spec.component(m).is_schema for m in members):
            attrs.update(color="royalblue", penwidth="2", fontcolor="royalblue")
        if mmi_reward(spec, s, t) > 0:
            attrs["label"] += "\nr_mmi = +1"
            attrs.update(penwidth="2.5", color="darkgreen", fontcolor="darkgreen")
        graph.add_edge(pydot.Edge(_node_id(s), _node_id(t), **attrs))
    return graph


def reachable(edges: list[tuple[str, str, str]], start: str) -> list[tuple[str, str, str]]:
    """The edges reachable from `start` (what the policy does from the schema's start)."""
    seen, frontier, out = {start}, [start], []
    while frontier:
        state = frontier.pop(0)
        for e in edges:
            if e[0] == state and e not in out:
                out.append(e)
                if e[2] not in seen:
                    seen.add(e[2])
                    frontier.append(e[2])
    return out


def reference_graph(spec: SchemaSpec) -> pydot.Dot:
    """Fig. 2's graph of `spec`, from its reference transitions."""
    return transition_graph(spec, list(spec.reference_transitions), f"{spec.name}: Fig. 2 (reference)")


def policy_graph(policy) -> pydot.Dot:
    """The learned policy's graph: observed transitions under its greedy actions."""
    assert isinstance(policy, SchemaPolicy)
    spec = policy.spec
    greedy = policy.greedy
    edges = [(r["state"], r["action"], r["next_state"]) for r in policy.transitions
             if greedy.get(r["state"]) == r["action"] and r["state"] != r["next_state"]]
    if not edges:
        edges = [(s, greedy.get(s, a), t) for s, a, t in spec.reference_transitions]
    edges = reachable(edges, spec.initial_state)
    fig2 = "matches Fig. 2" if policy.matches_fig2 else "differs from Fig. 2"
    title = (f"{spec.name}({policy.colour}): learned ({policy.mode}, seed {policy.seed}, "
             f"{policy.episodes} episodes; {fig2})")
    return transition_graph(spec, sorted(set(edges), key=edges.index), title)


def schema_graph_dot(name_or_policy_file: str | Path) -> pydot.Dot:
    """The transition graph of a schema, as pydot.

    Args:
        name_or_policy_file: a policy JSON file, or a schema name
            ("searchtrack", "reachtouch"): then the shipped learned policy, or
            Fig. 2's reference graph if none ships.

    Raises:
        ConfigError: on a corrupt policy file.
        KeyError: on an unknown schema name.
    """
    path = Path(name_or_policy_file)
    if path.suffix == ".json" or path.exists():
        return policy_graph(load_policy(path))
    spec = get_schema(str(name_or_policy_file))
    shipped = shipped_policy_path(spec.name)
    if shipped.exists():
        return policy_graph(load_policy(shipped, expect_schema=spec.name))
    return reference_graph(spec)
