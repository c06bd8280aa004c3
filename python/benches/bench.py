"""The Python package's speed, against the CLI's engine on the same machine.

Run: python python/benches/bench.py [--quick]   (after `pip install ./python`)

Prints, each a median of several runs:
- sim("paper") from Python (load excluded; the simulation, its summary and
  the result) against the in-process Rust sim of `twinlayer sim` (the
  stepping time its summary.json reports, and the whole command);
- the trajectory DataFrame's construction;
- steps/s with a Python plant (every follower's) in sim;
- a live run's steps/s with agent-2's plant in Python against without;
- a 1 000-point sweep from Python against `twinlayer sweep`.
"""

import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import twinlayer as tl

QUICK = "--quick" in sys.argv
REPEAT = 3 if QUICK else 7


def median_time(f, repeat=REPEAT):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def cli(*args):
    return subprocess.run([sys.executable, "-m", "twinlayer", *map(str, args)], check=True, capture_output=True, text=True)


def main():
    s = tl.Scenario.load("paper")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        # The CLI's in-process sim: stepping time (summary.json) and the whole command.
        stepping, whole = [], []
        for i in range(REPEAT):
            t = time.perf_counter()
            cli("--quiet", "sim", "paper", "--out", tmp / f"cli{i}", "--no-figures")
            whole.append(time.perf_counter() - t)
            stepping.append(json.loads((tmp / f"cli{i}" / "summary.json").read_text())["performance"]["wall_seconds"])
        cli_stepping = statistics.median(stepping)
        py = median_time(lambda: tl.sim(s))
        # The Rust simulation alone, in this process: what the result's summary measured around it.
        rust = statistics.median(tl.sim(s).summary["performance"]["wall_seconds"] for _ in range(REPEAT))
        rows.append(("sim('paper') from Python (the call, to its Result)", f"{py * 1e3:.2f} ms", f"{py / rust:.2f}× the Rust simulation alone"))
        rows.append(("  of which the Rust simulation (sim::simulate)", f"{rust * 1e3:.2f} ms", ""))
        summary = median_time(lambda: tl.sim(s).summary) - py
        rows.append(("the summary, made when first asked for (metrics, check)", f"{summary * 1e3:.2f} ms", ""))
        rows.append(("twinlayer sim paper: stepping, record streamed to disk", f"{cli_stepping * 1e3:.2f} ms", ""))
        rows.append(("twinlayer sim paper --no-figures: whole command", f"{statistics.median(whole) * 1e3:.1f} ms", ""))
        r = tl.sim(s)
        frame = median_time(lambda: tl.Result(r._n).trajectory)
        rows.append(("trajectory DataFrame (4 004 rows × 15 columns)", f"{frame * 1e3:.2f} ms", ""))

        plants = {
            1: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 2) + 0.2 * u,
            2: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 3) + 0.9 * u,
            3: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 2) + 0.5 * u,
            4: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 5) + 0.8 * u,
        }
        pp = median_time(lambda: tl.sim(s, plants=plants))
        rows.append(("sim with 4 Python plants", f"{1000 / pp:,.0f} steps/s", f"{pp * 1e3:.1f} ms for 1 000 steps"))

        plant = tmp / "plant.py"
        plant.write_text("def plant(y, u, k):\n    return abs(y)*u/(1+abs(y)**3) + 0.9*u\n")
        for label, members in [("run paper --steps 5000 (11 members of the package)", None), ("the same, agent-2's plant in Python", {"agent-2": plant})]:
            rates = []
            for i in range(3 if QUICK else 5):
                res = tl.run("paper", steps=5000, out=tmp / f"run-{len(rows)}-{i}", figures=False, members=members).wait(300)
                rates.append(res.summary["performance"]["steps_per_second"])
            rows.append((label, f"{statistics.median(rates):,.0f} steps/s", f"of {', '.join(f'{x:,.0f}' for x in rates)}"))

        grid = "0.001:1.0:0.001"  # 1 000 points
        t = time.perf_counter()
        cli("--quiet", "sweep", "paper", "--vary", f"twin_control.gamma={grid}", "--out", tmp / "sweep-cli", "--no-figures")
        cli_sweep = time.perf_counter() - t
        t = time.perf_counter()
        df = tl.sweep("paper", {"twin_control.gamma": grid}, progress=False)
        py_sweep = time.perf_counter() - t
        assert len(df) == 1000
        rows.append(("sweep of 1 000 points, Python (DataFrame)", f"{py_sweep:.2f} s", f"{py_sweep / cli_sweep:.2f}× the CLI's"))
        rows.append(("twinlayer sweep, 1 000 points", f"{cli_sweep:.2f} s", ""))
    width = max(len(r[0]) for r in rows)
    print(f"twinlayer {tl.__version__}, {os.cpu_count()} CPUs, median of {REPEAT} (runs: 3–5)")
    for name, value, note in rows:
        print(f"  {name:<{width}}  {value:>16}  {note}")


if __name__ == "__main__":
    main()
