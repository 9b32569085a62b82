"""Helpers of the test harness node (nodes/test_harness.py), objects the harness owns and tells what
they need: report.py writes the end of a run (summary, signals, plots, verdict; a scenario's
`reference:` judged by compare/), watchdog.py finds stalled, hung and doubled nodes.

May import: runtime/, sim/, compare/ (a reference run), nodes/gateway/ (the ECU's silence) and the base modules.
"""
