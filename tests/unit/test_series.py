"""cc_viz.trial.series: a trial's columns and metadata survive the file; other files are refused."""

import numpy as np
import pytest

from cc_viz.trial.series import file_name, load_trial, save_trial


def test_a_saved_series_loads_back_bit_for_bit_with_its_metadata(tmp_path):
    rng = np.random.default_rng(0)
    cols = {"t": np.arange(5) * 1e-3, "p": rng.normal(size=(5, 3)), "q": rng.normal(size=(5, 7)),
            "phase": np.array([0, 0, 1, 2, 3], float)}
    path = save_trial(tmp_path / "new" / file_name(7), cols, task="zigzag", seed=4, controller="reactive", trial=7,
                      status="ok", dt_s=0.001)
    assert path.name == "trial_007.npz" and not list(path.parent.glob("*.tmp"))  # its folder made
    s = load_trial(path)
    assert (s.task, s.seed, s.controller, s.trial, s.status, s.dt_s, len(s)) == ("zigzag", 4, "reactive", 7, "ok",
                                                                                   0.001, 5)
    assert set(s.columns) == set(cols)
    for k, v in cols.items():
        np.testing.assert_array_equal(s[k], v)
    assert s.units == {"t": "s", "p": "m", "q": "rad", "phase": "-"}
    assert "joint angles" in s.meanings["q"]
    assert np.load(path)["p"].shape == (5, 3)  # plain numpy reads it too


def test_a_file_that_is_no_trial_series_is_refused(tmp_path):
    np.savez(tmp_path / "other.npz", t=np.zeros(3))
    with pytest.raises(ValueError, match="not a cc-viz trial series"):
        load_trial(tmp_path / "other.npz")
