"""Scenario: loading (name, path, text), set, to_toml, check — and errors that
carry the CLI's file:line:field messages."""

import pytest

import twinlayer as tl


def test_load_by_name_path_and_text(tmp_path):
    """Guards the three ways to give a scenario, and that they are the same scenario."""
    by_name = tl.Scenario.load("paper")
    assert by_name.name == "paper" and by_name.followers == [1, 2, 3, 4] and by_name.steps == 1000
    path = tmp_path / "mine.toml"
    path.write_text(by_name.to_toml())
    by_path = tl.Scenario.load(path)
    by_text = tl.Scenario.load(by_name.to_toml())
    assert by_path.to_toml() == by_name.to_toml() == by_text.to_toml()
    assert by_path.source == str(path) and by_text.source == "<text>"
    assert "paper" in tl.scenarios()


def test_set_returns_a_new_scenario_and_reaches_every_path():
    """Guards set: immutable, every --set path, dicts and numbers as TOML values."""
    s = tl.Scenario.load("paper")
    t = s.set("twin_control.gamma", 0.5).set({"follower[id=3].y0": 0.25, "steps": 300, "seed": 7})
    assert (s.steps, t.steps, t.seed) == (1000, 300, 7)
    assert "gamma = 0.5" in t.to_toml() and "gamma = 0.5" not in s.to_toml()
    assert t.sets == [("twin_control.gamma", "0.5"), ("follower[id=3].y0", "0.25")]
    u = s.set("follower[id=2].twin_control", {"law": "pid", "pid": {"kp": 0.1, "ki": 0.2}})
    assert 'law = "pid"' in u.to_toml()
    assert "4 followers, 1000 steps" in repr(s)


def test_check_gives_the_conditions():
    """Guards check(): the same report as `twinlayer check --json`."""
    report = tl.Scenario.load("paper").check()
    assert {"conditions", "b_t", "b_c", "notes"} <= report.keys()
    assert report["conditions"] and all("holds" in c for c in report["conditions"])
    assert abs(report["b_c"]["value"] - 1.4291) < 1e-3


def test_errors_name_file_line_and_field(tmp_path):
    """Guards errors: every problem of a file at once, with line and field, in .issues."""
    text = tl.Scenario.load("paper").to_toml().replace("gamma = ", "gamma = -", 1).replace("lambda = ", "lambda = -", 1)
    path = tmp_path / "gamma=bad.toml"  # a path with `=` is still a path
    path.write_text(text)
    with pytest.raises(tl.ScenarioError) as e:
        tl.Scenario.load(str(path))
    assert str(path) in str(e.value) and "gamma" in str(e.value) and "lambda" in str(e.value)
    assert len(e.value.issues) >= 2 and all(i["line"] is not None for i in e.value.issues)
    with pytest.raises(tl.ScenarioError, match="did you mean `paper`"):
        tl.Scenario.load("papr")
    with pytest.raises(tl.ScenarioError, match="twin_control.gamma"):
        tl.Scenario.load("paper").set("twin_control.gamma", "x")
    with pytest.raises(tl.ScenarioError, match="not a field path"):
        tl.Scenario.load("paper").set("twin_control..gamma", 1.0)
    with pytest.raises(TypeError):
        tl.Scenario.load("paper").set("twin_control.gamma", object())
    with pytest.raises(tl.ScenarioError) as e:
        tl.Scenario.load("paper").set("steps", -1)
    assert e.value.issues == []


def test_numpy_values_are_values():
    """Guards numpy scalars and arrays as field values, steps and seeds."""
    import numpy as np

    s = tl.Scenario.load("paper").set({"twin_control.gamma": np.float64(0.5), "steps": np.int64(20)})
    assert "gamma = 0.5" in s.to_toml() and s.steps == 20
    assert len(tl.sweep(s, {"twin_control.gamma": np.linspace(0.2, 0.4, 2)}, progress=False)) == 2
