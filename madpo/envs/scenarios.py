"""Multi-Agent MuJoCo scenarios: agent partitions, joint names, update orders, and the reference env.

Partitions come from gymnasium-robotics' own joint graph (`obsk.get_parts_and_edges`). Where the library lacks
one of the paper's splits, it is built from that same graph: one joint per agent for Ant-8x1, Walker2d-6x1
and Humanoid-17x1 (in the model's joint order), and for the 3x2 splits the grouping of the original
multiagent_mujoco (as vendored by HARL and the MADPO code), named by the library's node labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import mujoco
import numpy as np

from madpo.envs._mamujoco import HyperEdge, MultiAgentMujocoEnv, Node, get_parts_and_edges, mamujoco_v1
from madpo.envs.catalog import check_scenario

# The original multiagent_mujoco's 3x2 splits (consecutive pairs of its 6x1 order, from each foot up), by
# the labels of gymnasium-robotics' nodes; gymnasium-robotics itself raises "UNKNOWN partitioning config".
_ORIGINAL_3X2_SPLITS: dict[str, tuple[tuple[str, ...], ...]] = {
    "HalfCheetah": (("bfoot", "bshin"), ("bthigh", "ffoot"), ("fshin", "fthigh")),
    "Walker2d": (
        ("foot_joint", "leg_joint"),
        ("thigh_joint", "foot_left_joint"),
        ("leg_left_joint", "thigh_left_joint"),
    ),
}

# Words and one-letter prefixes that name the limb a joint sits on rather than the role it plays.
_SIDE_WORDS = frozenset({"left", "right", "front", "back", "joint"})
_SIDE_LETTERS = frozenset("bflr")


@dataclass(frozen=True)
class Factorization:
    """How a scenario splits the robot's actuators among agents (MaMuJoCo's `agent_factorization`)."""

    robot: str
    agent_conf: str
    partition: tuple[tuple[Node, ...], ...]
    edges: tuple[HyperEdge, ...]
    globals: tuple[Node, ...]

    def as_mamujoco(self) -> dict:
        return {"partition": list(self.partition), "edges": list(self.edges), "globals": list(self.globals)}


def split_name(name: str) -> tuple[str, str]:
    """'Ant-4x2' -> ('Ant', '4x2'), after checking the name is a runnable scenario."""
    check_scenario(name)
    robot, _, agent_conf = name.partition("-")
    return robot, agent_conf


def _actuator_joint(model: mujoco.MjModel, act_id: int) -> int:
    return int(model.actuator_trnid[act_id, 0])


def build_factorization(name: str, model: mujoco.MjModel) -> Factorization:
    """The agent partition of scenario `name` on `model` (the gymnasium robot the scenario factorizes)."""
    robot, agent_conf = split_name(name)
    n_agents, _, per_agent = agent_conf.partition("x")
    # Nodes are compared by identity in MaMuJoCo's graph search: partition, edges and globals must all come
    # from the same get_parts_and_edges call.
    (whole_body,), edges, global_nodes = get_parts_and_edges(robot, None)
    if robot in _ORIGINAL_3X2_SPLITS and agent_conf == "3x2":
        by_label = {node.label: node for node in whole_body}
        partition = tuple(tuple(by_label[label] for label in group) for group in _ORIGINAL_3X2_SPLITS[robot])
    elif per_agent == "1" and int(n_agents) == len(whole_body):
        # One joint per agent, in the model's joint (qpos) order, e.g. right thigh, right leg, right foot, ...
        nodes = sorted(whole_body, key=lambda node: model.jnt_qposadr[_actuator_joint(model, node.act_ids)])
        partition = tuple((node,) for node in nodes)
    else:
        parts, edges, global_nodes = get_parts_and_edges(robot, agent_conf)
        partition = tuple(parts)
    return Factorization(robot, agent_conf, partition, tuple(edges), tuple(global_nodes))


def joint_role(name: str) -> str:
    """A joint's role without the limb it is on: 'thigh_left_joint' -> 'thigh', 'hip_3' -> 'hip'."""
    tokens = [t for t in name.lower().split("_") if t not in _SIDE_WORDS and not t.isdigit()]
    return "_".join(tokens)


def specialization_order(agent_joint_names: list[list[str]]) -> list[int]:
    """Agents grouped by the roles of their joints (paper Appendix B, Fig. 9), groups in default order.

    Roles come from joint names: side words and leg numbers are dropped ('hip_1' and 'hip_4' are both 'hip',
    'thigh_joint' and 'thigh_left_joint' both 'thigh'), and a one-letter side prefix is dropped when another
    joint has the same name with a different one ('bthigh' / 'fthigh' -> 'thigh').
    """
    roles = {j: joint_role(j) for joints in agent_joint_names for j in joints}
    distinct = set(roles.values())
    for joint, role in roles.items():
        prefixed = len(role) > 2 and role[0] in _SIDE_LETTERS
        if prefixed and any(r != role and r[0] in _SIDE_LETTERS and r[1:] == role[1:] for r in distinct):
            roles[joint] = role[1:]
    groups: dict[tuple[str, ...], list[int]] = {}
    for agent, joints in enumerate(agent_joint_names):
        groups.setdefault(tuple(sorted(roles[j] for j in joints)), []).append(agent)
    return [agent for group in groups.values() for agent in group]


def check_int(name: str, value: object, minimum: int) -> int:
    """`value` as an int, or ValueError naming the argument when it is not an integer >= `minimum`."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def reference_env(name: str, agent_obsk: int = 1, max_episode_steps: int = 1000) -> MultiAgentMujocoEnv:
    """gymnasium-robotics' own MaMuJoCo parallel env for `name`: the ground truth the vector env matches."""
    robot, agent_conf = split_name(name)
    agent_obsk = check_int("agent_obsk", agent_obsk, 0)
    max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
    gym_env = gymnasium.make(f"{robot}-v5", max_episode_steps=max_episode_steps)
    factorization = build_factorization(name, gym_env.unwrapped.model)
    return mamujoco_v1.parallel_env(
        robot,
        agent_conf,
        agent_obsk=agent_obsk,
        agent_factorization=factorization.as_mamujoco(),
        gym_env=gym_env,
    )


def agent_joint_names(env: MultiAgentMujocoEnv) -> list[list[str]]:
    """Per agent, the names of the MuJoCo joints its action components drive, in action order."""
    model = env.single_agent_env.unwrapped.model
    return [
        [model.joint(_actuator_joint(model, node.act_ids)).name for node in part]
        for part in env.agent_action_partitions
    ]
