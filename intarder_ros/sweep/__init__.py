"""Parameter sweeps over the in-process engine: `intarder sweep SPEC.yaml --out DIR`.

- spec.py: the sweep file (base scenario, axes, design, outputs), validated up front;
- cases.py: the design's cases, each resolved to a Scenario and a ModelSet and keyed
  by a hash of both (and the package version);
- evaluate.py: one case (or a chunk of cases) on a worker, the derived metrics;
- execute.py: serial, a local process pool, or a Dask cluster; writes as it goes;
- store.py: the tidy results table (Parquet parts + CSV), resume by case key;
- report.py: summary, plots, sensitivity indices; cluster.py: `--cluster` checked
  and connected, a loopback Dask cluster for tests and the benchmark; errors.py:
  SweepError; bench.py: `intarder bench sweep`.

May import: sim/, models/ and the base modules (and Dask, pandas, SALib).
"""
