"""The block contract, below every domain package and every engine (see :mod:`shoal.blocks.contract`)."""

from shoal.blocks.contract import (
    Channel,
    CompiledBlock,
    Controller,
    ControlOutput,
    GraphLike,
    KernelRecord,
    KernelSpec,
    RecordedBlock,
    channel_name,
    declared_record,
    evaluate_block,
    kernel_record_of,
)

__all__ = [
    "Channel",
    "CompiledBlock",
    "ControlOutput",
    "Controller",
    "GraphLike",
    "KernelRecord",
    "KernelSpec",
    "RecordedBlock",
    "channel_name",
    "declared_record",
    "evaluate_block",
    "kernel_record_of",
]
