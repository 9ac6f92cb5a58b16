"""The block contract, below every domain package and every engine (see :mod:`shoal.blocks.contract`).

Ports, state and the declaration of a block are in :mod:`shoal.blocks.ports`; one agent's
diagram (blocks, wires, the leader and the network channels, validated once) in
:mod:`shoal.blocks.diagram`.
"""

from shoal.blocks.contract import (
    Channel,
    CompiledBlock,
    Controller,
    ControlOutput,
    GraphLike,
    KernelRecord,
    KernelSpec,
    PlantSpec,
    RecordedBlock,
    channel_name,
    evaluate_block,
    kernel_record_of,
    plant_spec_of,
)
from shoal.blocks.diagram import AgentDiagram, Endpoint, NetworkChannel, Wire
from shoal.blocks.ports import (
    ANY_UNIT,
    STEP,
    BlockInfo,
    ChannelPort,
    Port,
    Signals,
    State,
    block_info_of,
    controller_info,
    kernel_spec_info,
)

__all__ = [
    "ANY_UNIT",
    "STEP",
    "AgentDiagram",
    "BlockInfo",
    "Channel",
    "ChannelPort",
    "CompiledBlock",
    "ControlOutput",
    "Controller",
    "Endpoint",
    "GraphLike",
    "KernelRecord",
    "KernelSpec",
    "NetworkChannel",
    "PlantSpec",
    "Port",
    "RecordedBlock",
    "Signals",
    "State",
    "Wire",
    "block_info_of",
    "channel_name",
    "controller_info",
    "evaluate_block",
    "kernel_record_of",
    "kernel_spec_info",
    "plant_spec_of",
]
