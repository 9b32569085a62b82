"""Starting and supervising a graph run (`intarder graph`, `intarder ecu`): what to start,
the processes and their environments, supervising them to the end.

- a run, top-down: plan.py (GraphOptions, the nodes, the CAN gateway's process, plan_run: every
  input checked before anything starts), processes.py (environments, commands, GraphRun; start_run
  starts the recorder, the live view, the nodes and the harness), supervisor.py (run_graph: plan,
  start, supervise, collect; the verdict and the exit code);
- ecu_program.py: `intarder ecu`, the emulated ECU as a program of its own on a CAN bus;
- cli.py: the `intarder graph`, `intarder bench graph` and `intarder bench can` commands;
- bench/: the graph's benchmarks (`intarder bench graph`, `intarder bench can --processes`).

May import: nodes/, runtime/, sim/, can/, bags/, live/ and the base modules.
"""
