"""The sections of a report, one module each, in the order build.py writes them into index.md:

curves.py        per-task return curves (Fig. 2/7) and, with --iqm, IQM curves across tasks (Fig. 4)
final_scores.py  final returns per task, final-score aggregates, probability of improvement, profiles
paired.py        per-seed paired differences of the --main and baseline arms, minimum detectable effects
studies.py       one MADPO setting varied (incentive, lambda, sigma, update order: Fig. 5/6/9)
incentive.py     how much MADPO's intrinsic term changes the update, with a verdict per arm
wall_time.py     throughput and the time for the paper's budget (Table 5)
coverage.py      runs per cell, and the runs reaching each step of every curve (coverage_curves.csv)

estimates.py holds what several of them compute: per-arm score matrices and bootstrapped curve panels.
Each section reads a ReportContext (harness/report/context.py) and writes through it.
"""
