"""The app's replay of learning (after an edited guess) is the rule ``learn`` applied, not a copy."""

import numpy as np

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task, with_contact


def test_replayed_beliefs_equal_the_learned_ones_and_follow_an_edited_prior():
    ex = Experiment(load_task("approach"))
    ex.run(2)
    c = ex.task.contacts[0]
    learned, replayed = ex.learned.filters[c.name].belief, ex.replayed_filter(c).belief
    np.testing.assert_array_equal(learned.mean, replayed.mean)
    np.testing.assert_array_equal(learned.cov, replayed.cov)
    assert [t.contacts[0].learned.belief_update for t in ex.trials] == ["fused", "fused"]
    # The same measurements on a prior 5 cm higher and as wide: the posterior hardly moves (the
    # measurements dominate), but it is a different prior's posterior, not the old filter.
    edited = with_contact(ex.task, c.name, guess_m=[c.guess_m[0], c.guess_m[1], c.guess_m[2] + 0.05])
    moved = ex.replayed_filter(edited.contact(c.name)).belief
    assert 0 < abs(moved.mean[2] - learned.mean[2]) < 0.002


def test_the_typed_history_writes_back_the_state_it_was_read_from():
    import json

    ex = Experiment(load_task("approach"))
    ex.run(1)
    ex.set_controller("reactive")   # a baseline's trial: its contacts carry no learning outcome
    ex.run(1)
    first, second = ex.trials
    assert first.contacts[0].learned.belief_update == "fused" and second.contacts[0].learned is None
    state = json.loads(json.dumps(ex.state()))
    again = Experiment.from_state(state)
    assert [t.controller for t in again.trials] == ["framework", "reactive"]
    assert json.dumps(again.state()) == json.dumps(ex.state())          # the same text, key for key
    assert json.dumps(again.summary(), indent=1) == ex.summary_json()
    assert again.trials_csv() == ex.trials_csv()
