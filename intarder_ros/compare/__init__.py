"""Regression against a reference run (`intarder compare`, issue 35): two runs' signals on one time
grid, each inside a tolerance tube around the reference, their summary figures and event times.

- runs.py: reading a run folder (summary.json, signals.csv), a recorded reference folder, or a bag;
- bagrun.py: a node-graph bag as signals.csv names and units;
- tolerances.py: the tolerances file (config/compare/default.yaml; doc/compare.md has the format);
- tube.py: the common grid and the tube of one signal (bands, time shift, deviation figures);
- figures.py: summary figures and event times (first cutback, gear shifts) within their tolerances;
- comparison.py: the whole comparison of two runs; report.py writes compare.json and compare.md,
  plots.py a plot per signal outside its tube;
- reference.py: storing a run as a reference folder with the commit, scenario and parameters;
- judge.py: a scenario's `reference:` judged at the end of `intarder sim` and `intarder graph`;
- cli.py: `intarder compare`, bench.py: `intarder bench compare`.

No ROS. May import: sim/ (signals.csv, scenarios, the summary figures), bags/ (the reader),
models/ (the parameter set), the base modules (units, paths, yamlfile, benchjson, exit_codes).
"""
