"""The block contract, below every domain package and every engine (see :mod:`shoal.blocks.contract`)."""

from shoal.blocks.contract import (
    Channel,
    CompiledBlock,
    Controller,
    ControlOutput,
    GraphLike,
    KernelSpec,
    channel_name,
    evaluate_block,
)

__all__ = [
    "Channel",
    "CompiledBlock",
    "ControlOutput",
    "Controller",
    "GraphLike",
    "KernelSpec",
    "channel_name",
    "evaluate_block",
]
