# The documentation site: `make docs` (or `.venv/bin/mkdocs serve`); `make test` builds it with --strict,
# so a broken link, a missing page or a page left out of the nav fails the tests.
site_name: madpo
site_description: MADPO, its baselines HAPPO, HATRPO, MAPPO and A2PO, and an experiment harness
docs_dir: docs
site_dir: site
use_directory_urls: false  # the built pages open from disk too

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - search.highlight
    - content.code.copy

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details

validation:
  omitted_files: warn
  not_found: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

# The report's own table pages sit beside each study's page; the study pages link them.
not_in_nav: |
  /demo/table*.md
  /results/*/table*.md
  /results/*/incentive_strength.md
  /results/*/fig6_sigma.md
  /results/*/fig5_incentive.md
  /validation/table*.md

nav:
  - Home: index.md
  - Concepts: concepts.md
  - Guides:
      - Your own sweep: guides/sweep.md
      - Running on Slurm: guides/slurm.md
      - Adding an algorithm: guides/new_algorithm.md
      - Adding a scenario: guides/new_scenario.md
      - Your own environment (PettingZoo): guides/pettingzoo.md
      - Logs (CSV, TensorBoard, W&B): guides/logging.md
  - Reference:
      - Command line: reference/cli.md
      - Configuration: reference/config.md
      - Algorithms: algorithms.md
      - Scenarios: scenarios.md
      - Baselines and settings: baselines.md
      - Architecture: architecture.md
      - Software stack: stack.md
  - Results:
      - Overview: results/index.md
      - What make run shows: demo/README.md
      - Validation against HARL: validation/README.md
      - "The confirmatory study (interim)": results/answer/README.md
      - The held-out selection: results/select/README.md
      - The sigma map: results/sigma_map/README.md
      - The reduced reproduction: results/reduced/README.md
      - The released code: results/released/README.md
      - Bi-DexHands learning check: results/dexhands_learning/README.md
      - "Check: rounding-level speed-ups": checks/rounding_level_speedups.md
      - "Check: folded input LayerNorm": checks/folded_input_layer_norm.md
      - "Check: the kernel series": checks/kernel_series.md
      - "Check: the incentive's effect by kernel width": checks/incentive_effect_by_sigma.md
  - Benchmarks: benchmarks.md
