"""Recording and replay on the live graph: the recorder node (`recorder`), the bag player node
(`player`) and its ROS-free schedule (`playback`).
"""
