"""Running the ROS graph: start the node processes (or compose them in one), gate the start on
discovery and matching, drive a scenario to its end, stop and collect (`launcher`, `composed`, `run`,
`qos`), plus short-lived CLI sessions on the live graph (`session`) and the CLI test helpers (`testing`).
"""
