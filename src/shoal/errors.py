"""Exception types raised by shoal.

Every exception derives from a built-in so that callers can catch it with the
usual ``except ValueError`` idiom; the message always names the offending
input and says how to fix it.
"""

from __future__ import annotations


class ShoalError(Exception):
    """Base class of every error shoal raises on purpose."""


class ScenarioError(ShoalError, ValueError):
    """A scenario file or scenario value is malformed.

    Parameters
    ----------
    message
        What is wrong and how to fix it.
    source
        The file (or other origin) the value came from, if known.
    key
        Dotted path of the offending key, e.g. ``graph.edges[3]``.
    """

    def __init__(self, message: str, *, source: str | None = None, key: str | None = None) -> None:
        self.source = source
        self.key = key
        self.reason = message
        prefix = ""
        if source:
            prefix += f"{source}: "
        if key:
            prefix += f"{key}: "
        super().__init__(prefix + message)


class GraphError(ShoalError, ValueError):
    """A communication graph is invalid (size, weights, reachability)."""


class ModelError(ShoalError, ValueError):
    """A vehicle model or parameter set is physically invalid."""


class ExpressionError(ShoalError, ValueError):
    """A user expression (reference trajectory, uncertainty) cannot be parsed safely."""


class SimulationError(ShoalError, RuntimeError):
    """A simulation could not be carried out (bad initial state, solver failure)."""


class DiagramError(ShoalError, ValueError):
    """A block diagram is mis-wired or a block's declaration is invalid (:mod:`shoal.blocks.diagram`).

    Parameters
    ----------
    message
        One line naming the block and port and how to fix it.
    block, port
        The offending block and port (``None`` when the error is not about one port).
    """

    def __init__(self, message: str, *, block: str | None = None, port: str | None = None) -> None:
        self.block = block
        self.port = port
        super().__init__(message)
