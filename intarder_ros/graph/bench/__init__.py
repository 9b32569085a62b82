"""Benchmarks of the node graph: plan.py (`intarder bench graph`: which runs, the verdicts),
runs.py (one measured run each), floor_probe.py (the host's 1 kHz floor), live.py (the live
view's cost), can_processes.py (`intarder bench can --processes`: CAN across processes).

May import: graph/, nodes/, runtime/ and what they import.
"""
