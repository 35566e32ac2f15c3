"""Each algorithm's settings, its `algo` config group (madpo/conf/algo/<name>.yaml), as a dataclass that
checks itself: which keys the algorithm has, and each one's type, range or choices.

BenchMARL's shape (one config dataclass per algorithm) without registering them as Hydra schemas: a schema
would retype values while composing (an int written where a float field is becomes 1.0), which changes
the resolved configs that run ids hash. Torch-free, so that composing a config does not import torch;
the algorithm classes (which import torch) live beside this module and are loaded only when built.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

from omegaconf import DictConfig

from madpo.checks import COUNT, NONNEGATIVE, OPEN_UNIT, POSITIVE, UNIT, Bound, ConfigError, require

ORDERS = ("random", "default", "specialization")  # the sequential algorithms' update orders
INCENTIVES = ("cs", "kl", "entropy", "none")  # MADPO's intrinsic term (paper Fig. 5)
KERNEL_ACTIONS = ("executed", "raw")  # what MADPO's action kernels compare
PRECEDING_SAMPLES = ("fresh", "stored")  # MADPO's samples of the preceding agent's policy


def bounded(bound: Bound) -> Any:
    """A numeric setting with its type and range."""
    return field(metadata={"bound": bound})


def optional(bound: Bound) -> Any:
    """A numeric setting that may also be null (None)."""
    return field(metadata={"bound": bound, "optional": True})


def one_of(*choices: str) -> Any:
    """A setting that takes one of `choices`."""
    return field(metadata={"choices": choices})


SETTINGS: dict[str, type[AlgoSettings]] = {}


def settings_of(name: str) -> type[AlgoSettings]:
    """The settings class of algorithm `name` (algo.name)."""
    if name not in SETTINGS:
        raise ConfigError(f"algo.name={name!r}: must be one of {', '.join(sorted(SETTINGS))}")
    return SETTINGS[name]


def settings(cls: type[AlgoSettings]) -> type[AlgoSettings]:
    """Class decorator: `cls` describes the algo group of algo.name == cls.name."""
    SETTINGS[cls.name] = cls
    return cls


@dataclass(frozen=True)
class AlgoSettings:
    """Fields are the algo group's keys besides `name`; metadata says what each admits."""

    name: ClassVar[str]

    @classmethod
    def check(cls, algo: DictConfig) -> None:
        """One-line ConfigError for a key this algorithm does not have, lacks, or a value it refuses."""
        declared = {f.name: f for f in fields(cls)}
        for key in algo:
            if key != "name" and key not in declared:
                raise ConfigError(f"algo.{key}: not a setting of algorithm {cls.name!r}")
        for name, spec in declared.items():
            key = f"algo.{name}"
            if name not in algo:
                raise ConfigError(f"{key}: missing; algorithm {cls.name!r} needs it")
            value = algo[name]
            if value is None and spec.metadata.get("optional"):
                continue
            if "bound" in spec.metadata:
                bound = spec.metadata["bound"]
                require(bound.admits(value), key, value, bound.what)
            else:
                choices = spec.metadata["choices"]
                require(value in choices, key, value, f"must be one of {', '.join(choices)}")

    @classmethod
    def numeric_keys(cls) -> set[str]:
        """The algo.* keys whose values are numbers."""
        return {f"algo.{f.name}" for f in fields(cls) if "bound" in f.metadata}


# Settings several algorithms share, each declared once. A shared base is not an algorithm (no @settings):
# an algorithm's class is the bases of the keys it has, plus its own.
@dataclass(frozen=True)
class UpdateOrder(AlgoSettings):
    """The order a sequential algorithm updates its agents in."""

    order: str = one_of(*ORDERS)


@dataclass(frozen=True)
class EntropyBonus(AlgoSettings):
    """The weight of the policy entropy bonus in the actors' objective."""

    entropy_coef: float = bounded(NONNEGATIVE)


@dataclass(frozen=True)
class DivergenceEstimate(AlgoSettings):
    """The two MADPOs' kernel estimate of the divergence: its inter/intra weight, width and sample."""

    lam: float = bounded(UNIT)  # weight of the inter-agent term; 1 - lam weights the intra-agent term
    sigma: float = bounded(POSITIVE)
    divergence_samples: int = bounded(Bound(integer=True, low=2))  # a kernel estimate needs two samples


@settings
@dataclass(frozen=True)
class HAPPOSettings(UpdateOrder, EntropyBonus):
    name = "happo"


@settings
@dataclass(frozen=True)
class HATRPOSettings(UpdateOrder):
    name = "hatrpo"
    kl_threshold: float = bounded(POSITIVE)  # delta: the mean KL an agent's step may reach
    cg_iters: int = bounded(COUNT)
    cg_damping: float = bounded(POSITIVE)
    line_search_steps: int = bounded(COUNT)
    line_search_accept_ratio: float = bounded(UNIT)
    backtrack_coef: float = bounded(OPEN_UNIT)


@settings
@dataclass(frozen=True)
class MAPPOSettings(EntropyBonus):
    name = "mappo"


@settings
@dataclass(frozen=True)
class A2POSettings(UpdateOrder, EntropyBonus):
    name = "a2po"
    order: str = one_of(*ORDERS, "semi_greedy")  # also semi_greedy: the paper's advantage-ranked order
    trace_clip: float = bounded(POSITIVE)
    preceding_clip_ratio: float = bounded(OPEN_UNIT)
    adaptive_clip_weight: float = bounded(UNIT)


@settings
@dataclass(frozen=True)
class MADPOSettings(HAPPOSettings, DivergenceEstimate):
    """HAPPO's settings plus the incentive's; docs/baselines.md says which go beyond the paper."""

    name = "madpo"
    incentive: str = one_of(*INCENTIVES)
    kernel_actions: str = one_of(*KERNEL_ACTIONS)
    runaway_factor: float = bounded(POSITIVE)
    state_sigma: float | None = optional(POSITIVE)  # the state kernels' width (null: sigma)
    action_sigma: float | None = optional(POSITIVE)  # the action kernels' width (null: sigma)
    incentive_coef: float = bounded(POSITIVE)  # multiplies lam / sigma and (1 - lam) / sigma
    incentive_target: float | None = optional(POSITIVE)  # rho: grad norm rho x the surrogate's (null: off)
    preceding_samples: str = one_of(*PRECEDING_SAMPLES)
    effect_every: int = bounded(Bound(integer=True, low=0))  # updates between effect measurements (0: off)


@settings
@dataclass(frozen=True)
class ReleasedMADPOSettings(HAPPOSettings, DivergenceEstimate):
    name = "madpo_released"
    div_coef: float = bounded(POSITIVE)
