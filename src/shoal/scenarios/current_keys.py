"""The keys that the current tables of scenarios share: ``[current]`` and ``[open_loop.current]``.

* :class:`GaussMarkovKeys` -- the optional speed and direction keys of a Gauss-Markov current, named
  as the fields of :class:`~shoal.environment.currents.GaussMarkovSpeedDirection` (unset: its defaults);
* :func:`refuse_other_keys` -- the one-line refusal of a key the table's ``model`` does not take.

A section puts :class:`GaussMarkovKeys` *before* the base that holds its first keys
(``class Section(GaussMarkovKeys, _FirstKeys)``): pydantic orders the fields of the bases from the
last base to the first, so the table's keys keep their order (the order of its error messages and
of the resolved scenario written with a run).
"""

from __future__ import annotations

from collections.abc import Iterable

from pydantic import BaseModel, ConfigDict

from shoal.errors import ScenarioError

__all__ = ["GaussMarkovKeys", "refuse_other_keys"]


class GaussMarkovKeys(BaseModel):
    """The speed and direction keys of a ``gauss_markov`` current (m/s, rad, 1/s), each optional."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    mean_speed: float | None = None
    speed_sigma: float | None = None
    speed_mu: float | None = None
    speed_min: float | None = None
    speed_max: float | None = None
    mean_direction: float | None = None
    direction_sigma: float | None = None
    direction_mu: float | None = None
    direction_min: float | None = None
    direction_max: float | None = None


def refuse_other_keys(given: Iterable[str], model: str, allowed: tuple[str, ...], table: str, source: str) -> None:
    """Refuse the first of the keys ``given`` that ``model`` does not take (a :class:`ScenarioError` naming
    ``table.key`` and listing the ``allowed`` keys).

    Examples
    --------
    >>> refuse_other_keys(["speed"], "constant", ("speed", "direction"), "current", "x.toml")
    >>> refuse_other_keys(["shear"], "constant", ("speed", "direction"), "current", "x.toml")
    Traceback (most recent call last):
    ...
    shoal.errors.ScenarioError: x.toml: current.shear: is not a key of model = 'constant'; it takes speed, direction
    """
    for k in given:
        if k not in allowed:
            raise ScenarioError(f"is not a key of model = {model!r}; it takes {', '.join(allowed)}", source=source,
                                key=f"{table}.{k}")  # fmt: skip
