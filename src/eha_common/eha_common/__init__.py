"""The contract every eha node and a hardware driver share, and the plumbing that serves it.

Topics, message types and QoS (`topics`); the parameter schema and its ROS glue (`schema`,
`ros_params`, `ros_main`); the base exceptions (`errors`); the command guard and stream monitor the
safety rules use (`command_guard`, `watchdog`); the writer-side matching report (`matched`); fresh
standard messages for the per-sample path (`messages`) and their CDR bytes (`wire`); the numba switch
(`jit`) and the node test rig (`testing`). No physics: a driver package depends on this one, never on the
simulator.
"""
