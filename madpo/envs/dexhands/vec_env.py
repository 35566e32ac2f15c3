"""A vector of MuJoCo Shadow Hand task copies with the interface of madpo.envs.make_vec_env's result.

One compiled MjModel, one MjData per copy. Each step: clip actions to [-1, 1], turn them into absolute
joint targets (and forearm forces/torques for the free-floating tasks), advance 2 physics substeps, then
compute every copy's observations, reward and resets in one batched numpy pass.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from madpo.envs.catalog import ACTION_MAPS
from madpo.envs.dexhands import formulas
from madpo.envs.dexhands.scene import CONTROL_DT, FINGERTIPS, HAND_PREFIXES, SUBSTEPS, TaskSpec, build_model
from madpo.envs.scenarios import check_int
from madpo.envs.vec_env import VecStep
from madpo.envs.vec_state import PHYSICS_STATE, check_saved, restore_copies, save_copies

VEL_OBS_SCALE = 0.2
FORCE_TORQUE_OBS_SCALE = 10.0
CLIP_OBS = 5.0
CLIP_ACTIONS = 1.0
AGENT_NAMES = ("right_hand", "left_hand")
BASE_ACTION_NAMES = ("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")
N_HAND_DOFS = 24
N_FINGERTIP_OBS = 13 * len(FINGERTIPS) + 6 * len(FINGERTIPS)  # states + force/torque readings
OBS_MODES = ("local", "global")
# The original's hand centre (palm frame + (0, -0.02, 0.08)) and fingertip points (distal frame + (0, 0,
# 0.02)), which the door, block and pen tasks reward and observe.
PALM_CENTRE_OFFSET = np.array([0.0, -0.02, 0.08])
FINGERTIP_OFFSET = np.array([0.0, 0.0, 0.02])


class DexHandsVecEnv:
    """`n_envs` copies of one MuJoCo Shadow Hand task; two agents, one per hand.

    obs_mode "local" (the original's multi-agent split): each agent sees its own hand block and the task
    tail; "global": each agent sees the full observation plus a one-hot agent id. The critic's `state` is
    the full observation (the original's single-agent observation) in both modes. `agent_obsk` is accepted
    for the make_vec_env signature and unused (the family has no neighbourhoods, so its configs carry no
    env.agent_obsk): the two hands share no joint, so the neighbourhood of a hand at any depth is that
    hand. `max_episode_steps` None means the task's own length. `action_map` is
    checked and unused: the originals clip actions to [-1, 1], which both of its values mean here.

    This class holds what all tasks share (hands, actions, stepping, observation layout, checkpoints).
    Each kind of task (eggs.py, doors.py, blocks.py, pen.py) subclasses it with `tasks=` its TaskSpecs and
    adds the objects: their indices, reset, observation tail, reward, success and termination;
    `DexHandsVecEnv(name)` builds the subclass that runs task `name`.
    """

    tail_dim: int  # the task's observation tail after the two hand blocks
    # The base position in a hand's block: its root (the mount) in the Catch tasks, its centre point
    # (PALM_CENTRE_OFFSET) in the door, block and pen tasks, as the originals observe them.
    base_at_palm_centre: bool = False
    # Every task of every kind by name, and the subclass that runs it (filled as the kinds are defined).
    registered: dict[str, TaskSpec] = {}
    _kind_of: dict[str, type[DexHandsVecEnv]] = {}

    def __init_subclass__(cls, tasks: tuple[TaskSpec, ...], **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for task in tasks:
            if task.name in DexHandsVecEnv.registered:
                raise ValueError(f"MuJoCo Shadow Hand task {task.name!r} is defined twice")
            DexHandsVecEnv.registered[task.name] = task
            DexHandsVecEnv._kind_of[task.name] = cls

    def __new__(cls, name: str, *args: Any, **kwargs: Any) -> DexHandsVecEnv:
        known = DexHandsVecEnv.registered
        if name not in known:
            raise ValueError(f"unknown MuJoCo Shadow Hand task {name!r}; known: {', '.join(known)}")
        if cls is DexHandsVecEnv:
            cls = DexHandsVecEnv._kind_of[name]
        return super().__new__(cls)

    def __init__(
        self,
        name: str,
        n_envs: int = 20,
        obs_mode: str = "local",
        agent_obsk: int = 1,
        seed: int = 0,
        max_episode_steps: int | None = None,
        action_map: str = "clip",
    ) -> None:
        if action_map not in ACTION_MAPS:
            raise ValueError(f"action_map must be one of {', '.join(ACTION_MAPS)}, got {action_map!r}")
        if obs_mode not in OBS_MODES:
            raise ValueError(f"obs_mode must be one of {', '.join(OBS_MODES)}, got {obs_mode!r}")
        self.task: TaskSpec = DexHandsVecEnv.registered[name]
        self.name = name
        self.n_envs = check_int("n_envs", n_envs, 1)
        self.n_agents = 2
        self.obs_mode = obs_mode
        self.agent_obsk = check_int("agent_obsk", agent_obsk, 0)
        if max_episode_steps is None:
            max_episode_steps = self.task.episode_length
        self.max_episode_steps = check_int("max_episode_steps", max_episode_steps, 1)
        self.model = build_model(self.task)
        self.frame_skip = SUBSTEPS
        self.datas = [mujoco.MjData(self.model) for _ in range(self.n_envs)]
        self._index_model()

        n_actions = 26 if self.task.free_base else 20
        self.hand_obs_dim = 3 * N_HAND_DOFS + N_FINGERTIP_OBS + (6 if self.task.free_base else 0) + n_actions
        self.state_dim = 2 * self.hand_obs_dim + self.tail_dim
        agent_dim = (
            self.hand_obs_dim + self.tail_dim if obs_mode == "local" else self.state_dim + self.n_agents
        )
        self.obs_dims = [agent_dim, agent_dim]
        self.act_dims = [n_actions, n_actions]
        self.act_low = [np.full(n_actions, -CLIP_ACTIONS, dtype=np.float32) for _ in range(2)]
        self.act_high = [np.full(n_actions, CLIP_ACTIONS, dtype=np.float32) for _ in range(2)]
        self.agent_names = list(AGENT_NAMES)
        base = list(BASE_ACTION_NAMES) if self.task.free_base else []
        self.agent_joint_names = [
            base + [self.model.joint(j).name.removeprefix(prefix) for j in self._actuated_joints[h]]
            for h, prefix in enumerate(HAND_PREFIXES)
        ]
        # Hand 0 acts first: it throws the egg, places the base block of the stack, pulls the cap.
        self.default_order = [0, 1]
        self.specialization_order = [0, 1]

        n = self.n_envs
        self._progress = np.zeros(n, dtype=np.int64)
        self._episode_return = np.zeros(n, dtype=np.float64)
        self.successes = np.zeros(n, dtype=bool)  # the original's sticky per-episode success flag
        self.last_step_successes = np.zeros(n, dtype=bool)  # flags at the end of the last step, before resets
        self._actions = np.zeros((n, 2, n_actions), dtype=np.float64)
        self._init_task_state()
        self._batch = {key: np.zeros((n, *shape)) for key, shape in self._batch_shapes().items()}
        self._points: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # per gathered state (_hand_points)
        self._state_size = mujoco.mj_stateSize(self.model, PHYSICS_STATE)
        self.seed(seed)
        self._needs_reset = True

    def seed(self, seed: int) -> None:
        """Seed every copy's reset noise; copy i gets `copy_seeds[i]`, drawn from one SeedSequence(seed)."""
        seed = check_int("seed", seed, 0)
        self.copy_seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(self.n_envs)]
        self._rngs = [np.random.default_rng(s) for s in self.copy_seeds]

    # ----------------------------------------------------------------------------------- model indices
    def _index_model(self) -> None:
        m = self.model
        hinges = [
            [
                j
                for j in range(m.njnt)
                if m.joint(j).name.startswith(f"{prefix}robot0:")
                and m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
            ]
            for prefix in HAND_PREFIXES
        ]
        for prefix, joints in zip(HAND_PREFIXES, hinges, strict=True):
            if len(joints) != N_HAND_DOFS:
                raise RuntimeError(
                    f"expected {N_HAND_DOFS} hinge joints in hand {prefix!r}, found {len(joints)}"
                )
        self._hand_qpos = np.array([m.jnt_qposadr[j] for j in hinges], dtype=np.int64)
        self._hand_dof = np.array([m.jnt_dofadr[j] for j in hinges], dtype=np.int64)
        self._actuator_ids = np.array(
            [[a for a in range(m.nu) if m.actuator(a).name.startswith(prefix)] for prefix in HAND_PREFIXES],
            dtype=np.int64,
        )
        self._actuated_joints = [[int(m.actuator_trnid[a, 0]) for a in ids] for ids in self._actuator_ids]
        # The 24 joint limits (both hands are the same model) and, for targets, those of the 20 actuated ones.
        self._dof_lower = m.jnt_range[hinges[0], 0].copy()
        self._dof_upper = m.jnt_range[hinges[0], 1].copy()
        self._actuated_in_hand = np.array([hinges[0].index(j) for j in self._actuated_joints[0]])
        self._target_lower = self._dof_lower[self._actuated_in_hand]
        self._target_upper = self._dof_upper[self._actuated_in_hand]
        self._tip_bodies = np.array(
            [[m.body(f"{p}robot0:{t}").id for t in FINGERTIPS] for p in HAND_PREFIXES], dtype=np.int64
        )
        self._mount_bodies = np.array([m.body(f"{p}robot0:hand mount").id for p in HAND_PREFIXES])
        self._forearm_bodies = np.array([m.body(f"{p}robot0:forearm").id for p in HAND_PREFIXES])
        self._palm_bodies = np.array([m.body(f"{p}robot0:palm").id for p in HAND_PREFIXES])
        self._sensor_adr = np.array(
            [
                [
                    np.r_[
                        m.sensor(f"{p}force_{t}").adr[0] + np.arange(3),
                        m.sensor(f"{p}torque_{t}").adr[0] + np.arange(3),
                    ]
                    for t in FINGERTIPS
                ]
                for p in HAND_PREFIXES
            ],
            dtype=np.int64,
        ).reshape(2, -1)
        self._body_root = m.body_rootid.copy()
        self._index_task()

    def _batch_shapes(self) -> dict[str, tuple[int, ...]]:
        m = self.model
        return {
            "qpos": (m.nq,),
            "qvel": (m.nv,),
            "qfrc_actuator": (m.nv,),
            "xpos": (m.nbody, 3),
            "xquat": (m.nbody, 4),
            "xipos": (m.nbody, 3),
            "cvel": (m.nbody, 6),
            "subtree_com": (m.nbody, 3),
            "sensordata": (m.nsensordata,),
        }

    # ----------------------------------------------------------------------------------- reset / step
    def reset(self, seed: int | None = None) -> tuple[list[np.ndarray], np.ndarray]:
        """Start a new episode in every copy; returns (per-agent obs, state)."""
        if seed is not None:
            self.seed(seed)
        for i in range(self.n_envs):
            self._reset_copy(i)
        self._gather(range(self.n_envs))
        self._needs_reset = False
        full = self._full_obs()
        return self._agent_obs(full), full.astype(np.float32)

    def _reset_copy(self, i: int) -> None:
        task, m, d = self.task, self.model, self.datas[i]
        # As many numbers as the original draws: 4 for the goal, 2 x 24 + 5 for the object and the hands.
        rng = self._rngs[i]
        goal_rand = rng.uniform(-1.0, 1.0, size=4)
        rand = rng.uniform(-1.0, 1.0, size=2 * N_HAND_DOFS + 5)
        mujoco.mj_resetData(m, d)
        self._reset_task(i, goal_rand, rand[:5])
        span = self._dof_upper - self._dof_lower
        # The original's delta (lower + span * U(-1, 1)), the same for both hands.
        hand_pos = task.reset_dof_pos_noise * (self._dof_lower + span * rand[5 : 5 + N_HAND_DOFS])
        for h in range(2):
            d.qpos[self._hand_qpos[h]] = hand_pos
            d.ctrl[self._actuator_ids[h]] = hand_pos[self._actuated_in_hand]
        self._progress[i] = 0
        self._episode_return[i] = 0.0
        self.successes[i] = False
        self._actions[i] = 0.0
        mujoco.mj_forward(m, d)

    def _check_actions(self, actions: list[np.ndarray]) -> np.ndarray:
        if len(actions) != self.n_agents:
            raise ValueError(f"{self.name}: expected actions for {self.n_agents} agents, got {len(actions)}")
        if any(np.shape(a) != (self.n_envs, d) for a, d in zip(actions, self.act_dims, strict=True)):
            shapes = ", ".join(str(tuple(np.shape(a))) for a in actions)
            expected = ", ".join(str((self.n_envs, d)) for d in self.act_dims)
            raise ValueError(f"{self.name}: action shapes {shapes} do not match {expected}")
        acts = np.stack([np.asarray(a, dtype=np.float64) for a in actions], axis=1)
        if not np.isfinite(acts).all():
            raise ValueError(f"{self.name}: actions contain NaN or infinite values")
        return np.clip(acts, -CLIP_ACTIONS, CLIP_ACTIONS, out=acts)

    def _controls(self, acts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clipped actions [n_envs, 2, act_dim] -> (ctrl [n_envs, nu], xfrc_applied [n_envs, nbody, 6])."""
        finger = acts[:, :, 6:] if self.task.free_base else acts
        ctrl = np.zeros((self.n_envs, self.model.nu))
        ctrl[:, self._actuator_ids] = formulas.scale(finger, self._target_lower, self._target_upper)
        xfrc = np.zeros((self.n_envs, self.model.nbody, 6))
        if self.task.free_base:
            # World-frame force and torque at the forearm's centre of mass, as the original's ENV_SPACE.
            xfrc[:, self._forearm_bodies, 0:3] = (
                acts[:, :, 0:3] * CONTROL_DT * self.task.transition_scale * 1e5
            )
            xfrc[:, self._forearm_bodies, 3:6] = (
                acts[:, :, 3:6] * CONTROL_DT * self.task.orientation_scale * 1e3
            )
        return ctrl, xfrc

    def to_controls(self, actions: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """What `step(actions)` writes into every copy's ctrl and xfrc_applied (for replays, benchmarks)."""
        return self._controls(self._check_actions(actions))

    def step(self, actions: list[np.ndarray]) -> VecStep:
        """Apply per-agent actions ([n_envs, act_dims[i]] each, clipped to [-1, 1]) to every copy."""
        if self._needs_reset:
            raise RuntimeError(f"{self.name}: call reset() before step()")
        acts = self._check_actions(actions)
        self._actions[:] = acts
        ctrl, xfrc = self._controls(acts)
        m = self.model
        for d, ctrl_row, xfrc_row in zip(self.datas, ctrl, xfrc, strict=True):
            d.ctrl[:] = ctrl_row
            d.xfrc_applied[:] = xfrc_row
            mujoco.mj_step(m, d, self.frame_skip)
            # Positions and velocities of the state after the step (mj_step leaves them one substep
            # behind). Forces (actuator torques, fingertip sensors) stay those of the last substep's solve,
            # as PhysX reports the forces of its last solve; a full mj_forward would solve contacts again.
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            mujoco.mj_comVel(m, d)
        self._gather(range(self.n_envs))
        self._progress += 1
        full = self._full_obs()
        reward, succeeded, terminated = self._evaluate()
        self.successes |= succeeded
        truncated = (self._progress >= self.max_episode_steps) & ~terminated
        self._episode_return += reward
        self.last_step_successes = self.successes.copy()

        final_state = full.astype(np.float32)
        final_obs = self._agent_obs(full)
        done = np.flatnonzero(terminated | truncated)
        if not done.size:
            return VecStep(
                final_obs,
                final_state,
                reward.astype(np.float32),
                terminated,
                truncated,
                final_obs,
                final_state,
                [],
            )
        episodes = [(int(i), float(self._episode_return[i]), int(self._progress[i])) for i in done]
        for i in done:
            self._reset_copy(int(i))
        self._gather(done)
        fresh = self._full_obs()
        state = final_state.copy()
        state[done] = fresh[done]
        obs = [o.copy() for o in final_obs]
        for k, fresh_obs in enumerate(self._agent_obs(fresh)):
            obs[k][done] = fresh_obs[done]
        return VecStep(
            obs, state, reward.astype(np.float32), terminated, truncated, final_obs, final_state, episodes
        )

    # ----------------------------------------------------------------------------------- observations
    def _gather(self, indices: Any) -> None:
        b = self._batch
        self._points = {}  # the hand points of the state gathered last (see _hand_points)
        for i in indices:
            d = self.datas[i]
            b["qpos"][i] = d.qpos
            b["qvel"][i] = d.qvel
            b["qfrc_actuator"][i] = d.qfrc_actuator
            b["xpos"][i] = d.xpos
            b["xquat"][i] = d.xquat
            b["xipos"][i] = d.xipos
            b["cvel"][i] = d.cvel
            b["subtree_com"][i] = d.subtree_com
            b["sensordata"][i] = d.sensordata

    def _body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """World position and xyzw quaternion of one body in every copy."""
        return self._batch["xpos"][:, body], formulas.wxyz_to_xyzw(self._batch["xquat"][:, body])

    def _object_state(self, body: int) -> np.ndarray:
        """A body's position, xyzw orientation, linear and angular velocity (x VEL_OBS_SCALE) [n, 13]: the
        block the originals observe of each object."""
        lin, ang = self._com_velocity(np.array([body]))
        return np.concatenate([*self._body_pose(body), lin[:, 0], VEL_OBS_SCALE * ang[:, 0]], axis=-1)

    def _hand_points(self, h: int) -> tuple[np.ndarray, np.ndarray]:
        """Hand h's centre point [n, 3] and five fingertip points [n, 5, 3], as the original reads them.

        Kept until the next gather: the reward and the observation of one step both read them."""
        if h in self._points:
            return self._points[h]
        b = self._batch
        palm = self._palm_bodies[h]
        centre = formulas.offset_point(
            b["xpos"][:, palm], formulas.wxyz_to_xyzw(b["xquat"][:, palm]), PALM_CENTRE_OFFSET
        )
        tips = self._tip_bodies[h]
        tip_points = formulas.offset_point(
            b["xpos"][:, tips], formulas.wxyz_to_xyzw(b["xquat"][:, tips]), FINGERTIP_OFFSET
        )
        self._points[h] = centre, tip_points
        return centre, tip_points

    def _com_velocity(self, bodies: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame (linear at the body's centre of mass, angular) velocity of each body."""
        b = self._batch
        cvel = b["cvel"][:, bodies]
        offset = b["xipos"][:, bodies] - b["subtree_com"][:, self._body_root[bodies]]
        return cvel[..., 3:6] + formulas.cross3(cvel[..., 0:3], offset), cvel[..., 0:3]

    def _hand_block(self, h: int) -> np.ndarray:
        b, n = self._batch, self.n_envs
        tips = self._tip_bodies[h]
        lin, ang = self._com_velocity(tips)
        tip_state = np.concatenate(
            [b["xpos"][:, tips], formulas.wxyz_to_xyzw(b["xquat"][:, tips]), lin, ang], axis=-1
        ).reshape(n, -1)
        parts = [
            formulas.unscale(b["qpos"][:, self._hand_qpos[h]], self._dof_lower, self._dof_upper),
            VEL_OBS_SCALE * b["qvel"][:, self._hand_dof[h]],
            FORCE_TORQUE_OBS_SCALE * b["qfrc_actuator"][:, self._hand_dof[h]],
            tip_state,
            FORCE_TORQUE_OBS_SCALE * b["sensordata"][:, self._sensor_adr[h]],
        ]
        if self.task.free_base:
            mount = self._mount_bodies[h]
            parts.append(self._base_position(h))
            parts.append(formulas.euler_xyz(formulas.wxyz_to_xyzw(b["xquat"][:, mount])))
        parts.append(self._actions[:, h])
        return np.concatenate(parts, axis=-1)

    def _base_position(self, h: int) -> np.ndarray:
        """The base position in hand h's block (see `base_at_palm_centre`)."""
        if self.base_at_palm_centre:
            return self._hand_points(h)[0]
        return self._batch["xpos"][:, self._mount_bodies[h]]

    def _full_obs(self) -> np.ndarray:
        full = np.concatenate([self._hand_block(0), self._hand_block(1), self._tail()], axis=-1)
        return np.clip(full, -CLIP_OBS, CLIP_OBS)

    def _agent_obs(self, full: np.ndarray) -> list[np.ndarray]:
        if self.obs_mode == "global":
            eye = np.eye(self.n_agents)
            return [
                np.concatenate([full, np.broadcast_to(eye[k], (self.n_envs, self.n_agents))], axis=-1).astype(
                    np.float32
                )
                for k in range(self.n_agents)
            ]
        hd, tail = self.hand_obs_dim, full[:, 2 * self.hand_obs_dim :]
        return [
            np.concatenate([full[:, k * hd : (k + 1) * hd], tail], axis=-1).astype(np.float32)
            for k in range(self.n_agents)
        ]

    # ----------------------------------------------------------------------------------- checkpointing
    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue bit for bit: physics of every copy, counters, goals, RNG states."""
        return save_copies(self.name, self.model, self.datas, self._rngs) | {
            "progress": self._progress.copy(),
            "episode_return": self._episode_return.copy(),
            "successes": self.successes.copy(),
            "actions": self._actions.copy(),
            **{key: value.copy() for key, value in self._task_state().items()},
            "copy_seeds": list(self.copy_seeds),
            "needs_reset": self._needs_reset,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """Restore what get_state returned (same task and n_envs); raises ValueError naming a mismatch."""
        shapes = {
            "physics": (self.n_envs, self._state_size),
            "progress": self._progress.shape,
            "episode_return": self._episode_return.shape,
            "successes": self.successes.shape,
            "actions": self._actions.shape,
            **{key: value.shape for key, value in self._task_state().items()},
        }
        check_saved(state, self.name, self.n_envs, shapes)
        # Derived quantities (positions, sensors) as they were after the step that produced this state.
        restore_copies(state, self.model, self.datas, self._rngs, forward=True)
        self._progress[:] = state["progress"]
        self._episode_return[:] = state["episode_return"]
        self.successes[:] = state["successes"]
        self._actions[:] = state["actions"]
        for key, value in self._task_state().items():
            value[:] = state[key]
        self.copy_seeds = list(state["copy_seeds"])
        self._needs_reset = bool(state["needs_reset"])
        self._gather(range(self.n_envs))

    # ----------------------------------------------------------------------------------- task hooks
    def _init_task_state(self) -> None:
        """Allocate the task's per-copy arrays (besides the physics) that `_task_state` returns."""

    def _task_state(self) -> dict[str, np.ndarray]:
        """The task's per-copy arrays a checkpoint must hold, by name (restored in place)."""
        return {}

    def _index_task(self) -> None:
        """Look up the task's bodies and joints in the model."""
        raise NotImplementedError

    def _reset_task(self, i: int, goal_rand: np.ndarray, rand: np.ndarray) -> None:
        """Place copy i's objects (after mj_resetData) from the original's draws: 4 for the goal, 5 for the
        object (position noise, then two rotation numbers)."""
        raise NotImplementedError

    def _tail(self) -> np.ndarray:
        """The task's observation tail [n_envs, tail_dim]."""
        raise NotImplementedError

    def _evaluate(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(reward, success reached this step, terminated) of every copy after a step."""
        raise NotImplementedError

    def close(self) -> None:
        self.datas = []
        self._needs_reset = True
