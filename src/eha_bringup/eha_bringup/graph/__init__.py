"""Running the ROS graph: start the node processes or compose them in one (`launcher`, `composed`),
gate the start on discovery and matching, drive a scenario to its end, stop and collect (`run`), plus
short-lived CLI sessions on the live graph (`session`) and the CLI test helpers (`testing`).
"""
