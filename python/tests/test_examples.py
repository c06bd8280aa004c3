"""The examples (python/examples) run as a user runs them, each in a folder of its own."""

import os
import pathlib
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"

# What each example must leave or say (besides its own asserts and exit 0).
EXPECT = {
    "paper.py": (["paper-run/trajectory.csv", "paper-run/fig-tl.svg"], "bounds after the transient"),
    "sweep_heatmap.py": (["sweep-heatmap.png"], "runs"),
    "python_plant.py": ([], "bit for bit: True"),
    "live.py": (["live-run/trajectory.csv"], "'respawned'"),
}


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.py")))
def test_example_runs(name, tmp_path):
    """Guards that each example works as written: exit 0, its files, what it says."""
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    files, said = EXPECT[name]
    for f in files:
        assert (tmp_path / f).stat().st_size > 0, f
    assert said in p.stdout, p.stdout
