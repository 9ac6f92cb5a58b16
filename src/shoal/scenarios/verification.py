"""Verification scenarios: small systems with a known answer that check a block against theory.

They are bundled under ``verify/`` (``shoal list`` shows them) and run by
``shoal tolerance verify/NAME --vary ...``.  Today's kind is ``first-order-consensus``:
leaderless consensus ``x_i' = -sum_j a_ij (x_i - x_j)`` through the network block, whose
stability limits under a uniform delay and under sampling are known in closed form
(:mod:`shoal.network.theory`).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from importlib import resources
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shoal.errors import ScenarioError
from shoal.network.params import NetworkParams
from shoal.scenarios.network_section import NetworkSection, network_params
from shoal.scenarios.validation import validation_to_error

FloatArray = NDArray[np.float64]

CHECKS_PACKAGE = "shoal.scenarios.checks"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CheckInfo(_Strict):
    """[scenario] of a verification scenario."""

    name: str
    title: str = ""
    description: str = ""


class CheckModel(_Strict):
    """[model]: which system is integrated."""

    kind: Literal["first-order-consensus"] = "first-order-consensus"


class CheckGraph(_Strict):
    """[graph]: a named undirected shape of n agents or an edge list (no leader)."""

    shape: Literal["ring", "path", "star", "complete"] | None = "ring"
    n: int = Field(6, ge=2, le=1000)
    edges: list[list[int]] | None = None
    weight: float = Field(1.0, gt=0)

    @model_validator(mode="after")
    def _one(self) -> CheckGraph:
        if self.edges is not None and self.shape not in (None, "ring"):
            raise ValueError("give shape or edges, not both")
        return self


class CheckSimulation(_Strict):
    """[simulation]: run length and rk4 step."""

    t_final: float = Field(60.0, gt=0)
    dt: float = Field(0.01, gt=0)


class CheckInitial(_Strict):
    """[initial]: the seed of the random initial values."""

    seed: int = Field(0, ge=0)


class CheckTolerance(_Strict):
    """[tolerance]: the search brackets and the bisection's relative tolerance."""

    comm_delay: tuple[float, float] = (0.05, 2.0)
    broadcast_period: tuple[float, float] = (0.05, 2.0)
    relative_tolerance: float = Field(0.002, gt=0, lt=0.5)


class CheckSpec(_Strict):
    """A verification scenario."""

    scenario: CheckInfo
    model: CheckModel = Field(default_factory=CheckModel)
    graph: CheckGraph = Field(default_factory=CheckGraph)
    network: NetworkSection = Field(default_factory=lambda: NetworkSection(model="acoustic", delay_self=True))
    simulation: CheckSimulation = Field(default_factory=CheckSimulation)
    initial: CheckInitial = Field(default_factory=CheckInitial)
    tolerance: CheckTolerance = Field(default_factory=CheckTolerance)


@dataclass(frozen=True)
class LoadedCheck:
    """A validated verification scenario with its built graph and network."""

    source: str
    raw: dict[str, Any]
    spec: CheckSpec
    adjacency: FloatArray
    network: NetworkParams

    @property
    def name(self) -> str:
        """Scenario name."""
        return self.spec.scenario.name

    @property
    def laplacian(self) -> FloatArray:
        """L = D - A."""
        return np.diag(self.adjacency.sum(axis=1)) - self.adjacency


def verification_names() -> list[str]:
    """Names of the bundled verification scenarios, e.g. ``verify/consensus-delay``."""
    root = resources.files(CHECKS_PACKAGE)
    out: list[str] = []
    for group in sorted(root.iterdir(), key=lambda p: p.name):
        if group.is_dir() and not group.name.startswith("_"):
            out.extend(
                f"{group.name}/{f.name[:-5]}" for f in sorted(group.iterdir(), key=lambda p: p.name) if f.name.endswith(".toml")
            )
    return out


def is_verification(source: str) -> bool:
    """True for a bundled verification name or a file whose ``[model]`` is a verification kind."""
    if source in verification_names():
        return True
    from pathlib import Path

    path = Path(source)
    if path.suffix == ".toml" and path.is_file():
        import tomllib

        try:
            data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
        except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError, RecursionError, ValueError):
            return False
        model = data.get("model")
        return isinstance(model, dict) and model.get("kind") == "first-order-consensus"
    return False


def _adjacency(g: CheckGraph, source: str) -> FloatArray:
    if g.edges is not None:
        n = max((max(e) for e in g.edges), default=g.n)
        A = np.zeros((n, n))
        for k, e in enumerate(g.edges):
            if len(e) != 2 or not all(1 <= a <= n for a in e) or e[0] == e[1]:
                raise ScenarioError(
                    f"must be [from, to] with agents 1..{n}, no self loop; got {e!r}", source=source, key=f"graph.edges[{k}]"
                )
            A[e[1] - 1, e[0] - 1] = A[e[0] - 1, e[1] - 1] = g.weight
        return A
    n = g.n
    A = np.zeros((n, n))
    if g.shape == "ring":
        for i in range(n):
            A[i, (i + 1) % n] = A[(i + 1) % n, i] = g.weight
    elif g.shape == "path":
        for i in range(n - 1):
            A[i, i + 1] = A[i + 1, i] = g.weight
    elif g.shape == "star":
        A[0, 1:] = A[1:, 0] = g.weight
    else:
        A[:] = g.weight
        np.fill_diagonal(A, 0.0)
    return A


def load_check_raw(raw: dict[str, Any], source: str) -> LoadedCheck:
    """Validate a parsed verification scenario."""
    try:
        spec = CheckSpec.model_validate(raw)
    except ValidationError as exc:
        raise validation_to_error(exc, source, "", CheckSpec) from None
    A = _adjacency(spec.graph, source)
    net = network_params(spec.network, A.shape[0], source=source)
    return LoadedCheck(source, copy.deepcopy(raw), spec, A, net)


def load_check(source: str, overrides: dict[str, Any] | None = None) -> LoadedCheck:
    """Load a bundled (``verify/NAME``) or file verification scenario, with dotted overrides."""
    from pathlib import Path

    from shoal.scenarios.loader import parse_toml, read_file_text, set_dotted, suggest_scenario

    if source in verification_names():
        group, _, name = source.partition("/")
        text = resources.files(CHECKS_PACKAGE).joinpath(group, f"{name}.toml").read_text(encoding="utf-8-sig")
    elif not Path(source).is_file():
        raise ScenarioError(
            f"no such verification scenario{suggest_scenario(source)}; give a .toml path or a bundled name (see `shoal list`)",
            source=source,
        )
    else:
        text = read_file_text(Path(source), source)
    raw = parse_toml(text, source)
    for key, value in (overrides or {}).items():
        set_dotted(raw, key, value, source=source, where=key)
    return load_check_raw(raw, source)
