"""Property: a mutated built-in task file is either accepted and runs, or refused with a TaskError
naming the mutated field (or the field it must agree with); never any other exception."""

import copy
import math
import re
import tomllib

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cc_viz.learning.experiment import Experiment
from cc_viz.model.scene import SCENES_DIR
from cc_viz.task.load import builtin_tasks, task_from_dict
from cc_viz.task.schema import TaskError

BASES = {name: tomllib.loads((SCENES_DIR / f"{name}.toml").read_text()) for name in builtin_tasks()}
COUNT = {"tried": 0, "accepted": 0, "rejected": 0, "reached_contact": 0, "ran_to_contact": 0}
RUN_TO_CONTACT = 12  # the first accepted tasks run until their first contact (the rest 0.3 s)

# Fields that must agree with each other: a problem may be reported on either side.
RELATED = {
    "segment": {"segment", "contact", "controller", "start_position_m", "orientation_wxyz"},
    "contact": {"contact", "segment", "controller", "environment"},
    "controller": {"controller", "contact", "segment"},
    "environment": {"environment", "contact"},
    "orientation_wxyz": {"orientation_wxyz", "segment", "start_position_m"},
    "start_position_m": {"start_position_m", "segment"},
}

WEIRD = st.one_of(
    st.just(0), st.just(-1), st.just(-1e-9), st.just(1e9), st.just(float("nan")), st.just(float("inf")),
    st.just(-float("inf")), st.just("x"), st.just(""), st.just(True), st.just([]), st.just([1.0]),
    st.just([0.0, 0.0, 0.0, 0.0]), st.just({"a": 1}), st.floats(-2, 2), st.integers(-5, 50),
    st.just("table"), st.just("no_such_thing.xml"), st.just(["x", "q"]),
)


def leaf_paths(node, prefix=()):
    """Every path to a value (tables, lists and their elements) in a parsed task."""
    out = []
    if isinstance(node, dict):
        for k, v in node.items():
            out.append(prefix + (k,))
            out += leaf_paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out.append(prefix + (i,))
            out += leaf_paths(v, prefix + (i,))
    return out


def apply(data, path, op, value):
    parent = data
    for key in path[:-1]:
        parent = parent[key]
    last = path[-1]
    if op == "delete":
        if isinstance(parent, list):
            parent.pop(last)
        else:
            del parent[last]
    elif op == "extra" and isinstance(parent, dict):
        parent["bogus_field"] = value
    else:
        parent[last] = value


def root_of(path):
    return path[0]


def problem_roots(err: TaskError):
    return {re.split(r"[.\[]", p)[0] for p, _ in err.problems}


@settings(max_examples=400, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def mutated_task_is_accepted_and_runs_or_refused_naming_the_field(data):
    name = data.draw(st.sampled_from(sorted(BASES)), label="task")
    task_dict = copy.deepcopy(BASES[name])
    path = data.draw(st.sampled_from(leaf_paths(task_dict)), label="path")
    op = data.draw(st.sampled_from(["replace", "replace", "replace", "delete", "extra"]), label="op")
    value = data.draw(WEIRD, label="value")
    apply(task_dict, path, op, value)
    COUNT["tried"] += 1
    try:
        task = task_from_dict(task_dict, f"mutated {name}")
    except TaskError as err:
        COUNT["rejected"] += 1
        assert err.problems, "a TaskError must list its problems"
        lines = str(err).splitlines()
        assert len(lines) == len(err.problems) and all(line.startswith(f"mutated {name}: ") for line in lines)
        allowed = RELATED.get(root_of(path), {root_of(path)}) | {root_of(path)}
        if op == "extra":
            allowed |= {"", "bogus_field"}
        roots = problem_roots(err)
        assert roots & (allowed | {""}), f"{path} {op} {value!r}: problems on {roots}\n{err}"
        return
    COUNT["accepted"] += 1
    # Accepted: it must set up and run with finite numbers: the first RUN_TO_CONTACT accepted
    # tasks until their first expected contact is detected (or the trial ends), the rest 0.3 s.
    ex = Experiment(task)
    trial = ex.new_trial()
    to_contact = COUNT["ran_to_contact"] < RUN_TO_CONTACT and bool(trial.order)
    COUNT["ran_to_contact"] += to_contact
    first = trial.results[trial.order[0]] if trial.order else None
    steps = int(task.controller.timeout_s / 0.001) + 10 if to_contact else 300
    for _ in range(steps):
        if not trial.step() or (to_contact and first.detected):
            break
    rec = trial.record()
    assert np.all(np.isfinite(rec.series["p"])), rec.status
    assert math.isfinite(rec.completion_time_s)
    if to_contact and first.detected:
        COUNT["reached_contact"] += 1
        assert first.surface is not None, rec.status


def test_mutated_tasks_are_accepted_and_run_or_refused_naming_the_field():
    for key in COUNT:
        COUNT[key] = 0
    mutated_task_is_accepted_and_runs_or_refused_naming_the_field()
    print(f"\ntask mutations tried: {COUNT['tried']} (accepted and ran: {COUNT['accepted']}, refused with a named "
          f"field: {COUNT['rejected']}; run to the first contact: {COUNT['ran_to_contact']}, "
          f"reached it: {COUNT['reached_contact']})")
    # Derandomized: the same 400 mutations every run; both outcomes must be common, and most
    # accepted tasks run to their first contact must reach it.
    assert COUNT["tried"] >= 400
    assert COUNT["accepted"] >= 20 and COUNT["rejected"] >= 200, COUNT  # today 28 and 372 (11 built-ins)
    assert COUNT["ran_to_contact"] == RUN_TO_CONTACT
    assert COUNT["reached_contact"] >= 0.6 * RUN_TO_CONTACT, COUNT
