"""`madpo report`: the paper's figures and tables, with rliable statistics, from sweeps' run logs.

runs.py finds the runs and reads them, curves.py turns their logs into a tidy table, return curves and
final scores, references.py reads other code bases' curves; stats.py bootstraps; normalize.py scores;
figures.py and tables.py draw and write; studies.py lists the studies; context.py holds what the sections
share and sections/ has one module per report section; build.py runs them and writes reports/<name>/.
"""

# The choices `madpo report` offers; here, so that the command line lists them without importing pandas,
# matplotlib and rliable (about two seconds).
EXPORT_FORMATS = ("csv", "parquet", "marl-eval")
NORMALIZATIONS = ("reference", "minmax")
