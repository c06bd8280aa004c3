"""Reproduce the paper's example (Gong et al., Section V) from Python.

Run: python paper.py  (writes the run folder ./paper-run with figures)
"""

import twinlayer as tl

scenario = tl.Scenario.load("paper")
print(scenario)

# The theorem conditions, as `twinlayer check` gives them.
report = scenario.check()
for c in report["conditions"]:
    print(f"  {'holds' if c['holds'] else 'FAILS'}  {c['source']}: {c['condition']}")

result = tl.sim(scenario)
print("bounds after the transient:", result.bounds)

# The trajectory is a DataFrame: the worst CPL error per follower after k = 200.
df = result.trajectory
late = df[df.k >= result.bounds["transient"]]
print(late.groupby("id")["e"].apply(lambda e: e.abs().max()))

folder = result.save("paper-run", force=True)
print("run folder:", folder)
