"""Quadrotor attitude rig plant (rotational dynamics, rotors, faults) and its ROS 2 node."""
