# test_harness node: replays a scenario into the graph and judges the run.
# (The scenario itself comes in as the `scenario` parameter.)
test_harness:
  ros__parameters:
    output_dir: out/harness      # summary.json, signals.csv, plots
    plots: true                  # overview.png and retarder.png (intarder graph --no-plots: false)
    stall_timeout_s: 30.0        # [s] wall time without progress before the run is declared stalled
    start_timeout_s: 60.0        # [s] real time: wait this long for the expected nodes
    start_delay_s: 0.0           # [s] wall time before the first slot (a bag recorder: wait_for_recorder instead)
    duration_s: 0.0              # [s] run only this long (0: the scenario's duration)
