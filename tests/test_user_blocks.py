"""User controllers named by a scenario file (``[[schemes]] block = "FILE.py:Class"``, docs/blocks.md).

A file block run from a scenario equals the same class run from Python; the compiled engine
runs it in a fresh process (``shoal run``), equal to numpy to 1e-9; every bad ``block`` or
``params`` is one line naming the key, exit 2; a scenario without ``block`` imports nothing.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import shoal
from shoal.cli.main import app
from shoal.errors import ScenarioError
from shoal.scenarios.data.examples.pd_tracking import PDTracking
from shoal.scenarios.loader import load_scenario
from shoal.scenarios.user_blocks import MODULE_PREFIX
from shoal.sim import simulate
from shoal.sim.engines import codegen

runner = CliRunner()
BLOCK_SOURCE = resources.files("shoal.scenarios.data.examples").joinpath("pd_tracking.py").read_text(encoding="utf-8")

SCENARIO = """
[scenario]
name = "user-block-test"
description = "a block from a file"

[simulation]
t_final = {t_final}
dt = 0.01
engine = "{engine}"

[metrics]
steady_window = 0.25

[fleet]
vehicles = ["thesis-model-1", "thesis-model-2", "cybership2"]
initial_eta = [[0.3, 1.0, 1.0], [0.4, 1.2, 0.5], [0.3, 0.1, 1.0]]

[uncertainty]
model = "none"

[graph]
edges = [[1, 2], [2, 3]]
pinned = [1]

[formation]
shape = "polygon"
radius = 2.0

[reference]
x = "3*sin(t/8)"
y = "t/3"
psi = "pi/6"

[[schemes]]
{scheme}
"""
BLOCK = 'id = "pd"\nblock = "my_block.py:PDTracking"\nparams = { kp = 1.5, kd = 2.5 }'


def _write(folder: Path, scheme: str = BLOCK, engine: str = "numpy", t_final: float = 2.0, source: str = BLOCK_SOURCE) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "my_block.py").write_text(source, encoding="utf-8")
    path = folder / "scenario.toml"
    path.write_text(SCENARIO.format(scheme=scheme, engine=engine, t_final=t_final), encoding="utf-8")
    return path


def test_file_block_from_a_scenario_equals_the_class_from_python(tmp_path: Path) -> None:
    path = _write(tmp_path / "s")
    problem = shoal.load(path).problem(scheme="pd")
    ctrl = problem.controller
    assert type(ctrl).__name__ == "PDTracking" and type(ctrl).__module__.startswith(MODULE_PREFIX)
    assert (ctrl.kp, ctrl.kd, ctrl.scheme) == (1.5, 2.5, "pd")  # params, and the entry's id for its scheme field
    assert type(ctrl).__module__ in sys.modules  # importable by name (the generated kernel imports it so)
    mine = PDTracking(problem.plant.fleet, np.asarray(problem.sigma), kp=1.5, kd=2.5, scheme="pd")
    from_file = simulate(problem, engine="numpy")
    from_python = simulate(dataclasses.replace(problem, controller=mine), engine="numpy")
    assert from_file.status == from_python.status == "ok"
    assert np.array_equal(from_file.eta, from_python.eta) and np.array_equal(from_file.tau, from_python.tau)
    assert np.abs(from_file.tau).max() > 0


def test_same_file_same_module_edited_file_new_module(tmp_path: Path) -> None:
    path = _write(tmp_path / "s")
    a = type(shoal.load(path).problem(scheme="pd").controller)
    b = type(shoal.load(path).problem(scheme="pd").controller)
    assert a is b  # imported once per process
    _write(tmp_path / "s", source=BLOCK_SOURCE + "\n# edited\n")
    c = type(shoal.load(path).problem(scheme="pd").controller)
    assert c is not a and c.__module__ != a.__module__


def test_module_block_and_context_fields(tmp_path: Path) -> None:
    scheme = 'id = "pd2"\nlabel = "PD"\nblock = "shoal.scenarios.data.examples.pd_tracking:PDTracking"'
    path = _write(tmp_path / "s", scheme=scheme)
    ctrl = shoal.load(path).problem(scheme="pd2").controller
    assert isinstance(ctrl, PDTracking) and (ctrl.kp, ctrl.kd) == (1.0, 2.0)  # the class's defaults
    assert ctrl.fleet.n_agents == 3 and ctrl.sigma.shape == (3, 3)


def test_bundled_example_runs(tmp_path: Path) -> None:
    res = runner.invoke(
        app,
        [
            "run",
            "examples/user-block",
            "--out",
            str(tmp_path / "o"),
            "-q",
            "--no-figures",
            "--no-report",
            "--set",
            "simulation.t_final=1.0",
            "--set",
            "metrics.steady_window=0.25",
            "--set",
            "simulation.engine='numpy'",
        ],
    )
    assert res.exit_code == 0, res.output
    runs = (tmp_path / "o" / "runs.csv").read_text()
    assert ",pd,PD tracking (pd_tracking.py),ok," in runs


def test_compiled_engine_runs_the_file_block_in_a_fresh_process(tmp_path: Path) -> None:
    """``shoal run`` in a new process: the generated kernel imports the file block by its module name."""
    kernels = tmp_path / "kernels"
    env = {**os.environ, codegen.KERNEL_DIR_ENV: str(kernels)}
    out = {}
    for engine in ("numba", "numpy"):
        path = _write(tmp_path / engine, engine=engine, t_final=5.0)
        done = subprocess.run(
            [
                sys.executable,
                "-c",
                "from shoal.cli.main import run; run()",
                "run",
                str(path),
                "--out",
                str(tmp_path / f"out-{engine}"),
                "-q",
                "--no-figures",
                "--no-report",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=600,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stdout + done.stderr
        out[engine] = tmp_path / f"out-{engine}" / "timeseries.nc"
    assert list(kernels.glob("shoal_block_pd_step_*.py"))  # the generated kernel of the block ran
    import xarray as xr

    with xr.open_dataset(out["numba"], engine="scipy") as fast, xr.open_dataset(out["numpy"], engine="scipy") as ref:
        for name in ("eta", "nu", "tau"):
            x, y = fast[name].values, ref[name].values
            assert x.shape == y.shape and np.max(np.abs(x - y) / (1.0 + np.abs(y))) <= 1e-9, name


BAD = [
    ("missing-file", 'id = "pd"\nblock = "nope.py:PDTracking"', "schemes[0].block", "no such block file"),
    ("missing-module", 'id = "pd"\nblock = "no_such_pkg_xyz.laws:PD"', "schemes[0].block", "ModuleNotFoundError"),
    ("import-fails", 'id = "pd"\nblock = "broken.py:PD"', "schemes[0].block", "ZeroDivisionError: division by zero"),
    ("missing-class", 'id = "pd"\nblock = "my_block.py:PDTrack"', "schemes[0].block", "PDParams, PDTracking"),
    ("not-a-controller", 'id = "pd"\nblock = "my_block.py:PDParams"', "schemes[0].block", "not a controller"),
    ("bad-form", 'id = "pd"\nblock = "my_block.py"', "schemes[0].block", "FILE.py:Class"),
    ("unknown-param", f"{BLOCK[:-2]}, kq = 1 }}", "schemes[0].params.kq", "its parameters are kp, kd, n_states"),
    (
        "context-param",
        'id = "pd"\nblock = "my_block.py:PDTracking"\nparams = { sigma = 1 }',
        "schemes[0].params.sigma",
        "filled from the scenario",
    ),
    ("missing-param", 'id = "pd"\nblock = "needs.py:Needs"', "schemes[0].params.gain", "give it in params"),
    ("raises-at-t0", 'id = "pd"\nblock = "my_block.py:PDTracking"\nparams = { kp = "x" }', "schemes[0].block", "TypeError"),
    ("builtin-id", 'id = "semi_desired"\nblock = "my_block.py:PDTracking"', "schemes[0].id", "built-in scheme"),
    ("bad-id", 'id = "p d"\nblock = "my_block.py:PDTracking"', "schemes[0].id", "must start with a letter"),
    ("params-without-block", 'id = "semi_desired"\nparams = { kp = 1 }', "schemes[0]", "add block"),
    ("controller-on-block", f"{BLOCK}\ncontroller = {{ lambda1 = 2.0 }}", "schemes[0]", "params"),
    ("ftc", f"{BLOCK}\nftc = {{ enabled = true }}", "schemes[0]", "needs a built-in DSC scheme"),
]


NEEDS = """
from dataclasses import dataclass


@dataclass(frozen=True)
class Needs:
    fleet: object
    gain: float
    scheme: str = "needs"
    n_states: int = 0

    def initial_state(self, eta0, nu0, lp, lv):
        raise NotImplementedError

    def control(self, eta, nu, xc, lp, lv, la, t=0.0):
        raise NotImplementedError
"""


@pytest.mark.parametrize(("name", "scheme", "key", "fragment"), BAD, ids=[b[0] for b in BAD])
def test_bad_block_is_one_line_naming_the_key(tmp_path: Path, name: str, scheme: str, key: str, fragment: str) -> None:
    path = _write(tmp_path / "s", scheme=scheme)
    (path.parent / "broken.py").write_text("x = 1 / 0\n", encoding="utf-8")
    (path.parent / "needs.py").write_text(NEEDS, encoding="utf-8")
    res = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "o"), "-q", "--no-figures", "--no-report"])
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in res.output, res.output
    assert f"{key}:" in lines[0] and fragment in lines[0], lines[0]


def test_failed_import_leaves_no_module(tmp_path: Path) -> None:
    path = _write(tmp_path / "s", scheme='id = "pd"\nblock = "broken.py:PD"')
    (path.parent / "broken.py").write_text("x = 1 / 0\n", encoding="utf-8")
    before = {m for m in sys.modules if m.startswith(MODULE_PREFIX)}
    with pytest.raises(ScenarioError):
        load_scenario(path)
    assert {m for m in sys.modules if m.startswith(MODULE_PREFIX)} == before
    assert "broken" not in sys.modules


def test_a_scenario_without_block_imports_no_user_code(tmp_path: Path) -> None:
    """A .py file next to a scenario is never imported unless a block key names it."""
    marker = tmp_path / "imported"
    path = _write(tmp_path / "s", scheme='id = "semi_desired"')
    (path.parent / "my_block.py").write_text(f"open({str(marker)!r}, 'w').close()\n", encoding="utf-8")
    code = (
        "import sys; from shoal.scenarios.loader import load_scenario; from shoal.study.runner import all_runs; "
        f"all_runs(load_scenario(sys.argv[1])); print(any(m.startswith({MODULE_PREFIX!r}) for m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.strip() == "False" and not marker.exists()
    # and the same file named by a block is imported (the marker proves the check above can fail)
    _write(tmp_path / "t", scheme=BLOCK)
    (tmp_path / "t" / "my_block.py").write_text(BLOCK_SOURCE + f"\nopen({str(marker)!r}, 'w').close()\n", encoding="utf-8")
    load_scenario(tmp_path / "t" / "scenario.toml")
    assert marker.exists()


def test_relative_block_path_survives_a_new_origin(tmp_path: Path) -> None:
    """Sweeps and tolerance studies validate the read mapping under another origin: the file is resolved at read time."""
    from shoal.scenarios.loader import load_raw, read_raw

    raw, _ = read_raw(_write(tmp_path / "s"))
    assert Path(raw["schemes"][0]["block"].rpartition(":")[0]).is_absolute()
    loaded = load_raw(raw, "tolerance")
    assert loaded.spec.schemes[0].block is not None


def test_sweep_and_tolerance_run_a_file_block(tmp_path: Path) -> None:
    """Both validate the read scenario again under another origin (a sweep task, ``"tolerance"``)."""
    from shoal.scenarios.loader import read_raw
    from shoal.study.comm_tolerance import scheme_comm_tolerance

    path = _write(tmp_path / "s", t_final=1.0)
    store = tmp_path / "store"
    res = runner.invoke(app, ["sweep", str(path), "--grid", "simulation.t_final=1.0,1.5", "--out", str(store), "-q"])
    assert res.exit_code == 0 and "per case and scheme: 2 ok" in res.output, res.output
    raw, _ = read_raw(path)
    rows = scheme_comm_tolerance(raw, "packet_loss", hi=0.5, grid=2, bound=100.0)
    assert [r.condition for r in rows] == ["pd"] and rows[0].runs == 2 and rows[0].boundary == pytest.approx(0.5)
