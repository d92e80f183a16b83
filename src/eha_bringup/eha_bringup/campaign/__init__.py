"""Robustness campaigns (`eha campaign`): many closed-loop runs over seeds, faults and model mismatch (ROS-free)."""
