"""A seeded fuzz suite over the CLI's inputs (issue 19, point 7).

Malformed scenarios, calibrations, policies, memories and argument sets are
generated from valid ones by one targeted mutation each (a wrong type, a value out
of range, NaN, a path-like name, a huge integer, ...) or as whole broken files
(non-UTF-8, deep nesting, alias bombs, FIFOs, directories). Each runs through
`dexter_drake.app.cli.main` in-process (memories, which no command reads yet,
through `load_memory`), and must give: exit 2, one line on stderr naming the
source and the expected field, no traceback, no hang (an alarm), nothing written
outside --out or anywhere at all, and the earlier result folder in --out intact.

    python tests/test_fuzz.py   # prints the table: class, tries, exit 2 + field, ...
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import os
import random
import signal
import sys
from pathlib import Path

import pytest
import yaml

from dexter_drake.affordance import GaussianAffordanceModel, load_memory, save_memory
from dexter_drake.app import cli
from dexter_drake.app.result_folder import verify_run, write_run
from dexter_drake.errors import ConfigError
from dexter_drake.policy_io import shipped_policy_path
from dexter_drake.sampled_world import paper_calibration_path

SEED = 19
HANG_S = 10

SCENARIO = {
    "name": "fuzz",
    "objects": [
        {"name": "table", "colour": "green", "shape": "table", "position": [0.62, 0.0, 0.75],
         "size": [0.70, 1.10, 0.04]},
        {"name": "red_ball", "colour": "red", "shape": "ball", "position": [0.50, 0.22, 0.79],
         "size": [0.04], "relocation_variance": 0.01},
    ],
    "behaviours": ["SEARCHTRACK(red)", "REACHTOUCH(red)"],
    "exploration": {"epsilon": 0.05},
}
NAN, INF = float("nan"), float("inf")

#: (field path, bad values): each value alone makes the scenario invalid at that field.
SCENARIO_BAD = [
    ("name", ["../..", "..", ".", "/abs/path", "a/b", "x\0y", "x" * 300, "névé", "", 5, [1], None]),
    ("time_step", [0, -1, NAN, INF, 1e300, "x", True, 10 ** 30]),
    ("layout.shoulder_spacing", [-1, 0, 1e300, NAN]),
    ("layout.torso_position", [[1, 2], [NAN, 0, 0], [1e300, 0, 0], "x"]),
    ("cameras.width", [0, -5, 10 ** 30, 1.5, 10 ** 6]),
    ("cameras.fov_y", [0, 4, NAN]),
    ("cameras.near", [-1, 100]),
    ("cameras.rate", [0, 1e9]),
    ("objects[1].position", [[1e300, 0, 0], [0, 0], [NAN, 0, 0], "up"]),
    ("objects[1].size", [[0], [-1], [1e200], [1, 2]]),
    ("objects[1].mass", [0, -1, 1e300]),
    ("objects[1].relocation_variance", [-1, 1e304, NAN]),
    ("objects[1].colour", ["mauve", 3]),
    ("objects[1].shape", ["cube"]),
    ("objects[1].appears_after", [-1, 10 ** 30, 2.5]),
    ("objects[1].displacements", [[{"after": -1}], [{"offset": [1]}], [{"offset": [1e300, 0, 0]}], "x"]),
    ("objects[1].name", ["../x", "", "table"]),
    ("objects[1].wings", [1]),
    ("behaviours[0]", ["GRASP(red)", "SEARCHTRACK(blue)", "x" * 1000, 5]),
    ("exploration.epsilon", [2, -0.1, NAN]),
    ("exploration.discount", [1, 5, NAN]),
    ("exploration.learning_rate", [0, NAN, 2]),
    ("exploration.rho", [-INF, -1]),
    ("exploration.epsilon_m", [NAN, -1]),
    ("exploration.normalisation", ["bogus"]),
    ("exploration.reward", ["bogus"]),
    ("exploration.prior", ["bogus"]),
    ("exploration.magnitude", ["bogus"]),
    ("exploration.surprise", ["bogus"]),
    ("exploration.surprise_alpha", [0, 1]),
    ("exploration.hold", [0, 10 ** 30]),
    ("exploration.q_initial", [2]),
    ("exploration.filter_time_constant", [-1]),
    ("exploration.quiescence_on", ["x"]),
    ("exploration.tempo", [1]),
]

CALIBRATION_BAD = [
    ("reach_radius", [0, -1, 1e300, NAN]),
    ("reach_origins", [[], [[0, 0]], [[1e300, 0, 0]]]),
    ("camera.position", [[0, 0], [NAN, 0, 0]]),
    ("camera.target", [[0.0, 0.11, 1.50], [0.0, 0.11, 0.2], [1e300, 0, 0]]),
    ("camera.focal_length", [0, -1, 1e300]),
    ("camera.image_size", [[320], [1e300, 240], [0, 240]]),
    ("searchtrack.noise", [[1e300, 2, 5, 5, 0.05], [-1, 2, 5, 5, 0.05], [1, 2]]),
    ("searchtrack.model_scale", [[1e-300, 2, 5, 5, 200], [0, 2, 5, 5, 200]]),
    ("reachtouch.success_in_range", [1.5, -0.1]),
    ("reachtouch.noise", [[NAN] * 7]),
    ("reachtouch.model_scale", [[1e300] * 7]),
    ("searchtrack.strength", [1]),
]


def _set(doc, path: str, value):
    """Sets `a.b[1].c` in nested dicts/lists."""
    parts = path.replace("]", "").replace("[", ".").split(".")
    for p in parts[:-1]:
        doc = doc[int(p)] if isinstance(doc, list) else doc.setdefault(p, {})
    last = parts[-1]
    if isinstance(doc, list):
        doc[int(last)] = value
    else:
        doc[last] = value


def _yaml(doc) -> bytes:
    return yaml.safe_dump(doc, allow_unicode=True, width=10 ** 6).encode("utf-8")


BOMB = ("a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))).encode()


def _whole_file_cases(kind: str, valid: bytes) -> list[tuple[str, object]]:
    """Broken files of any format: (label, bytes or a special marker)."""
    rng = random.Random(f"{SEED}-{kind}")
    cases = [
        ("non-UTF-8", valid.replace(b"a", b"\xe9", 1)),
        ("latin-1 text", "réglé: ñ".encode("latin-1")),
        ("deep nesting", b"[" * 1000 + b"]" * 1000),
        ("deep mapping", b"{a: " * 500 + b"1" + b"}" * 500),
        ("huge integer", b"x: " + b"9" * 5000),
        ("binary", bytes(rng.randrange(256) for _ in range(64))),
        ("truncated", valid[: len(valid) // 2] + b"\x00"),
        ("FIFO", "FIFO"),
        ("directory", "DIR"),
        ("missing", "MISSING"),
        ("too big", "BIG"),
    ]
    if kind in ("scenario", "calibration"):
        cases += [("alias bomb", BOMB + b"name: *i\n"), ("recursive alias", b"a: &a [*a]\n"),
                  ("broken YAML", b"name: [\n"), ("a list", b"- 1\n- 2\n")]
    else:
        cases += [("broken JSON", b'{"format": '), ("a list", b"[1, 2]"), ("NaN document", b"NaN")]
    return cases


def _materialise(path: Path, content) -> Path:
    if content == "FIFO":
        os.mkfifo(path)
    elif content == "DIR":
        path.mkdir()
    elif content == "MISSING":
        pass
    elif content == "BIG":
        with open(path, "wb") as f:
            f.truncate(6 * 1024 * 1024)
    else:
        path.write_bytes(content)
    return path


# -- the cases: (class, label, expected field or "", how to build and run) -----------------

def scenario_cases():
    out = []
    for field, values in SCENARIO_BAD:
        for v in values:
            doc = copy.deepcopy(SCENARIO)
            _set(doc, field, v)
            out.append(("scenario", f"{field}={str(v)[:20]!r}", field.split("[")[0] if field.startswith(
                "behaviours") else field, _yaml(doc)))
    valid = _yaml(SCENARIO)
    out += [("scenario", label, "", content) for label, content in _whole_file_cases("scenario", valid)]
    return out


def calibration_cases():
    base = yaml.safe_load(paper_calibration_path().read_text())
    out = []
    for field, values in CALIBRATION_BAD:
        for v in values:
            doc = copy.deepcopy(base)
            _set(doc, field, v)
            out.append(("calibration", f"{field}={str(v)[:20]!r}", field.split(".")[0]
                        if field == "reach_origins" else field, _yaml(doc)))
    valid = paper_calibration_path().read_bytes()
    out += [("calibration", label, "", c) for label, c in _whole_file_cases("calibration", valid)]
    return out


POLICY_BAD = [
    ("format", ["other", 1, None]), ("format_version", [2, "1", True, 10 ** 30]),
    ("schema", ["GRASP", 3]), ("colour", ["mauve", []]), ("components", [["x"], "x"]),
    ("actions", [["fly"], 5]), ("initial_q", [NAN, INF, "x", None, 10 ** 200]),
    ("seed", [-1, 10 ** 19, "x", 1.5, None]), ("episodes", [-1, 10 ** 12, "x"]),
    ("mode", ["dream", 3]), ("learning", [[], "x"]), ("learning.discount", [5, NAN, "x"]),
    ("learning.bogus", [1]), ("learning_curve", [[NAN], "x", [None]]),
    ("transitions", ["x", [1], [{"action": "fly"}]]),
    ("transitions[0].count", [0, "many", -3]), ("transitions[0].state", ["9--", 3, None]),
    ("recorded_transitions", ["x", [1]]),
    ("recorded_transitions[0].duration", [-1, NAN, INF, "long", 1e300]),
    ("recorded_transitions[0].count", [0, 1.5, None]),
    ("recorded_transitions[0].next_state", ["zzz", 1]),
    ("recorded_transitions[0].action", ["fly"]),
    ("versions", ["x", [1]]), ("q", ["x", {"1--": [1]}, {"bad": [0, 0, 0]}, {"1--": [10 ** 250, 0, 0, 0]}]),
    ("visits", [{"1--": [-1, 0, 0, 0]}]), ("greedy", ["x"]),
]


def policy_cases():
    base = json.loads(shipped_policy_path("reachtouch").read_text())
    out = []
    for field, values in POLICY_BAD:
        for v in values:
            doc = copy.deepcopy(base)
            _set(doc, field, v)
            expect = field if not field.startswith(("recorded_transitions[0].action", "transitions[")) else \
                field.rsplit(".", 1)[0] if field.endswith(".action") else field
            if field in ("transitions", "recorded_transitions") and isinstance(v, list):
                expect = f"{field}[0]"
            if field in ("q", "visits"):
                expect = field
            if field == "learning_curve" and isinstance(v, list):
                expect = field
            out.append(("policy", f"{field}={str(v)[:20]!r}", expect, json.dumps(doc).encode()))
    valid = shipped_policy_path("reachtouch").read_bytes()
    out += [("policy", label, "", c) for label, c in _whole_file_cases("policy", valid)]
    return out


def _memory_doc():
    model = GaussianAffordanceModel(2)
    for x in ([0.0, 1.0], [1.0, 0.5], [2.0, 3.0]):
        model.update(x)
    return {"format": "dexter-drake affordance memory", "version": 1, "models": {"M": model.to_json()}}


MEMORY_BAD = [
    ("format", ["x", None]), ("version", [2, "1", True, None]), ("models", ["x", [1]]),
    ("models.M", ["x", [1]]),
    ("models.M.dim", [0, 10 ** 9, "x", True, 65, -1]),
    ("models.M.config", ["x", [1]]), ("models.M.config.prior", ["bogus", 3]),
    ("models.M.config.prior_weight", [-1, NAN, "x", 0]), ("models.M.config.magnitude", ["bogus"]),
    ("models.M.config.feature_scale", [[1.0], [-1, 1], "x", [NAN, 1]]),
    ("models.M.data_mean", [[1], [NAN, 0], "x", [[1, 2]], [True, 1]]),
    ("models.M.scatter", [[[1, 0.5], [0, 1]], [[-3.89, 0], [0, -1]], [[1, 2], [2, 1]], [[1, 0]],
                          [[NAN, 0], [0, 1]], "x", [[1e308, -1e308], [1e308, 1e308]]]),
    ("models.M.count", [-1, 1.5, "x", None, 10 ** 15]),
    ("models.M.change", ["x", INF, [1]]),
    ("models.M.rejected_updates", [-1, "x"]),
]


def memory_cases():
    out = []
    for field, values in MEMORY_BAD:
        for v in values:
            doc = _memory_doc()
            _set(doc, field, v)
            expect = field.split(".config")[0] + ".config" if ".config" in field else field
            out.append(("memory", f"{field}={str(v)[:20]!r}", expect, json.dumps(doc).encode()))
    valid = json.dumps(_memory_doc()).encode()
    out += [("memory", label, "", c) for label, c in _whole_file_cases("memory", valid)]
    return out


def argument_cases():
    """(argv after the command, expected option) for reproduce / explore / learn-schema."""
    rng = random.Random(SEED)
    sets = [
        (["reproduce", "--jobs", "0"], "--jobs"), (["reproduce", "--jobs", "-1"], "--jobs"),
        (["reproduce", "--jobs", "64"], "--jobs"), (["reproduce", "--jobs", "x"], "--jobs"),
        (["reproduce", "--trials", "0"], "--trials"), (["reproduce", "--trials", "-1"], "--trials"),
        (["reproduce", "--trials", str(10 ** 9)], "--trials"), (["reproduce", "--trials", "1e3"], "--trials"),
        (["reproduce", "--actions", "0"], "--actions"), (["reproduce", "--actions", str(10 ** 8)], "--actions"),
        (["reproduce", "--trials", "1000", "--actions", "100000"], "--trials"),
        (["reproduce", "--seed", "-1"], "--seed"), (["reproduce", "--seed", str(2 ** 64)], "--seed"),
        (["reproduce", "--seed", "x"], "--seed"), (["reproduce", "--mode", "warp"], "--mode"),
        (["reproduce", "--experiment", "x"], "--experiment"), (["reproduce", "--bogus"], "--bogus"),
        (["reproduce", "--set", "bogus"], "--set"), (["reproduce", "--set", "=3"], "--set"),
        (["reproduce", "--set", "unknown=1"], "exploration.unknown"),
        (["reproduce", "--calibration", "MISSING"], "MISSING"),
        (["reproduce", "--calibration", "DIR"], "DIR"),
        (["reproduce", "--record", "x.txt"], "--record"),
        (["reproduce", "--mode", "physics", "--record", "x.txt"], "--record"),
        (["reproduce", "--out", "FILE"], "--out"), (["reproduce", "--out", "FILE/sub"], "--out"),
        (["reproduce", "--out", "a\0b"], "--out"),
        (["explore"], "--scenario"), (["explore", "--scenario", "MISSING"], "MISSING"),
        (["explore", "--scenario", "a\0b"], ""), (["explore", "--scenario", "DIR"], "DIR"),
        (["learn-schema", "searchtrack", "--colour", "red", "--episodes", "0", "--out", "OUT/p.json"],
         "--episodes"),
        (["learn-schema", "searchtrack", "--colour", "red", "--seed", "-1", "--out", "OUT/p.json"], "--seed"),
        (["learn-schema", "searchtrack", "--colour", "red", "--out", "OUT/p.txt"], "--out"),
        (["learn-schema", "grasp", "--colour", "red", "--out", "OUT/p.json"], "schema"),
        (["learn-schema", "searchtrack", "--colour", "mauve", "--out", "OUT/p.json"], "--colour"),
        ([], "COMMAND"), (["fly"], "fly"),
    ]
    for item, field in [("epsilon=2", "epsilon"), ("discount=5", "discount"), ("learning_rate=nan", "learning_rate"),
                        ("rho=-inf", "rho"), ("epsilon_m=nan", "epsilon_m"), ("normalisation=bogus", "normalisation"),
                        ("hold=0", "hold"), ("hold=x", "hold"), ("q_initial=1e999", "q_initial"),
                        ("surprise_alpha=0", "surprise_alpha"), ("epsilon=" + "9" * 5000, "epsilon"),
                        ("hold=" + "9" * 5000, "hold"), ("filter_time_constant=-1", "filter_time_constant")]:
        sets.append((["reproduce", "--experiment", "table", "--set", item], f"--set: exploration.{field}"))
    for _ in range(12):  # seeded random garbage for the numeric options
        opt = rng.choice(["--jobs", "--trials", "--actions", "--seed"])
        val = rng.choice(["", "-", "0x10", "1.5", "nan", "∞", str(-rng.randrange(1, 10 ** 6)),
                          "".join(rng.choice("0123456789abc") for _ in range(rng.randrange(1, 30)))])
        if val.isdigit() and opt in ("--seed",) or val.isdigit() and int(val) <= 1:
            val = "-" + val or "-1"
        sets.append((["reproduce", opt, val], opt))
    return [("arguments", " ".join(a)[:60], f, a) for a, f in sets]


def all_cases():
    return scenario_cases() + calibration_cases() + policy_cases() + memory_cases() + argument_cases()


# -- running one case ----------------------------------------------------------------------

class Hang(Exception):
    pass


@contextlib.contextmanager
def _alarm(seconds: int):
    def fire(signum, frame):
        raise Hang()

    old = signal.signal(signal.SIGALRM, fire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _snapshot(root: Path, own_inputs: Path) -> dict:
    """Every path under `root` (the other cases' inputs aside) with its size and mtime."""
    paths = [p for p in root.iterdir() if p.name != "inputs"] + [own_inputs]
    paths += [q for p in paths if p.is_dir() for q in p.rglob("*")]
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns) if p.is_file() else None
            for p in paths if not p.is_fifo()}


def run_case(root: Path, index: int, case) -> dict:
    """Runs one case in `root` (inputs/, out/ with an earlier result); its outcome."""
    cls, label, field, payload = case
    inputs = root / "inputs" / str(index)
    inputs.mkdir(parents=True)
    out = root / "out"
    (root / "file").write_text("a file")
    if cls == "arguments":
        subst = {"MISSING": str(inputs / "missing.yaml"), "DIR": str(inputs), "FILE": str(root / "file"),
                 "OUT": str(out)}
        argv = [subst.get(a, a) for a in payload]
        argv = [a.replace("FILE/", str(root / "file") + "/").replace("OUT/", str(out) + "/") for a in argv]
        if argv[:1] in (["reproduce"], ["explore"]) and "--out" not in argv:
            argv += ["--out", str(out)]
        argv += ["--quiet"] if argv[:1] in (["reproduce"], ["explore"]) else []
        source = field = subst.get(field, field)
    else:
        ext = {"scenario": ".yaml", "calibration": ".yaml"}.get(cls, ".json")
        path = _materialise(inputs / f"input{ext}", payload)
        source = str(path)
        argv = {"scenario": ["explore", "--scenario", str(path), "--out", str(out), "--trials", "1",
                             "--actions", "2", "--quiet"],
                "calibration": ["reproduce", "--experiment", "table", "--calibration", str(path), "--out",
                                str(out), "--trials", "1", "--actions", "2", "--quiet"],
                "policy": ["learn-schema", "reachtouch", "--colour", "red", "--mode", "recorded",
                           "--transitions", str(path), "--episodes", "1", "--out", str(out / "p.json")],
                }.get(cls)
    before = _snapshot(root, inputs)
    err = io.StringIO()
    result = {"class": cls, "label": label, "field": field, "exit": None, "lines": [], "hang": False}
    try:
        with _alarm(HANG_S), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            if cls == "memory":
                try:
                    load_memory(path)
                    result["exit"] = 0
                except ConfigError as e:
                    print(f"dexter-drake: error: {e}", file=sys.stderr)
                    result["exit"] = 2
            else:
                result["exit"] = cli.main(argv)
    except Hang:
        result["hang"] = True
    except Exception as e:  # noqa: BLE001 - a library loader's traceback
        result["exit"] = "exception"
        err.write(f"Traceback: {type(e).__name__}: {e}\n")
    result["lines"] = err.getvalue().strip().splitlines()
    line = result["lines"][0] if result["lines"] else ""
    result["named"] = (result["exit"] == 2 and len(result["lines"]) == 1 and source in line
                       and (field in line) and "Traceback" not in line)
    result["traceback"] = "Traceback" in err.getvalue() or result["exit"] in (1, "exception")
    result["written"] = _snapshot(root, inputs) != before
    result["lost"] = verify_run(out / "earlier") != [] or (out / "earlier" / "trials.npz").read_bytes() != b"earlier"
    return result


def _root(tmp: Path) -> Path:
    out = tmp / "out"
    write_run(out / "earlier", {"trials.npz": b"earlier"}, {"seed": 0})
    return tmp


def run_all(tmp: Path) -> list[dict]:
    root = _root(tmp)
    cwd = os.getcwd()
    (root / "cwd").mkdir()
    os.chdir(root / "cwd")
    try:
        return [run_case(root, i, c) for i, c in enumerate(all_cases())]
    finally:
        os.chdir(cwd)


def table(results: list[dict]) -> str:
    rows = ["| input class | tries | exit 2 with a named field | tracebacks | hangs | data lost |",
            "|---|---|---|---|---|---|"]
    for cls in dict.fromkeys(r["class"] for r in results):
        rs = [r for r in results if r["class"] == cls]
        rows.append(f"| {cls} | {len(rs)} | {sum(r['named'] for r in rs)} | {sum(r['traceback'] for r in rs)} "
                    f"| {sum(r['hang'] for r in rs)} | {sum(r['lost'] or r['written'] for r in rs)} |")
    return "\n".join(rows)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    return run_all(tmp_path_factory.mktemp("fuzz"))


def test_at_least_200_seeded_cases():
    cases = all_cases()
    assert len(cases) >= 200
    assert [c[1] for c in cases] == [c[1] for c in all_cases()]  # seeded: the same every time


@pytest.mark.parametrize("cls", ["scenario", "calibration", "policy", "memory", "arguments"])
def test_every_malformed_input_is_one_named_line_and_exit_2(results, cls):
    bad = [(r["label"], r["exit"], r["lines"][:2]) for r in results if r["class"] == cls and not r["named"]]
    assert not bad, bad


def test_no_traceback_no_hang_nothing_written_earlier_results_intact(results):
    assert not [r["label"] for r in results if r["traceback"]]
    assert not [r["label"] for r in results if r["hang"]]
    assert not [r["label"] for r in results if r["written"]]
    assert not [r["label"] for r in results if r["lost"]]


if __name__ == "__main__":
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        res = run_all(Path(d))
    print(table(res))
    for r in res:
        if not r["named"] or r["traceback"] or r["hang"] or r["written"] or r["lost"]:
            print(r["class"], r["label"], r["exit"], r["lines"][:2])
