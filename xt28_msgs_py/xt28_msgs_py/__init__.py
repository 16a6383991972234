"""The conventions both sides of the Xt28 stack agree on.

Topics, QoS, frames, joint order and numpy <-> ROS message conversions.
"""
