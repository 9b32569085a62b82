"""Helpers of the CAN gateway node (nodes/can_gateway.py): plant_topics.py and ecu_topics.py are the
plant and the ECU role's sides of the topics (objects the gateway owns), callbacks.py what both do with
their callbacks, parse.py checks the ROS inputs, ecu_silence.py when the ECU's command was missing,
bag_frames.py the frames into the bag of a recorder composed beside the gateway.

May import: runtime/, can/, bags/ (bag_frames: the recorder's frame sink) and the base modules.
"""
