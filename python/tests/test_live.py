"""run and attach: live multi-process runs (one OS process per member over
iceoryx2) driven from Python — controlled, replayed, a Python member killed
with SIGKILL and restored, a run of the CLI attached to."""

import os
import signal
import subprocess
import sys
import time

import pytest

import twinlayer as tl
from conftest import cli, same_bits


def cmdline(pid):
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().split(b"\0")


def eventually(condition, seconds):
    """Whether `condition()` holds within `seconds` (asked every 10 ms): for
    what another process does at a step boundary of its own."""
    until = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > until:
            return False
        time.sleep(0.01)
    return True


def member(status, name):
    return next(m for m in status["members"] if m["member"] == name)


def test_a_live_run_controlled_from_python_replays_identically(tmp_path):
    """Guards run(): pause, step, attacks and resume from Python take effect
    and are recorded, and `twinlayer replay` of the folder gives the same bits."""
    with tl.run("paper", steps=400, rate=200, paused=True, out=tmp_path / "live") as live:
        assert live.status()["paused"] and live.status()["step"] == 0  # nothing recorded yet
        live.step(3)  # k stays in 1..4, before any scheduled DoS: no request below depends on timing
        live.aa_set(2, "0.05*t")
        live.aa_clear(2)
        live.dos_start(steps=6)
        live.dos_stop()
        live.aa_set(2, "0.05*t")
        live.dos_start(steps=6)
        live.attack("loss", links=["0->1"], p=0.5, for_=20)
        joined = live.add_follower(5, "abs(y)*u/(1+abs(y)^2) + 0.6*u", twin="abs(y)*u/(1+abs(y)^2) + u",
                                   hears=[2, 4], twin_y0=0.1)
        assert "follower 5 joins" in joined["effect"]
        with pytest.raises(tl.ScenarioError, match="refused"):
            live.aa_set(99, "0.1")
        live.resume()
        live.rate(None)
        result = live.wait(120)
    assert result.summary["complete"] and not result.incomplete
    changes = [e for e in result.events if e["event"] == "changed"]
    assert len(changes) >= 4, changes
    assert (result.trajectory["id"] == 5).any()
    cli("replay", tmp_path / "live", "--out", tmp_path / "replayed", "--no-figures")
    assert (tmp_path / "live" / "trajectory.csv").read_bytes() == (tmp_path / "replayed" / "trajectory.csv").read_bytes()
    # The live changes made a different trajectory from the plain scenario's.
    assert not same_bits(result.trajectory, tl.sim("paper", steps=400).trajectory)


def test_a_python_member_killed_with_sigkill_is_restored_exactly(tmp_path):
    """Guards a Python member: agent-2 with its plant in Python (not the
    scenario's formula), killed with kill -9, is started again as a Python
    member, and the trajectory is sim's with that plant, bit for bit."""
    plant = tmp_path / "valve.py"
    plant.write_text("def plant(y, u, k):\n    return 0.5*y + 0.9*u\n")
    with tl.run("paper", steps=300, rate=300, out=tmp_path / "r", members={"agent-2": plant}) as live:
        live.pause()
        pid = member(live.status(), "agent-2")["pid"]
        assert b"--python-plant" in cmdline(pid)
        os.kill(pid, signal.SIGKILL)
        live.step(1)  # the next step waits for agent-2 again, respawned
        again = member(live.status(), "agent-2")
        assert again["pid"] != pid and again["incarnation"] == 1
        assert b"--python-plant" in cmdline(again["pid"])
        live.resume()
        result = live.wait(120)
    assert any(e["event"] == "respawned" and e["member"] == "agent-2" for e in result.events)
    # Not the scenario's plant: a respawn that ran the expression would differ.
    expected = tl.sim("paper", steps=300, plants={2: lambda y, u, k: 0.5 * y + 0.9 * u})
    assert same_bits(result.trajectory, expected.trajectory)
    assert not same_bits(result.trajectory, tl.sim("paper", steps=300).trajectory)
    assert str(plant) in (tmp_path / "r" / "python-plants.toml").read_text()


def test_a_python_plant_that_differs_changes_the_run(tmp_path):
    """Guards that the member really runs the Python plant: another formula, another trajectory."""
    other = tmp_path / "other.py"
    other.write_text("def valve(y, u, k):\n    return 0.5*y + 0.9*u\n")
    live = tl.run("paper", steps=100, out=tmp_path / "r", members={"agent-2": f"{other}:valve"}, figures=False)
    result = live.wait(120)
    expected = tl.sim("paper", steps=100, plants={2: lambda y, u, k: 0.5 * y + 0.9 * u})
    assert same_bits(result.trajectory, expected.trajectory)
    with pytest.raises(tl.TwinlayerError, match="no function `nothere`"):
        tl.run("paper", steps=100, out=tmp_path / "bad", members={"agent-2": f"{other}:nothere"}).wait(120)
    with pytest.raises(tl.ScenarioError, match="agent-ID"):
        tl.run("paper", members={"twin-2": other})


def test_attach_to_a_run_the_cli_started(tmp_path):
    """Guards attach(): a run started by `twinlayer run` is found by its folder, controlled and waited for."""
    folder = tmp_path / "cli-run"
    p = subprocess.Popen(
        [sys.executable, "-m", "twinlayer", "--quiet", "run", "paper", "--rate", "100", "--out", str(folder), "--no-figures"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        live = tl.attach(folder, timeout=60)
        assert live.status()["scenario"] == "paper"
        live.stop()
        result = live.wait(60)
        assert p.wait(60) == 0
    finally:
        if p.poll() is None:
            p.kill()
    assert result.summary["last_step"] < 1000 and result.summary["stopped"]


def test_a_python_agent_joined_by_hand_keeps_its_plant_when_restarted(tmp_path):
    """Guards a Python member joined by hand: admitted with its twin, killed,
    started again by the orchestrator as a Python member, and the record
    (whose events name the plant's expression, the same formula) replays to
    the same bits."""
    plant = tmp_path / "plant5.py"
    plant.write_text("def plant(y, u, k):\n    return abs(y)*u/(1+abs(y)**2) + 0.6*u\n")
    folder = tmp_path / "r"
    with tl.run("paper", steps=600, rate=300, out=folder, figures=False) as live:
        def by_hand(*args):
            return subprocess.Popen([sys.executable, "-m", "twinlayer", *map(str, args)],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        twin = by_hand("twin", "--run", folder, "--join", "--id", 5, "--model", "abs(y)*u/(1+abs(y)^2) + u",
                       "--hears", "2,4", "--y0", 0.1)
        agent = by_hand("agent", "--run", folder, "--join", "--id", 5, "--plant", "abs(y)*u/(1+abs(y)^2) + 0.6*u",
                        "--python-plant", plant)
        # Admitted at a step boundary once both have announced themselves.
        assert eventually(lambda: "agent-5" in [m["member"] for m in live.status()["members"]], 30)
        live.pause()
        assert member(live.status(), "agent-5")["pid"] == agent.pid
        live.kill("agent-5")
        live.step(1)
        again = member(live.status(), "agent-5")
        assert again["incarnation"] == 1 and b"--python-plant" in cmdline(again["pid"])
        live.resume()
        live.rate(None)
        result = live.wait(120)
    for p in (twin, agent):
        p.wait(60)
    assert (result.trajectory["id"] == 5).any()
    cli("replay", folder, "--out", tmp_path / "replayed", "--no-figures")
    assert (folder / "trajectory.csv").read_bytes() == (tmp_path / "replayed" / "trajectory.csv").read_bytes()
