"""rosbag2 bags without `ros2 bag`: record, replay, inspect, export, plot.

Everything here is written on the `rosbags` library: bags are ordinary
rosbag2 folders (metadata.yaml version 9 + one MCAP file) that `ros2 bag`
on Jazzy, Foxglove Studio and PlotJuggler open. Only `player` and the
recorder node (`intarder_ros.nodes.bag_recorder`) need rclpy; the rest
runs without ROS.

Modules: `writer` (BagWriter, BackgroundWriter, record_messages),
`reader` (open_bag), `info`, `export` (CSV), `plots`, `units`,
`timeline` (the player's ROS-free timing), `player` (rclpy publishing),
`cli` (the `intarder bag` command).

May import: sim/, models/, topics and the base modules; rclpy only in the player and the recorder's helpers.
"""
from intarder_ros.bags.errors import BagError

__all__ = ["BagError"]
