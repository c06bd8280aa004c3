"""sim: the in-process simulator from Python — the CLI's bits, DataFrames,
Python plants, twin models and laws bit-identical to the same expressions,
save and open of run folders, notebook display."""

import warnings

import numpy as np
import pytest

import twinlayer as tl
from conftest import PAPER_PLANTS, cli, same_bits


def test_sim_saves_the_folder_the_cli_writes(tmp_path):
    """Guards sim + save against `twinlayer sim`: trajectory.csv, events.jsonl and scenario.toml byte for byte."""
    cli("sim", "paper", "--out", tmp_path / "cli", "--no-figures")
    r = tl.sim("paper")
    saved = r.save(tmp_path / "py", figures=False)
    for name in ["trajectory.csv", "events.jsonl", "scenario.toml"]:
        assert (saved / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    assert not (saved / "INCOMPLETE").exists()
    with pytest.raises(tl.TwinlayerError, match="not empty"):
        r.save(tmp_path / "py")
    r.save(tmp_path / "py", force=True, figures=False)


def test_the_result_holds_trajectory_summary_events_bounds():
    """Guards the result's parts: columns and dtypes, one row per follower and step, the bounds of the summary."""
    r = tl.sim("paper", steps=300, seed=3)
    df = r.trajectory
    assert list(df.columns) == "k id y0 dos yt ut Phit y u ubar phi dchi_hat chi et e".split()
    assert len(df) == 301 * 4 and df["k"].dtype == np.int64 and df["dos"].dtype == bool
    assert r.summary["steps"] == 300 and r.summary["seed"] == 3
    m = r.summary["metrics"]
    assert r.bounds == {"tl": m["tl"]["max_abs_after"], "cpl": m["cpl"]["max_abs_after"], "transient": m["transient"]}
    assert any(e["event"] == "dos-start" for e in r.events)
    # e = y0 - y and et = yt - y0 as the CSV's columns are.
    assert np.array_equal(df["e"].to_numpy(), (df["y0"] - df["y"]).to_numpy())
    assert np.array_equal(df["et"].to_numpy(), (df["y0"] - df["yt"]).to_numpy())
    df.loc[0, "e"] = 1.0  # a DataFrame of the user's: writable
    assert r.breakdown is None and r.folder is None


def test_python_models_give_the_expressions_bits():
    """Guards exactness: every plant and twin model as a Python function of the
    same formula gives the scenario's trajectory bit for bit."""
    twins = {
        1: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 2) + u,
        2: lambda y, u, k: abs(y) * u / (2 + abs(y) ** 3) + 0.5 * u,
        3: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 3) + 0.8 * u,
        4: lambda y, u, k: abs(y) * u / (1 + abs(y) ** 4) + u,
    }
    base = tl.sim("paper")
    python = tl.sim("paper", plants=PAPER_PLANTS, twins=twins)
    assert same_bits(base.trajectory, python.trajectory)
    assert 'plant = "python:' in python.scenario_toml
    # A different plant is a different trajectory: the test can fail.
    other = tl.sim("paper", plants={2: lambda y, u, k: 0.9 * u})
    assert not same_bits(base.trajectory, other.trajectory)


def test_a_python_law_gives_the_expression_laws_bits():
    """Guards controllers: a Python law equals the `expr` law of the same formula, on both layers."""

    def twin_law(err, err1, y, u, phi, k):
        return u + 0.5 * phi / (1.0 + phi * phi) * err

    def pid(err, err1, y, u, phi, k):
        return 0.3 * err + 0.1 * (err - err1)

    expr = (
        tl.Scenario.load("paper")
        .set("follower[id=1].twin_control", {"law": "expr", "expr": {"u": "u + 0.5*phi/(1.0 + phi*phi)*err"}})
        .set("follower[id=3].agent_control", {"law": "expr", "expr": {"u": "0.3*err + 0.1*(err - err1)"}})
    )
    a = tl.sim(expr)
    b = tl.sim("paper", controllers={("twin", 1): twin_law, "agent-3": pid})
    assert same_bits(a.trajectory, b.trajectory)
    assert not same_bits(a.trajectory, tl.sim("paper").trajectory)


def test_errors_of_python_functions_are_raised():
    """Guards a model's exception: the simulation stops and it is raised here, as it was."""

    def bad(y, u, k):
        if k == 5:
            raise ValueError("boom at 5")
        return u

    with pytest.raises(ValueError, match="boom at 5"):
        tl.sim("paper", plants={1: bad})
    with pytest.raises(TypeError):
        tl.sim("paper", plants={1: lambda y, u, k: "not a float"})
    with pytest.raises(TypeError, match="not a function"):
        tl.sim("paper", plants={1: 3.0})
    with pytest.raises(tl.ScenarioError, match="no follower 9"):
        tl.sim("paper", plants={9: lambda y, u, k: u})
    with pytest.raises(tl.ScenarioError, match=r"is not \(\"twin\" or \"agent\""):
        tl.sim("paper", controllers={("cpl", 1): lambda *a: 0.0})


def test_a_breakdown_warns_and_keeps_the_steps_before():
    """Guards a diverging simulation: a BreakdownWarning, the steps before it in the result."""
    with pytest.warns(tl.BreakdownWarning):
        r = tl.sim("paper", plants={1: lambda y, u, k: 3.0 * y + 1.0})
    assert r.breakdown and len(r.trajectory) > 0
    assert r.trajectory["k"].max() < 1000


def test_open_reads_finished_and_incomplete_folders(tmp_path):
    """Guards open(): a saved folder reads back to the same bits; an INCOMPLETE one gives its whole lines."""
    r = tl.sim("paper", steps=50)
    folder = r.save(tmp_path / "run", figures=False)
    back = tl.open(folder)
    assert same_bits(r.trajectory, back.trajectory) and back.summary == r.summary and back.folder == folder
    # As a killed run leaves it: the mark, and a last line cut short.
    text = (folder / "trajectory.csv").read_text()
    (folder / "trajectory.csv").write_text(text[: len(text) - 7])
    (folder / "INCOMPLETE").write_text("")
    cut = tl.open(folder)
    assert cut.incomplete and len(cut.trajectory) == len(r.trajectory) - 1
    with pytest.raises(tl.TwinlayerError, match="not a run folder"):
        tl.open(tmp_path)


def test_a_result_shows_its_table_and_figures():
    """Guards the notebook view: the summary table and the figures as inline SVG
    (of a run shorter than the transient too, which has no bound)."""
    assert "— (worst" in tl.sim("paper", steps=100)._repr_html_()
    r = tl.sim("paper", steps=300)
    page = r._repr_html_()
    assert "<table>" in page and "CPL bound" in page and page.count("<svg") >= 4
    assert set(r.figures()) >= {"fig-tl", "fig-cpl", "fig-estimates"}


def test_save_draws_the_figures_at_the_size_asked_for(tmp_path):
    """Guards the figure style from Python: a column's size and text in the
    SVG (inches, tenths of a point), the PNG's pixels at the dpi asked for,
    and a size too small for the text refused before anything is written,
    naming one that fits."""
    r = tl.sim("paper", steps=120)
    out = r.save(tmp_path / "col", size=(3.5, 2.4), font_size=9, dpi=300)
    svg = (out / "fig-cpl.svg").read_text()
    assert 'width="3.5in" height="2.4in"' in svg and 'font-size="90"' in svg
    png = (out / "fig-cpl.png").read_bytes()
    assert int.from_bytes(png[16:20], "big") == 1050 and int.from_bytes(png[20:24], "big") == 720
    with pytest.raises(tl.ScenarioError, match=r"too small for 30 pt text.*--size"):
        r.save(tmp_path / "tiny", size=(1.5, 1.2), font_size=30)
    assert not (tmp_path / "tiny").exists()
    with pytest.raises(tl.ScenarioError, match="legend place"):
        r.save(tmp_path / "bad", legend="above")
