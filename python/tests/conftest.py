"""Shared helpers of the Python package's tests. Every test writes only under
its own ``tmp_path`` (or under the temporary folders the package makes and
removes) and talks only to runs it started (by their folder)."""

import os
import subprocess
import sys

import numpy as np
import pytest


def cli(*args, cwd=None, check=True):
    """``python -m twinlayer ARGS`` (the CLI of the installed package); its CompletedProcess."""
    p = subprocess.run(
        [sys.executable, "-m", "twinlayer", *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=300
    )
    if check and p.returncode != 0:
        raise AssertionError(f"twinlayer {' '.join(map(str, args))} exited {p.returncode}:\n{p.stderr}")
    return p


def same_bits(a, b):
    """Whether two trajectory DataFrames have the same columns and the same bits in each."""
    if list(a.columns) != list(b.columns) or len(a) != len(b):
        return False
    return all(np.array_equal(a[c].to_numpy().view(np.uint8), b[c].to_numpy().view(np.uint8)) for c in a.columns)


@pytest.fixture
def plant_file(tmp_path):
    """A Python file whose ``plant`` is follower 2's plant of the paper, written in Python."""
    path = tmp_path / "plant.py"
    path.write_text("def plant(y, u, k):\n    return abs(y)*u/(1+abs(y)**3) + 0.9*u\n")
    return path


PAPER_PLANTS = {
    1: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 2) + 0.2 * u,
    2: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 3) + 0.9 * u,
    3: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 2) + 0.5 * u,
    4: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 5) + 0.8 * u,
}
