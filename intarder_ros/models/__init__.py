"""ROS-free physics: retarder, cooling, vehicle + driver, EST42 ECU.

Every model is a set of numba-compiled step functions on float64 state,
parameter, input and output vectors (x, p, u, y: named indices X_, P_, U_,
Y_, units in the names; the retarder and the engine brake take their few
inputs as scalars); the in-process engine (intarder_ros.sim) and the ROS
nodes (intarder_ros.nodes) call the same functions, so neither holds a copy
of the physics.

May import: units, paths and the other models only (no sim/, no ROS: test_layers).
"""
