"""One module per `eha` subcommand (or subcommand group); each defines `register(subparsers)`.

A module's `register` adds its parser and sets `func=callable(args) -> int` as the default. Heavy
imports (numba kernels, rclpy) happen inside the callables so `eha --help` stays fast.
"""

# Order shown in `eha --help`.
COMMAND_MODULES: tuple[str, ...] = (
    "experiments",
    "run",
    "report",
    "sim",
    "bench",
    "record",
    "topic",
    "node",
    "compare_controllers",
    "faults",
    "play",
    "tune",
    "campaign",
    "identify",
)
