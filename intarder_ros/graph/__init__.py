"""Starting and supervising a graph run (`intarder graph`, `intarder ecu`): what to start,
the processes and their environments, supervising them to the end.

- supervisor.py: GraphOptions, the plan of a run and its supervision (run_graph);
- processes.py: environments, commands, starting and stopping processes, logs;
- ecu_program.py: `intarder ecu`, the emulated ECU as a program of its own on a CAN bus;
- cli.py: the `intarder graph` and `intarder bench graph` commands;
- bench/: the graph's benchmarks (`intarder bench graph`, `intarder bench can --processes`).

May import: nodes/, runtime/, sim/, can/, bags/, live/ and the base modules.
"""
