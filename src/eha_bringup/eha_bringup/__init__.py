"""eha-ftc bring-up: the `eha` command line (`cli`, `commands/`) and what it runs, one subpackage per
concern: the ROS graph (`graph/`), scenarios and the in-process loop (`scenario/`), the bag format
(`bag/`), recording and replay nodes (`recording/`), detector tuning (`tuning/`), results and reports
(`results/`) and benchmarks (`bench/`). Dependencies run one way: commands -> features -> bag/graph -> cores.
"""
