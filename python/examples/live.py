"""A live multi-process run driven from Python: one OS process per member over
iceoryx2, agent-2's plant a Python function in a process of its own, attacks
injected and a member killed while it runs — and the record is exact.

Run: python live.py  (writes the run folder ./live-run)
"""

import pathlib

import twinlayer as tl

plant = pathlib.Path("plant2.py")
plant.write_text("def plant(y, u, k):\n    return abs(y)*u/(1+abs(y)**3) + 0.9*u\n")

# paused=True: every process is up, and nothing moves until resume() — so the
# attacks below act at known steps, the same ones on every machine.
with tl.run("paper", steps=400, rate=400, paused=True, out="live-run", force=True, members={"agent-2": plant}) as live:
    print("step", live.status()["step"], "of", live.status()["steps"])
    print(live.kill("agent-2"))           # SIGKILL: restarted from its last state
    print(live.dos_start(steps=8))        # DoS on every twin-layer link for 8 steps
    print(live.aa_set(3, "0.02*t"))       # a ramp on follower 3's actuator
    live.resume()
    result = live.wait(120)

print(result)
print([e["event"] for e in result.events if e["event"] in ("killed", "respawned", "changed")])
