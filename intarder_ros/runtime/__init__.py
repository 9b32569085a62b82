"""The node framework and the 1 kHz loop: what every node of the graph shares, and running nodes.

- process_node.py: ProcessNode, a node of the process: where its publishers and subscriptions go, its
  executor callbacks under the container cycle's lock (the bag recorder is one);
- graph_node.py: GraphNode(ProcessNode), every graph node's base (health, /diagnostics), and ModelNode, a node with a model (its parameters); unknown_parameters.py: an
  override of a parameter a node does not declare refused at its start;
- loop_node.py: stepping in lockstep or in real time (pacing, catch-up, staleness);
- inputs.py: input buffers, the lockstep's rules against floods and garbage;
- messages.py: JointState <-> named vectors, reading checked and building; cdr.py: raw CDR layouts;
- harness_inputs.py: the harness's /harness/inputs message, built and read;
- qos.py: step lengths, QoS, history depths, input windows;
- period_stats.py: the loop's clock and O(1) timing statistics; wall_timer.py: a wall timer on a clock of its own;
- process.py: NodeProcess, what the nodes of one process share (the in-process manager, the cost
  account, the granted real-time settings, the stop), made by the process and handed to each node;
- runner.py: init, spin, signals, shutdown; container.py: several nodes in one process;
  cycle.py: the container's real-time cycle (the 1 kHz nodes on a thread of their own);
  intra_process.py: in-process delivery in the container; cost_split.py: where the loop thread's time goes;
  realtime_settings.py: scheduling, CPUs, memory.

May import: models/, sim/ (scenarios), topics, bounds, units, paths; never nodes/ or graph/ (the
container finds a node by its name, nodes/<name>.py, at run time).

Time modes
----------
- real time (default): one clock paces the 1 kHz loop (a bench with a real
  ECU): in a container the cycle thread (cycle.py), alone a wall timer. The pacing node (vehicle_dynamics; `pacing: timer`)
  steps at `rate_hz` with the newest valid inputs; model time follows the
  wall clock: a late tick catches up the steps it missed (MAX_CATCHUP), a
  longer stall is skipped and reported ("model time skipped [s]"). Every
  step's output is published, catch-up steps included, stamped with its model
  time on the wall clock (anchor + k * period). The other 1 kHz nodes
  (retarder_plant, bremsomatic_controller: `pacing: input`) have no timer:
  each message of their trigger input (/vehicle/joint_states) steps them as
  many periods as its stamp advanced (1 normally), with the newest value of
  their other inputs - the one-message-per-step rule of the sim-time lockstep.
  Real-time topics are reliable and volatile; an input subscription keeps 10
  messages (each is checked and counted, the newest wins: no backlog), a
  trigger subscription and every publisher MAX_CATCHUP + 50 (a catch-up burst
  steps a follower, and reaches a recorder, as often as the pacer stepped).
- sim time (`use_sim_time: true`): a lockstep without a master. Every output
  is stamped with its model time (step k at k * period). A node computes step
  k only when it holds each input at the stamp that step needs (the peers'
  outputs of step k-1 for the 1 kHz loop, the 10 Hz slot for slow inputs), so
  the result does not depend on scheduling: the same scenario twice gives the
  same numbers. The harness publishes /clock at every 10 Hz slot. Topics are
  reliable and transient-local (depth 200), so a node that starts late (or
  restarts) still gets what it missed and resumes at the step its peers wait for.
  No wall-clock read decides a value: a stamp whose message was rejected is
  filled only on evidence from the messages (inputs.py; doc/faults.md).
- composed (intarder_container): the same nodes and rules, but a message
  between two composed nodes is handed over in the process (intra_process.py), in
  publish order, and goes out on DDS only for subscribers outside it.
"""
