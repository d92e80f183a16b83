"""Scenarios and runs without ROS: the params-file overlays with named variants and every node's
parameters for a run (`definition`), the in-process closed loop that is the graph's deterministic twin
(`closed_loop`), and the metrics every run is judged by, whichever runner produced it (`metrics`).
"""
