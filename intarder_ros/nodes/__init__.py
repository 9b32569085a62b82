"""The ROS nodes of the graph, one file a node (its `main` is the console script of the same name):
retarder_plant, vehicle_dynamics, bremsomatic_controller, cooling_system (the models), can_gateway,
test_harness, bag_recorder, live_view. Thin wrappers: the physics is in models/, the loop and the
node framework in runtime/.

- gateway/: the CAN gateway's helpers (input checks, the ECU role's topics, the ECU's silence);
- harness/: the test harness's helpers (the end of a run, the watchdog).

May import: runtime/, models/, sim/, can/, bags/, live/ and the base modules; never graph/.
"""
