"""sweep: the CLI's sweep from Python, as a DataFrame."""

import pandas as pd
import pytest

import twinlayer as tl
from conftest import cli


def test_sweep_gives_the_clis_sweep_csv(tmp_path):
    """Guards sweep(): the DataFrame is sweep.csv of `twinlayer sweep` with the same grid and seeds."""
    cli("sweep", "paper", "--vary", "twin_control.gamma=0.3,0.6", "--vary", "agent_control.gamma=0.2:0.4:0.2",
        "--seeds", "1,2", "--steps", "200", "--out", tmp_path / "cli", "--no-figures")
    calls = []
    df = tl.sweep(
        tl.Scenario.load("paper").set("steps", 200),
        {"twin_control.gamma": [0.3, 0.6], "agent_control.gamma": "0.2:0.4:0.2"},
        seeds=[1, 2],
        jobs=2,
        progress=lambda done, total: calls.append((done, total)),
    )
    expected = pd.read_csv(tmp_path / "cli" / "sweep.csv")
    pd.testing.assert_frame_equal(df, expected)
    assert len(df) == 8 and sorted(calls) == [(i, 8) for i in range(1, 9)]


def test_sweep_into_a_folder_and_its_errors(tmp_path):
    """Guards out= (the folder kept, with figures when asked) and refusals before anything runs."""
    df = tl.sweep("paper", {"twin_control.gamma": [0.4]}, out=tmp_path / "s", figures=True, progress=False)
    assert df.attrs["folder"] == tmp_path / "s" and (tmp_path / "s" / "sweep.md").exists()
    assert any(p.name.startswith("sweep-") and p.suffix == ".svg" for p in (tmp_path / "s").iterdir())
    with pytest.raises(tl.ScenarioError, match="not a field path"):
        tl.sweep("paper", {"twin_control..gamma": [0.4]})
    with pytest.raises(tl.ScenarioError, match="invalid"):
        tl.sweep("paper", {"twin_control.gamma": [-1.0, 0.5]})
    with pytest.raises(tl.ScenarioError):
        tl.sweep("paper", {})
