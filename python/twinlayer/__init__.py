"""twinlayer from Python.

The double-layer DMFAC scheme (a digital twin layer reaching consensus with a
leader despite DoS, physical followers tracking their twins while cancelling
actuation attacks) with the Rust engine underneath:

>>> import twinlayer as tl
>>> r = tl.sim("paper")                       # in process, bit-identical to `twinlayer sim`
>>> r.trajectory                              # pandas DataFrame, trajectory.csv's columns
>>> r.bounds                                  # {'tl': 0.4925…, 'cpl': 0.5857…, 'transient': 200}
>>> tl.sweep("paper", {"twin_control.gamma": [0.2, 0.6, 1.0]})   # DataFrame of sweep.csv
>>> with tl.run("paper", rate=200) as live:   # one OS process per member, over iceoryx2
...     live.dos_start(steps=10); live.kill("agent-2")
...     result = live.wait()

Your own models: ``sim(s, plants={2: f})`` with ``f(y, u, k) -> float`` (and
``twins=``, ``controllers={("twin", 2): g}`` with ``g(err, err1, y, u, phi, k)``);
in a live run, ``run(s, members={"agent-2": "plant.py"})`` starts that agent as
a process of this package whose plant is ``plant.py``'s ``plant`` function.

Errors carry the command line's messages: a scenario's problems raise
:class:`ScenarioError` naming file, line and field (``.issues`` lists them).
"""

from __future__ import annotations

import builtins
import html
import json
import operator
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from typing import Any, Callable, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple, Union

from . import _native
from ._native import ScenarioError, TwinlayerError

__all__ = [
    "Scenario",
    "Result",
    "Run",
    "sim",
    "sweep",
    "run",
    "attach",
    "open",
    "scenarios",
    "TwinlayerError",
    "ScenarioError",
    "BreakdownWarning",
    "FaultWarning",
]

__version__: str = _native.version()

PathLike = Union[str, "os.PathLike[str]"]
Model = Callable[[float, float, int], float]
Law = Callable[[float, float, float, float, float, int], float]


class BreakdownWarning(UserWarning):
    """A simulation broke down (a non-finite or diverging value); the steps before it are kept."""


class FaultWarning(UserWarning):
    """A live run could not go on (a member died or missed its deadline under
    ``--on-fault stop``, or it was interrupted); the steps before it are kept."""


# Every ScenarioError has .issues (empty when the problem is not a scenario's field).
ScenarioError.issues = []


def scenarios() -> List[str]:
    """The names of the embedded scenarios (``twinlayer scenarios``)."""
    return list(_native.embedded())


# ------------------------------------------------------------------ values


def _toml_value(value: Any) -> str:
    """A Python value as the TOML value ``--set`` takes."""
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()  # a numpy scalar: its Python value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        if not -(2**63) <= value < 2**63:
            raise ScenarioError(f"{value} is beyond the whole numbers a scenario takes (64-bit)")
        return str(value)
    if isinstance(value, float):
        value = float(value)
        if value != value:
            return "nan"
        if value in (float("inf"), float("-inf")):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        # A JSON string is a TOML basic string (the same escapes).
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if hasattr(value, "tolist"):
        value = value.tolist()  # a numpy array
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"{type(value).__name__} is not a value a scenario field takes (number, bool, str, list, dict)")


def _toml_key(key: Any) -> str:
    key = str(key)
    if key and all(c.isalnum() or c in "_-" for c in key):
        return key
    return json.dumps(key)


# ------------------------------------------------------------------ scenarios


class Scenario:
    """A validated scenario. Immutable: :meth:`set` returns a new one.

    >>> s = Scenario.load("paper").set("twin_control.gamma", 0.5)
    >>> s.set({"follower[id=3].y0": 0.2, "steps": 500}).steps
    500
    """

    __slots__ = ("_n",)

    def __init__(self, native: "_native.Scenario") -> None:
        self._n = native

    @classmethod
    def load(cls, spec: Union["Scenario", PathLike] = "paper", set: Optional[Mapping[str, Any]] = None) -> "Scenario":
        """An embedded scenario's name (``"paper"``), a path to a TOML file, or TOML text.

        ``set`` applies fields as ``--set`` does (``{"twin_control.gamma": 0.5}``).
        """
        if isinstance(spec, Scenario):
            s = spec
        elif isinstance(spec, os.PathLike):
            path = os.fspath(spec)
            # A path, never an embedded name: `./paper` is the file.
            s = cls(_native.Scenario(*_native.read_source(path if "/" in path else "./" + path)))
        elif isinstance(spec, str) and "\n" not in spec and (os.path.isfile(spec) or spec.endswith(".toml")):
            s = cls(_native.Scenario(*_native.read_source(spec if "/" in spec else "./" + spec)))
        elif isinstance(spec, str) and ("\n" in spec or "[" in spec or "=" in spec):
            s = cls(_native.Scenario("<text>", spec))
        elif isinstance(spec, str):
            s = cls(_native.Scenario(*_native.read_source(spec)))
        else:
            raise TypeError(f"a scenario is a name, a path or TOML text, not {type(spec).__name__}")
        return s.set(set) if set else s

    def set(self, path: Union[str, Mapping[str, Any]], value: Any = None) -> "Scenario":
        """This scenario with field ``path`` set to ``value`` (every ``--set`` path:
        ``twin_control.gamma``, ``follower[id=3].plant``, ``attack.dos.intervals``, …),
        or with every field of a mapping set, in order. Refused values raise
        :class:`ScenarioError` with the CLI's message."""
        if isinstance(path, Mapping):
            s = self
            for p, v in path.items():
                s = s.set(p, v)
            return s
        if path in ("steps", "seed"):
            try:
                number = operator.index(value)
            except TypeError:
                number = -1
            if isinstance(value, bool) or not 0 <= number < 2**64:
                raise ScenarioError(f"{path}: a whole number ≥ 0, not {value!r}")
            return Scenario(self._n.with_run(**{path: number}))
        return Scenario(self._n.set(path, _toml_value(value)))

    def to_toml(self) -> str:
        """The scenario with every default filled in (the run folder's ``scenario.toml``)."""
        return self._n.to_toml()

    def check(self) -> Dict[str, Any]:
        """The paper's theorem conditions (``twinlayer check --json``): ``conditions``
        (each with ``holds``), ``b_t``, ``b_c``, ``direction_problems``, ``notes``."""
        return json.loads(self._n.check_json())

    @property
    def name(self) -> str:
        """The scenario's ``name``."""
        return self._n.name

    @property
    def source(self) -> str:
        """The file it was read from, ``<embedded NAME>``, or ``<text>``."""
        return self._n.source

    @property
    def steps(self) -> int:
        """How many steps it runs."""
        return self._n.steps

    @property
    def seed(self) -> int:
        """Its seed."""
        return self._n.seed

    @property
    def followers(self) -> List[int]:
        """The followers' ids."""
        return list(self._n.followers)

    @property
    def twin_layer(self) -> bool:
        """Whether the twin layer is on."""
        return self._n.twin_layer

    @property
    def sets(self) -> List[Tuple[str, str]]:
        """The fields set on the file's text, as (path, TOML value)."""
        return list(self._n.sets)

    def __repr__(self) -> str:
        sets = f", {len(self.sets)} fields set" if self.sets else ""
        return (
            f"<Scenario {self.name!r} from {self.source}: {len(self.followers)} followers, "
            f"{self.steps} steps, seed {self.seed}{sets}>"
        )


def _scenario(spec: Union[Scenario, PathLike], steps: Optional[int] = None, seed: Optional[int] = None) -> Scenario:
    s = Scenario.load(spec)
    if steps is not None:
        s = s.set("steps", steps)
    if seed is not None:
        s = s.set("seed", seed)
    return s


# ------------------------------------------------------------------ results


class Result:
    """A run's record: from :func:`sim`, :meth:`Run.wait` or :func:`open`."""

    def __init__(self, native: "_native.Result") -> None:
        self._n = native
        self._trajectory = None
        self._svgs: Optional[Dict[str, str]] = None
        self._summary: Optional[Dict[str, Any]] = None

    @property
    def trajectory(self):
        """The trajectory as a pandas DataFrame with ``trajectory.csv``'s columns
        (``k, id, y0, dos, yt, ut, Phit, y, u, ubar, phi, dchi_hat, chi, et, e``);
        absent twin values are NaN. Built from column buffers, the same bits."""
        if self._trajectory is None:
            import numpy as np
            import pandas as pd

            # Writable arrays (a bytearray each), one copy of the record's bytes.
            columns = {name: np.frombuffer(bytearray(data), dtype=dtype) for name, data, dtype in self._n.columns()}
            self._trajectory = pd.DataFrame(columns, copy=False)
        return self._trajectory

    @property
    def summary(self) -> Dict[str, Any]:
        """``summary.json`` as a dict (empty for a folder still being written)."""
        if self._summary is None:
            text = self._n.summary_json()
            self._summary = json.loads(text) if text else {}
        return self._summary

    @property
    def events(self) -> List[Dict[str, Any]]:
        """``events.jsonl``: one dict per event (``step``, ``event``, …)."""
        return [json.loads(line) for line in self._n.events_jsonl().splitlines() if line]

    @property
    def bounds(self) -> Dict[str, Any]:
        """The tracking-error bounds after the transient: ``{"tl", "cpl", "transient"}``
        (``tl`` None without the twin layer); the rest is ``summary["metrics"]``."""
        m = self.summary.get("metrics") or {}
        tl = m.get("tl") or {}
        cpl = m.get("cpl") or {}
        return {"tl": tl.get("max_abs_after"), "cpl": cpl.get("max_abs_after"), "transient": m.get("transient")}

    @property
    def breakdown(self) -> Optional[str]:
        """Why the simulation broke down, if it did (of a folder: its summary's breakdown)."""
        why = self._n.breakdown()
        if why is None and self.folder is not None:
            b = self.summary.get("breakdown")
            why = (b if isinstance(b, str) else json.dumps(b)) if b else None
        return why

    @property
    def folder(self) -> Optional[pathlib.Path]:
        """The run folder it was read from (None for a simulation not saved)."""
        f = self._n.folder()
        return pathlib.Path(f) if f is not None else None

    @property
    def incomplete(self) -> bool:
        """Whether its folder is marked INCOMPLETE (still being written, or its run was killed)."""
        return self._n.incomplete()

    @property
    def scenario_toml(self) -> str:
        """The resolved scenario it ran (``scenario.toml``)."""
        return self._n.scenario_toml()

    def save(self, folder: PathLike, force: bool = False, figures: bool = True, **style: Any) -> pathlib.Path:
        """Writes the run folder ``twinlayer sim --out FOLDER`` writes; returns its path.

        The figures look as the command line's options make them: ``size``
        (width, height) in inches, ``font_size`` and ``line_width`` in points,
        ``dpi`` for the PNGs, ``legend`` ``"auto"``, ``"inside"``,
        ``"outside"`` or ``"off"`` — e.g. ``size=(3.5, 2.4), font_size=9``
        for one column of a paper. A size too small for the text raises
        :class:`ScenarioError` naming one that fits, before anything is written.
        """
        known = {"size", "font_size", "dpi", "line_width", "legend"}
        unknown = sorted(set(style) - known)
        if unknown:
            raise TypeError(f"save() has no option {unknown[0]!r}; the figures' are {', '.join(sorted(known))}")
        if style.get("size") is not None:
            style["size"] = (float(style["size"][0]), float(style["size"][1]))
        return pathlib.Path(self._n.save(os.fspath(folder), force=force, figures=figures, **style))

    def figures(self) -> Dict[str, str]:
        """The figures as SVG texts by name (``fig-tl``, ``fig-cpl``, …)."""
        if self._svgs is None:
            with tempfile.TemporaryDirectory(prefix="twinlayer-fig-") as tmp:
                self._svgs = dict(self._n.svg_figures(tmp))
        return self._svgs

    def _repr_html_(self) -> str:
        s = self.summary
        m = s.get("metrics") or {}
        rows = [
            ("scenario", s.get("scenario")),
            ("engine", f"{s.get('engine')} ({s.get('processes')} processes)"),
            ("steps", f"{s.get('last_step')} of {s.get('steps')} (seed {s.get('seed')})"),
            ("followers", s.get("followers")),
        ]
        for layer in ("tl", "cpl"):
            lm = m.get(layer)
            if lm:
                num = lambda v: "—" if v is None else f"{v:.4g}"  # noqa: E731
                rows.append(
                    (
                        f"{layer.upper()} bound (k ≥ {m.get('transient')})",
                        f"{num(lm.get('max_abs_after'))} (worst follower {lm.get('worst_follower')}, RMS {num(lm.get('rms'))})",
                    )
                )
        for c in (s.get("theorem_conditions") or {}).get("conditions", []):
            rows.append((f"{c.get('source')}: {c.get('condition')}", "holds" if c.get("holds") else "fails"))
        if self.breakdown:
            rows.append(("breakdown", self.breakdown))
        table = "".join(
            f"<tr><th style='text-align:left'>{html.escape(str(k))}</th><td style='text-align:left'>{html.escape(str(v))}</td></tr>"
            for k, v in rows
        )
        figs = "".join(f"<div>{svg}</div>" for svg in self.figures().values())
        return f"<table>{table}</table>{figs}"

    def __repr__(self) -> str:
        b = self.bounds
        where = f" in {self.folder}" if self.folder else ""
        return (
            f"<Result {self.summary.get('scenario', '?')!r}{where}: {len(self.trajectory)} rows, "
            f"bounds TL {b['tl']} CPL {b['cpl']}{', broke down' if self.breakdown else ''}>"
        )


def _check_callables(kind: str, given: Optional[Mapping[Any, Any]]) -> List[Tuple[Any, Any]]:
    items = list((given or {}).items())
    for key, f in items:
        if not callable(f):
            raise TypeError(f"{kind}[{key!r}] is {type(f).__name__}, not a function")
    return items


def _law_key(key: Any) -> Tuple[str, int]:
    """``("twin", 3)`` or ``"twin-3"``/``"agent-3"`` as (layer, follower)."""
    if isinstance(key, str) and "-" in key:
        layer, _, fid = key.partition("-")
        key = (layer, int(fid) if fid.isdigit() else fid)
    if not (isinstance(key, tuple) and len(key) == 2 and key[0] in ("twin", "agent") and isinstance(key[1], int)):
        raise ScenarioError(f"controllers: {key!r} is not (\"twin\" or \"agent\", follower id), e.g. (\"twin\", 3)")
    return key[0], key[1]


def sim(
    scenario: Union[Scenario, PathLike] = "paper",
    steps: Optional[int] = None,
    seed: Optional[int] = None,
    *,
    plants: Optional[Mapping[int, Model]] = None,
    twins: Optional[Mapping[int, Model]] = None,
    controllers: Optional[Mapping[Any, Law]] = None,
) -> Result:
    """Simulates ``scenario`` in this process (``twinlayer sim``).

    ``plants`` and ``twins`` replace follower ids' plant and twin model by
    Python functions ``f(y, u, k) -> float``; ``controllers`` replaces a
    layer's law of a follower, keyed ``("twin", id)`` or ``("agent", id)``, by
    ``f(err, err1, y, u, phi, k) -> float`` returning u(k) — the variables of
    an ``expr`` law (docs/algorithm.md), whose memory (``err1``) it has. A
    function with the formula of an expression gives the same bits. An
    exception in one ends the simulation and is raised here. A breakdown is a
    :class:`BreakdownWarning`; the steps before it are in the result.
    """
    s = _scenario(scenario, steps, seed)
    laws = []
    for key, f in _check_callables("controllers", controllers):
        layer, fid = _law_key(key)
        s = s.set(f"follower[id={fid}].{layer}_control", {"law": "expr", "expr": {"u": "u"}})
        laws.append((layer, fid, f))
    native = _native.simulate(
        s._n,
        plants=_check_callables("plants", plants),
        twins=_check_callables("twins", twins),
        laws=laws,
    )
    result = Result(native)
    if result.breakdown:
        warnings.warn(f"{s.name}: {result.breakdown}; the steps before it are kept", BreakdownWarning, stacklevel=2)
    return result


def open(folder: PathLike) -> Result:  # noqa: A001 - the package's verb for a run folder
    """The record in run folder ``folder``: finished, still being written, or left by a killed run."""
    return Result(_native.open_folder(os.fspath(folder)))


# ------------------------------------------------------------------ sweeps


def _axis(path: str, values: Any) -> str:
    if isinstance(values, str):
        return f"{path}={values}"  # a range `0.2:1.0:0.1` or a list as the CLI takes it
    if isinstance(values, range):
        values = list(values)
    if hasattr(values, "tolist"):
        values = values.tolist()
    if not isinstance(values, (list, tuple)) or not values:
        raise ScenarioError(f"vary[{path!r}]: a non-empty list of values, or a range text 'START:END:STEP'")
    return f"{path}=" + ",".join(_toml_value(v) for v in values)


def _progress(progress: Any) -> Optional[Callable[[int, int], None]]:
    if progress is False or progress is None:
        return None
    if callable(progress):
        return progress
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return None
    bar = tqdm(total=None, unit="run")

    def tell(done: int, total: int) -> None:
        if bar.total != total:
            bar.total = total
        bar.n = done
        bar.refresh()
        if done == total:
            bar.close()

    return tell


def sweep(
    scenario: Union[Scenario, PathLike],
    vary: Mapping[str, Any],
    *,
    seeds: Union[None, str, Iterable[int]] = None,
    jobs: Optional[int] = None,
    out: Optional[PathLike] = None,
    force: bool = False,
    figures: bool = False,
    progress: Any = True,
):
    """Runs ``scenario`` over the grid of ``vary`` (``{"twin_control.gamma": [0.2, 0.6],
    "attack.dos.period": "10:30:5"}``) and each seed; returns ``sweep.csv`` as a
    DataFrame (``df.attrs["folder"]`` is the sweep folder when ``out`` is given).

    ``seeds``: ``"1..5"`` or a list; ``jobs``: threads (default: the cores);
    ``progress``: a tqdm bar when tqdm is installed (True), False, or
    ``f(done, total)``. Without ``out`` the sweep folder is a temporary one,
    removed once read."""
    import pandas as pd

    s = Scenario.load(scenario)
    axes = [_axis(p, v) for p, v in vary.items()]
    if not axes:
        raise ScenarioError("vary: at least one field")
    if seeds is not None and not isinstance(seeds, str):
        seeds = ",".join(str(int(x)) for x in seeds)

    def go(folder: str) -> "pd.DataFrame":
        _native.sweep(s._n, axes, folder, seeds=seeds, jobs=jobs, force=force, figures=figures, progress=_progress(progress))
        df = pd.read_csv(os.path.join(folder, "sweep.csv"))
        if out is not None:
            df.attrs["folder"] = pathlib.Path(folder)
        return df

    if out is not None:
        return go(os.fspath(out))
    tmp = tempfile.mkdtemp(prefix="twinlayer-sweep-")
    try:
        df = go(os.path.join(tmp, "sweep"))
    except BaseException:
        # An interrupted sweep's runs done stay where its error says they are.
        if not os.path.exists(os.path.join(tmp, "sweep", "sweep.csv")):
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)
    return df


# ------------------------------------------------------------------ live runs


class Run:
    """A live multi-process run (:func:`run`, :func:`attach`): control it as
    ``twinlayer ctl`` does. Each command takes effect at a step boundary and
    returns the system's answer (``{"step", "effect", "warnings"}``); a refusal
    raises :class:`ScenarioError` with its reason."""

    def __init__(self, folder: PathLike, process: Optional[subprocess.Popen] = None) -> None:
        self.folder = pathlib.Path(folder)
        self.process = process
        #: The orchestrator's pid, when attached to a run started elsewhere.
        self.pid: Optional[int] = None

    # -- the control service
    def ctl(self, *args: Any, timeout: float = 5.0) -> Dict[str, Any]:
        """Any ``twinlayer ctl`` command: ``live.ctl("attack", "loss", "--links", "0->1", "--p", "0.5")``."""
        argv = ["--run", str(self.folder), "--timeout", str(timeout), *[str(a) for a in args]]
        return json.loads(_native.ctl(argv))

    def status(self) -> Dict[str, Any]:
        """Members (role, id, pid, incarnation, last step), step, rate, attacks, alarms, last events."""
        return self.ctl("status", "--json")

    def pause(self) -> Dict[str, Any]:
        return self.ctl("pause")

    def resume(self) -> Dict[str, Any]:
        return self.ctl("resume")

    def step(self, n: int = 1) -> Dict[str, Any]:
        """Compute ``n`` steps, then pause."""
        return self.ctl("step", n)

    def rate(self, hz: Optional[float]) -> Dict[str, Any]:
        """Pace at ``hz`` steps per second (None: as fast as it goes)."""
        return self.ctl("rate", "max" if hz is None else hz)

    def stop(self) -> Dict[str, Any]:
        """End the run at the next boundary; the record so far is written."""
        return self.ctl("stop")

    def kill(self, member: str) -> Dict[str, Any]:
        """SIGKILL a member's process (``"agent-2"``, ``"twin-1"``, ``"leader"``, ``"attacker"``)."""
        role, _, fid = member.partition("-")
        return self.ctl("kill", role, *([fid] if fid else []))

    def dos_start(self, links: Optional[Sequence[str]] = None, steps: Optional[int] = None) -> Dict[str, Any]:
        """DoS on every twin-layer link (or ``links`` like ``["0->1"]``), for ``steps`` or to the end."""
        args: List[Any] = ["dos", "start"]
        if links:
            args += ["--links", ",".join(links)]
        if steps is not None:
            args += ["--for", steps]
        return self.ctl(*args)

    def dos_stop(self) -> Dict[str, Any]:
        return self.ctl("dos", "stop")

    def aa_set(self, follower: int, signal: str, gain: Optional[str] = None) -> Dict[str, Any]:
        """Actuation attack χ = ``signal`` (in ``k`` and ``t``) on ``follower`` from the next step."""
        return self.ctl("aa", "set", follower, signal, *(["--gain", gain] if gain is not None else []))

    def aa_clear(self, follower: int) -> Dict[str, Any]:
        return self.ctl("aa", "clear", follower)

    def attack(self, kind: str, **options: Any) -> Dict[str, Any]:
        """An attack beyond the paper (``ctl attack KIND``): ``fdi``, ``replay``, ``delay``,
        ``loss``, ``sensor``, ``reference``, ``stop``; options as its flags
        (``links=["0->1"], value="v + 0.3", for_=200``)."""
        args: List[Any] = ["attack", kind]
        for key, value in options.items():
            flag = "--" + key.rstrip("_").replace("_", "-")
            if value is True:
                args.append(flag)
            elif value is not False and value is not None:
                args += [flag, ",".join(map(str, value)) if isinstance(value, (list, tuple)) else value]
        return self.ctl(*args)

    def add_follower(
        self,
        id: int,  # noqa: A002 - the CLI's name
        plant: str,
        *,
        twin: Optional[str] = None,
        hears: Sequence[int] = (),
        pinned: bool = False,
        y0: float = 0.0,
        twin_y0: float = 0.0,
    ) -> Dict[str, Any]:
        """Add a follower (its twin and agent processes are started) from the next step."""
        args: List[Any] = ["add", "follower", "--id", id, "--plant", plant, "--y0", y0, "--twin-y0", twin_y0]
        if twin is not None:
            args += ["--twin", twin]
        if hears:
            args += ["--hears", ",".join(map(str, hears))]
        if pinned:
            args.append("--pinned")
        return self.ctl(*args)

    # -- its end
    def running(self) -> bool:
        """Whether the run still answers."""
        if self.process is not None:
            return self.process.poll() is None
        if self.pid is not None:
            try:
                with builtins.open(f"/proc/{self.pid}/stat", "rb") as f:
                    stat = f.read()
            except OSError:
                return False
            # Ended but not yet reaped by its parent (a zombie) is ended.
            return stat[stat.rfind(b")") + 2 : stat.rfind(b")") + 3] != b"Z"
        try:
            self.status()
            return True
        except TwinlayerError:
            return False

    def wait(self, timeout: Optional[float] = None) -> Result:
        """Waits for the run's end (for ``timeout`` seconds at most) and returns its record."""
        if self.process is not None:
            try:
                code = self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                raise TwinlayerError(f"the run in {self.folder} is still going after {timeout} s") from None
            message = self._stderr()
            self._close()
            if code not in (0, 3, 4):
                raise TwinlayerError(f"twinlayer run exited with {code}: {message}")
            if code == 3:
                warnings.warn(f"the run broke down: {message[-2000:]}", BreakdownWarning, stacklevel=2)
            elif code == 4:
                warnings.warn(f"the run could not go on: {message[-2000:]}", FaultWarning, stacklevel=2)
        else:
            # Its orchestrator's end, not the end of its answers: the record is
            # written after the control service closes.
            until = None if timeout is None else time.monotonic() + timeout
            while self.running():
                if until is not None and time.monotonic() > until:
                    raise TwinlayerError(f"the run in {self.folder} is still going after {timeout} s")
                time.sleep(0.05)
        return open(self.folder)

    def _stderr(self) -> str:
        """What the orchestrator and its members wrote to stderr so far."""
        err = getattr(self, "_err", None)
        if err is None or err.closed:
            return ""
        err.seek(0)
        return err.read().decode(errors="replace").strip()

    def _close(self) -> None:
        err = getattr(self, "_err", None)
        if err is not None:
            err.close()

    def __enter__(self) -> "Run":
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.process is not None and self.process.poll() is None:
            try:
                self.stop()
            except TwinlayerError:
                pass
            try:
                self.process.wait(30)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._close()

    def __repr__(self) -> str:
        return f"<Run in {self.folder}{'' if self.running() else ' (ended)'}>"


def _python_members(members: Optional[Mapping[str, PathLike]]) -> List[str]:
    flags = []
    for member, spec in (members or {}).items():
        role, _, fid = (f"agent-{member}" if isinstance(member, int) else str(member)).partition("-")
        if role != "agent" or not fid.isdigit():
            raise ScenarioError(f"members: {member!r} is not agent-ID (a Python member is an agent whose plant is Python)")
        if not isinstance(spec, (str, os.PathLike)):
            raise TypeError(f"members[{member!r}] is a file FILE[:FUNCTION] (a path), not {type(spec).__name__}")
        flags += ["--python-plant", f"{fid}={os.fspath(spec)}"]
    return flags


def run(
    scenario: Union[Scenario, PathLike] = "paper",
    *,
    steps: Optional[int] = None,
    seed: Optional[int] = None,
    out: Optional[PathLike] = None,
    force: bool = False,
    window: Optional[int] = None,
    rate: Optional[float] = None,
    paused: bool = False,
    hosts: Optional[PathLike] = None,
    keys: Optional[PathLike] = None,
    members: Optional[Mapping[str, PathLike]] = None,
    figures: bool = True,
    args: Sequence[str] = (),
    ready_timeout: float = 60.0,
) -> Run:
    """Starts ``scenario`` as one OS process per member (``twinlayer run``) and
    returns a :class:`Run` once it answers control requests.

    ``members={"agent-2": "plant.py"}`` (or ``"plant.py:valve"``) runs that
    agent as a process of this package with the Python plant ``plant(y, u, k)``
    (restarted after a kill like any member). ``paused=True``: the clock waits
    before step 1 until :meth:`Run.resume` or :meth:`Run.step`, so attacks and
    kills set up first act at known steps. ``hosts``/``keys``: members on
    other hosts (docs/hosts.md). ``args``: more ``twinlayer run`` flags.
    The run folder is ``out`` (default ``runs/NAME-…`` as the CLI makes it)."""
    s = _scenario(scenario, steps, seed)
    python_members = _python_members(members)
    made = out is None
    if out is None:
        os.makedirs("runs", exist_ok=True)
        out = tempfile.mkdtemp(prefix=f"{s.name}-", dir="runs")
    folder = pathlib.Path(out).absolute()
    # The scenario through the orchestrator's stdin (its members' is /dev/null):
    # nothing is written but the run folder.
    argv = [sys.executable, "-m", "twinlayer", "--quiet", "run", "/dev/stdin", "--out", str(folder)]
    if force:
        argv.append("--force")
    if not figures:
        argv.append("--no-figures")
    if window is not None:
        argv += ["--window", str(window)]
    if rate is not None:
        argv += ["--rate", str(rate)]
    if paused:
        argv.append("--paused")
    if hosts is not None:
        argv += ["--hosts", os.fspath(hosts)]
    if keys is not None:
        argv += ["--keys", os.fspath(keys)]
    argv += python_members + [str(a) for a in args]
    err = tempfile.TemporaryFile()
    try:
        process = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err)
    except OSError:
        err.close()
        _remove_if_empty(folder, made)
        raise
    writer = threading.Thread(target=_write_all, args=(process.stdin, s.to_toml().encode()), daemon=True)
    writer.start()
    live = Run(folder, process)
    live._err = err  # type: ignore[attr-defined]
    until = time.monotonic() + ready_timeout
    while True:
        code = process.poll()
        if code in (0, 3):
            return live  # ended already (a short run): wait() gives its record
        if code is not None:
            message = live._stderr()
            live._close()
            _remove_if_empty(folder, made)
            raise TwinlayerError(f"twinlayer run exited with {code} before it answered: {message}")
        try:
            live.status()
            return live
        except TwinlayerError:  # not registered yet ("no such run"), or not serving yet
            if time.monotonic() > until:
                process.kill()
                process.wait()
                message = live._stderr()
                live._close()
                raise TwinlayerError(f"the run in {folder} did not answer within {ready_timeout} s: {message}") from None
            time.sleep(0.01)


def _remove_if_empty(folder: pathlib.Path, made: bool) -> None:
    if made:
        try:
            folder.rmdir()
        except OSError:
            pass


def _write_all(pipe: Any, data: bytes) -> None:
    try:
        with pipe:
            pipe.write(data)
    except OSError:
        pass


def attach(run: PathLike, timeout: float = 10.0) -> Run:
    """A :class:`Run` for a run started elsewhere (``twinlayer run`` in a
    terminal): its id, its folder's name or path, as ``ctl --run`` takes;
    waits up to ``timeout`` seconds for it to answer (one just started)."""
    live = Run(os.fspath(run))
    until = time.monotonic() + timeout
    while True:
        try:
            status = live.status()
            break
        except TwinlayerError:
            if time.monotonic() > until:
                raise
            time.sleep(0.01)
    folder = status.get("folder")
    if folder:
        live.folder = pathlib.Path(folder)
    live.pid = status.get("pid")
    return live
