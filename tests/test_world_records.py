"""The world's blocks (currents, sensors, navigation filter, FDI observer, network) as the compiled engines read them.

Each block declares a :class:`~shoal.blocks.contract.KernelRecord` (feature and plain values);
the compiled on-board and network kernels read the record, never the class, and refuse a
block whose feature they do not implement, naming the block and the feature.  The table
arithmetic they share with the domain (:mod:`shoal.models.fdi`, :mod:`shoal.models.draws`,
:mod:`shoal.models.link_tables`) gives the domain functions' numbers to the bit.
"""

from __future__ import annotations

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from shoal.blocks.contract import KernelRecord, kernel_record_of
from shoal.diagnosis.observer import FdiParams
from shoal.environment.currents import (
    ConstantCurrent,
    ExpressionCurrent,
    GaussMarkovParams,
    ShearCurrent,
    sample_gauss_markov,
)
from shoal.errors import SimulationError
from shoal.graphs.graph import from_edges
from shoal.models import draws, link_tables
from shoal.network import LinkParams, NetworkParams, TopologyEntry, build_network
from shoal.sensing.ekf import EkfParams
from shoal.sensing.params import SensorSuite
from shoal.sensing.sensors import draw_sensor_noise
from shoal.sim.engines import scalar_network, scalar_onboard
from shoal.sim.onboard import CurrentSpec, EstimatorSpec, OnboardParams, SensingSpec

SRC = Path(__file__).resolve().parents[1] / "src" / "shoal"


def test_every_world_block_declares_its_feature_with_plain_values() -> None:
    cases = {
        ConstantCurrent(0.3, 0.5): ("current.constant", {"speed": 0.3, "direction": 0.5}),
        ShearCurrent(0.4, -0.01, 1.0): ("current.shear", {"surface_speed": 0.4, "shear": -0.01, "direction": 1.0}),
        ExpressionCurrent("0.1*x", "0"): ("current.expression", {"vx": "0.1*x", "vy": "0"}),
        LinkParams(loss=0.2, loss_model="gilbert-elliott"): ("link.gilbert-elliott", {"loss": 0.2}),
        NetworkParams(model="acoustic", broadcast_period=0.25): ("network.acoustic", {"broadcast_period": 0.25}),
        NetworkParams(): ("network.ideal", {"continuous": True}),
    }
    for block, (feature, some) in cases.items():
        rec = kernel_record_of(block)
        assert rec is not None and rec.feature == feature and rec.block == type(block).__name__
        assert {k: rec.values[k] for k in some} == some
    gm = kernel_record_of(GaussMarkovParams(mean_speed=0.3))
    assert gm is not None and gm.feature == "current.gauss_markov" and gm.values["mean"][0] == 0.3
    suite = kernel_record_of(SensorSuite())
    assert suite is not None and suite.feature == "sensors.suite"
    assert suite.values["dvl_sigma"] == SensorSuite().dvl.sigma_mps and suite.values["rate_hz"] == 0.5
    ekf = kernel_record_of(EkfParams())
    assert ekf is not None and ekf.feature == "navigation.ekf" and ekf.values["gated"] == (True, True, True, True)
    f = FdiParams(dt=0.1, gain=(1.0, 2.0, 0.5))
    fr = kernel_record_of(f)
    assert fr is not None and fr.feature == "fdi.observer"
    np.testing.assert_array_equal(fr.values["tustin_a"], f.tustin[0])
    assert fr.values["beta"] == f.beta and fr.values["confirm_steps"] == f.confirm_steps
    link = kernel_record_of(LinkParams(loss=0.2, loss_model="gilbert-elliott", burst_length=4.0))
    assert (
        link is not None
        and (link.values["p_gb"], link.values["p_bg"]) == LinkParams(loss=0.2, burst_length=4.0).gilbert_elliott()
    )
    lossy = kernel_record_of(LinkParams(loss=1.0))  # Bernoulli: no Gilbert-Elliott chain (and no division by 1 - loss)
    assert lossy is not None and (lossy.values["p_gb"], lossy.values["p_bg"]) == (0.0, 1.0)


class _TidalCurrent:
    """A current whose record declares a feature no compiled kernel implements."""

    def velocity(self, t: object, x: object, y: object, z: object = 0.0) -> tuple[object, object]:
        raise AssertionError("the engine must not call the block")

    def kernel_record(self) -> KernelRecord:
        return KernelRecord("TidalCurrent", "current.tidal", {})


def test_the_onboard_kernel_refuses_a_block_by_its_feature_naming_block_and_feature() -> None:
    expr = OnboardParams(current=CurrentSpec(field=ExpressionCurrent("0.2", "0")))
    why = scalar_onboard.unsupported_reason(expr)
    assert why is not None
    assert "block ExpressionCurrent declares feature current.expression, which the compiled kernel does not implement" in why
    assert "current.model = 'expression'" in why
    tidal = OnboardParams(current=CurrentSpec(field=_TidalCurrent()))  # type: ignore[arg-type]
    assert "block TidalCurrent declares feature current.tidal, which the compiled kernel does not implement" in str(
        scalar_onboard.unsupported_reason(tidal)
    )

    class Bare:
        def velocity(self, t: object, x: object, y: object, z: object = 0.0) -> tuple[object, object]:
            return 0.0, 0.0

    bare = OnboardParams(current=CurrentSpec(field=Bare()))  # type: ignore[arg-type]
    assert "block Bare declares no current feature" in str(scalar_onboard.unsupported_reason(bare))
    ok = OnboardParams(
        current=CurrentSpec(gauss_markov=GaussMarkovParams()),
        sensing=SensingSpec(SensorSuite(), EkfParams()),
        estimator=EstimatorSpec(fdi=FdiParams(dt=0.1)),
    )
    assert scalar_onboard.unsupported_reason(ok) is None
    for current in (ConstantCurrent(0.2), ShearCurrent(0.3, 0.01)):
        assert scalar_onboard.unsupported_reason(OnboardParams(current=CurrentSpec(field=current))) is None
    with pytest.raises(SimulationError, match=r"TidalCurrent declares feature current\.tidal"):
        scalar_onboard.onboard_tables(tidal, None, None, np.zeros((2, 9)), 0.01, 10, 4, 0.0)


def test_the_network_kernel_refuses_a_network_or_link_feature_it_does_not_implement() -> None:
    assert scalar_network.unsupported_reason(None) is None
    assert scalar_network.unsupported_reason(NetworkParams(model="acoustic", default=LinkParams(delay=1.0))) is None

    @dataclasses.dataclass(frozen=True)
    class Optical:
        def kernel_record(self) -> KernelRecord:
            return KernelRecord("OpticalNetwork", "network.optical", {})

    assert scalar_network.unsupported_reason(Optical()) == (
        "block OpticalNetwork declares feature network.optical, which the compiled kernel does not implement"
    )

    @dataclasses.dataclass(frozen=True)
    class Fading(NetworkParams):
        def kernel_record(self) -> KernelRecord:
            rec = super().kernel_record()
            link = KernelRecord("FadingLink", "link.rayleigh", {})
            return dataclasses.replace(rec, values={**rec.values, "default": link})

    assert "block FadingLink declares feature link.rayleigh" in str(scalar_network.unsupported_reason(Fading()))
    with pytest.raises(SimulationError, match=r"network\.optical"):
        scalar_network.network_tables(Optical(), [], 0.01, 0.0)


def test_the_link_tables_are_the_numpy_networks_and_the_kernels() -> None:
    g = from_edges(4, [(1, 2), (2, 3), (3, 4), (4, 1)], [1])
    params = NetworkParams(
        model="acoustic",
        default=LinkParams(sound_speed=1500.0, range=800.0, range_reliable=100.0, loss_model="range", loss=0.1),
        overrides=(((2, 3), LinkParams(delay=2.0, jitter=0.3, quantization_bits=8)),),
        topology=(TopologyEntry(5.0, ((0, 1, 0, 0), (0, 0, 1, 0), (0, 0, 0, 1), (1, 0, 0, 0)), (0, 1, 0, 0)),),
        tdma_slot=1.0,
    )
    net = build_network(params, g, 0.01, 3)
    rec = kernel_record_of(params)
    assert rec is not None
    tabs = link_tables.link_tables(rec.values, g.adjacency, g.pinning, 0.01)
    for f in dataclasses.fields(tabs):
        a, b = getattr(tabs, f.name), getattr(net, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
    assert (tabs.capacity, tabs.history, tabs.fixed_delays) == (net.capacity, net.history, None)
    np.testing.assert_array_equal(link_tables.first_send(0.0, tabs.slot_of, 1.0), net._first_send(0.0))
    assert link_tables.send_interval(tabs.slot_of, 1.0, 0.0) == net._interval() == 5.0
    packed = scalar_network.network_tables(params, [g, g], 0.01, 0.0)
    assert packed.n_channels == 2 and packed.continuous is False
    assert int(packed.arrays[3][1, 0]) == net.n_links  # cI: the links of the second channel


def test_the_seeded_draws_in_models_are_the_domains() -> None:
    p = GaussMarkovParams(speed_mu=0.01, direction_mu=0.0)
    s = sample_gauss_markov(p, 5, 0.1, 200)
    out = draws.gauss_markov_series(*p.as_arrays(), 5, 0.1, 200)
    np.testing.assert_array_equal(out[:, 0], s.speed)
    np.testing.assert_array_equal(out[:, 1], s.direction)
    d = draw_sensor_noise(3, 50, 4)
    normal, uniform = draws.sensor_noise(3, 50, 4)
    np.testing.assert_array_equal(normal, d.normal)
    np.testing.assert_array_equal(uniform, d.uniform)


@pytest.mark.parametrize("module", ["scalar_onboard.py", "scalar_network.py"])
def test_the_world_kernels_import_no_domain_package(module: str) -> None:
    allowed = ("shoal.models", "shoal.graphs", "shoal.math", "shoal.blocks", "shoal.errors", "shoal.sim.engines")
    tree = ast.parse((SRC / "sim" / "engines" / module).read_text())
    runtime = [n for n in tree.body if not (isinstance(n, ast.If) and "TYPE_CHECKING" in ast.unparse(n.test))]
    names = {n.module for top in runtime for n in ast.walk(top) if isinstance(n, ast.ImportFrom) and n.module}
    names |= {a.name for top in runtime for n in ast.walk(top) if isinstance(n, ast.Import) for a in n.names}
    shoal = {m for m in names if m.startswith("shoal")}
    assert shoal and all(m.startswith(allowed) for m in shoal), sorted(m for m in shoal if not m.startswith(allowed))
