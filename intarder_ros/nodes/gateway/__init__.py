"""Helpers of the CAN gateway node (nodes/can_gateway.py): parse.py checks its ROS inputs,
ecu_topics.py is its ECU role's side of the topics, ecu_silence.py when the ECU's command was missing.

May import: runtime/, can/ and the base modules.
"""
