"""The bag format: raw CDR encoding and decoding (`cdr`), writing rosbag2/MCAP (`writer`), reading a
recording into stamp-aligned arrays (`reader`), recovering a bag after a crash (`recovery`), bags made
from in-process runs (`synthetic`), the message types a bag may hold (`message_types`) and the QoS a bag
records and a recorder matches (`qos`, the one module here that needs rclpy).
"""
