"""The bag format, ROS-free: raw CDR encoding and decoding (`cdr`), writing rosbag2/MCAP (`writer`),
reading a recording into stamp-aligned arrays (`reader`), recovering a bag after a crash (`recovery`),
bags made from in-process runs (`synthetic`) and the message types a bag may hold (`message_types`).
"""
