"""The in-process engine: the whole loop in one process, far faster than real time (engine.py),
scenarios (scenario.py), summaries and expect checks (summary.py), outputs and plots, the open-loop
replays the fits use (openloop.py), and `intarder sim` (cli.py).

May import: models/ and the base modules (units, paths, yamlfile, bounds); never ROS.
"""
