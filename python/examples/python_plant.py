"""Your own plant and controller, in Python, in the simulator.

A plant written in Python with the formula of the scenario's expression gives
the same trajectory bit for bit; then a plant the expression language cannot
write (a valve with a lookup table), and a controller of your own.

Run: python python_plant.py
"""

import numpy as np

import twinlayer as tl


def plant2(y, u, k):
    """Follower 2's plant of the paper, as in scenarios/paper.toml."""
    return abs(y) * u / (1 + abs(y) ** 3) + 0.9 * u


base = tl.sim("paper")
mine = tl.sim("paper", plants={2: plant2})
same = all(
    np.array_equal(base.trajectory[c].to_numpy().view(np.uint8), mine.trajectory[c].to_numpy().view(np.uint8))
    for c in base.trajectory.columns
)
print("Python plant == expression, bit for bit:", same)
assert same

# A valve whose gain comes from a table: beyond the expression language.
table_u = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
table_gain = np.array([0.6, 0.8, 0.9, 0.8, 0.6])


def valve(y, u, k):
    return abs(y) * u / (1 + abs(y) ** 3) + float(np.interp(u, table_u, table_gain)) * u


# A controller of your own on follower 2's twin: the MFAC law with a deadband.
def deadband_law(err, err1, y, u, phi, k):
    if abs(err) < 1e-3:
        return u
    return u + 0.5 * phi / (1.0 + phi * phi) * err


r = tl.sim("paper", plants={2: valve}, controllers={("twin", 2): deadband_law})
print("with the valve and the deadband law:", r.bounds)
