"""Names of every scenario the project knows, and the checks a user-typed name goes through."""

from __future__ import annotations

# Observation modes: MaMuJoCo's global state plus a one-hot agent id, or local neighbourhoods.
OBS_MODES: tuple[str, ...] = ("global", "local")
# How a policy's actions become controls: "clip" to the actuator ranges, or "affine" from [-1, 1] (HARL).
ACTION_MAPS: tuple[str, ...] = ("clip", "affine")

# The paper's Table 2 (Multi-Agent MuJoCo), in the paper's order.
MAMUJOCO_SCENARIOS: tuple[str, ...] = (
    "Ant-2x4",
    "Ant-4x2",
    "Ant-8x1",
    "HalfCheetah-2x3",
    "HalfCheetah-3x2",
    "HalfCheetah-6x1",
    "Walker2d-2x3",
    "Walker2d-3x2",
    "Walker2d-6x1",
    "Humanoid-17x1",
)

# The paper's Table 4 (Bi-DexHands on Isaac Gym): known, but not runnable here.
ISAAC_DEXHANDS_SCENARIOS: tuple[str, ...] = (
    "ShadowHandBlockStack",
    "ShadowHandOver",
    "ShadowHandPen",
    "ShadowHandDoorCloseInward",
    "ShadowHandDoorOpenInward",
    "ShadowHandCatchOver2Underarm",
    "ShadowHandCatchUnderarm",
    "ShadowHandCatchAbreast",
    "ShadowHandDoorCloseOutward",
    "ShadowHandDoorOpenOutward",
)

# MuJoCo ports of Bi-DexHands tasks (madpo/envs/dexhands); extended as ports land.
MUJOCO_DEXHANDS_SCENARIOS: tuple[str, ...] = (
    "MuJoCo-ShadowHandOver",
    "MuJoCo-ShadowHandCatchUnderarm",
    "MuJoCo-ShadowHandCatchAbreast",
    "MuJoCo-ShadowHandDoorOpenInward",
    "MuJoCo-ShadowHandDoorOpenOutward",
    "MuJoCo-ShadowHandDoorCloseInward",
    "MuJoCo-ShadowHandDoorCloseOutward",
    "MuJoCo-ShadowHandBlockStack",
    "MuJoCo-ShadowHandPen",
    "MuJoCo-ShadowHandCatchOver2Underarm",
)


class ScenarioError(ValueError):
    """A scenario name that cannot be run here; the message is one line for the user."""


def runnable_scenarios() -> tuple[str, ...]:
    return MAMUJOCO_SCENARIOS + MUJOCO_DEXHANDS_SCENARIOS


def check_scenario(name: str) -> None:
    """Raise ScenarioError with a clear one-line message unless `name` can run on this machine."""
    if name in runnable_scenarios():
        return
    if name in ISAAC_DEXHANDS_SCENARIOS:
        raise ScenarioError(
            f"scenario {name!r} is a Bi-DexHands task that needs Isaac Gym and Bi-DexHands, which cannot be "
            f"installed from PyPI; scenarios that run here: {', '.join(runnable_scenarios())}"
        )
    raise ScenarioError(f"unknown scenario {name!r}; valid scenarios: {', '.join(runnable_scenarios())}")
