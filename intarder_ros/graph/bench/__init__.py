"""Benchmarks of the node graph: plan.py (`intarder bench graph`: the sitting, its configurations
in rounds), figures.py (medians and ranges over the rounds, ratios to the floor, the targets judged),
runs.py (one measured run each), floor_probe.py (the host's 1 kHz floors: the rclpy timer and a
thread sleeping to absolute deadlines), live.py (the live view's cost), can_processes.py (`intarder
bench can --processes`: CAN across processes).

May import: graph/, nodes/, runtime/ and what they import.
"""
