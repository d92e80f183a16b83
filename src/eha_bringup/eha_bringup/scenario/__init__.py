"""Scenarios: the params-file overlays with named variants (`definition`) and the in-process closed
loop that runs one without ROS, the graph's deterministic twin (`closed_loop`).
"""
