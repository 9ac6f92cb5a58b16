"""The learning task's blocks in the agent diagram: the action, the residual sum, the observation and the reward.

:func:`task_diagram` is the scenario's agent diagram (:func:`shoal.scenarios.diagram.agent_diagram`)
with the task's blocks wired in, so ``shoal.rl.task_diagram(task).to_text()`` shows where the
learnt force enters and what the observation and reward read.  The blocks are declarations: the
observation and reward are computed in numpy by :class:`shoal.rl.fleets.Fleets`, not in the kernel.
"""

from __future__ import annotations

from dataclasses import replace

from shoal.blocks.diagram import AgentDiagram
from shoal.blocks.ports import ANY_UNIT, STEP, BlockInfo, Port
from shoal.errors import ShoalError
from shoal.rl.task import AnyTask, Task
from shoal.scenarios.diagram import agent_diagram, problem_signals

__all__ = ["task_diagram"]


def _command_wire(d: AgentDiagram) -> tuple[str, str]:
    """(source, destination) of the wire that carries the controllers' command to the actuators or the vehicle."""
    for target in ("tau_cmd", "tau"):
        for w in d.wires:
            blk = d.block(w.dst.block)
            if w.dst.port == target and blk.kind in ("actuators", "vehicle") and d.block(w.src.block).kind in ("law", "ftc"):
                return str(w.src), str(w.dst)
    for w in d.wires:  # a known current's feed-forward, the last stage of the command
        if w.src.block == "CurrentFeedForward":
            return str(w.src), str(w.dst)
    raise ValueError("the diagram has no command wire")  # pragma: no cover - every diagram drives its vehicle


def task_diagram(task: AnyTask) -> AgentDiagram:
    """The agent diagram of ``task``'s problem with the action, observation and reward blocks, validated.

    Raises
    ------
    ShoalError
        A thruster formation's or a path-following fleet's task: their loops are studies beside the agent diagram.
    """
    if not isinstance(task, Task):
        raise ShoalError(f"{task.source}: a thruster formation's or a path-following fleet's task has no agent diagram "
                         "(its numpy loop is a study beside it; shoal show SCENARIO describes it)")  # fmt: skip
    sig = problem_signals(task.problem)
    d = agent_diagram(task.problem, f"{task.source} [rl]")
    src, dst = _command_wire(d)
    d = replace(d, wires=tuple(w for w in d.wires if not (str(w.src) == src and str(w.dst) == dst)))
    action = BlockInfo("RlAction", "block", parameters=("action_scale",), outputs=(sig.force("force", "the policy's force"),),
                       period=STEP, description=f"the policy's {task.section.action}, clipped to [-1, 1], scaled")  # fmt: skip
    residual = task.section.action == "residual"
    policy = sig.force("force", "policy")
    ins = (sig.force("tau", "controllers' command"), policy) if residual else (policy,)
    total = BlockInfo("RlCommand", "block", inputs=ins, outputs=(sig.force("tau", "command"),),
                      description="controllers' command + the policy's force" if residual else "the policy's force "
                      "in place of the controllers' command")  # fmt: skip
    d = d.add(action).add(total).connect("RlAction.force", "RlCommand.force").connect("RlCommand.tau", dst)
    if residual:
        d = d.connect(src, "RlCommand.tau")
    law = next(b for b in d.blocks if b.kind == "law")
    obs_in = (sig.pose("eta"), sig.velocity("nu"), sig.pose("z1d"), sig.pose_rate("z1d_dot"))
    obs = BlockInfo("RlObservation", "block", parameters=tuple(task.section.observation), inputs=obs_in,
                    outputs=(Port("obs", (task.obs_dim,), (ANY_UNIT,), description="the agent's observation"),),
                    period=STEP, description=", ".join(task.section.observation))  # fmt: skip
    rew = BlockInfo("RlReward", "block", parameters=("formation", "effort", "divergence", "collision"),
                    inputs=(sig.pose("eta"), sig.force("tau", "command")),
                    outputs=(Port("reward", (1,), (ANY_UNIT,), description="the agent's reward"),), period=STEP,
                    description="- formation error - effort - divergence and collision penalties")  # fmt: skip
    d = d.add(obs).add(rew)
    for name in ("eta", "nu"):
        d = d.connect(f"FleetModel.{name}", f"RlObservation.{name}")
    d = d.connect(f"{law.name}.z1d", "RlObservation.z1d").connect(f"{law.name}.z1d_dot", "RlObservation.z1d_dot")
    d = d.connect("FleetModel.eta", "RlReward.eta").connect("RlCommand.tau", "RlReward.tau")
    return d.validate()
