"""The names of the files a run directory holds that madpo itself writes or reads.

Kept free of imports so that harness/runstate.py, which the quick commands load at start-up, can take its
names from here; madpo never imports the harness, so the shared names live on this side.
"""

CONFIG_FILE = (
    "config.yaml"  # the run's resolved config, written by whoever starts the run; madpo eval reads it
)
CHECKPOINT_FILE = "checkpoint.pt"  # the trainer's resume point, rewritten at every checkpoint
POLICIES_DIR = "policies"  # policies/iteration_000025.pt: the policies evaluated after iteration 25
