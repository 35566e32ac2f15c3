"""The studies a report can show: one MADPO setting varied while everything else is kept.

runs.py keeps each run's value of every studied setting from its resolved config (so runs with the
default count as the default value); the studies section draws one figure and table per study.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Study:
    key: str  # the config key varied, as an override names it
    stem: str  # the file name stem of the study's figures and table
    title: str
    name: str  # what the studied value is called in axis labels and table columns


STUDIES = (
    Study("algo.incentive", "fig5_incentive", "Incentive ablation (paper Fig. 5)", "incentive"),
    Study("algo.lam", "fig6_lambda", "Sensitivity to lambda (paper Fig. 6/10)", "lambda"),
    Study("algo.sigma", "fig6_sigma", "Sensitivity to sigma (paper Fig. 6/10)", "sigma"),
    Study("algo.order", "fig9_order", "Update order (paper Fig. 9)", "update order"),
)
STUDY_KEYS = tuple(study.key for study in STUDIES)
