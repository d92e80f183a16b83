"""The Jazzy `main()` form shared by every eha node: init, spin with timeouts, clean shutdown."""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
import yaml
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.task import Future

from eha_common.errors import ConfigFileError, ParameterError
from eha_common.schema import _Loader

EXIT_BAD_PARAMETER = 2
SPIN_SLICE_S = 0.1  # s: the longest a node's spin goes without looking at rclpy.ok() (shutdown)


class Spinner:
    """Serve an EventsExecutor's events for a slice of time in one call.

    `spin_once(timeout)` returns after one event: a node taking six messages a cycle goes back and forth
    between Python and the executor six times, and each return and re-entry costs more than the event's own
    dispatch. `spin_until_future_complete` with a future that never completes serves every event in the slice
    inside the executor (this rclpy build's `spin()` takes no timeout and then ignores SIGTERM). 4-process
    lockstep ring, alternated runs: +7-29 % cycles per second (docs/performance.md).
    """

    def __init__(self, executor: Any) -> None:  # an EventsExecutor (a factory function, not a type, for mypy)
        self._executor = executor
        self._never = Future()

    def spin_for(self, timeout_s: float = SPIN_SLICE_S) -> None:
        """Serve events for `timeout_s` s (returns early only when the context shuts down)."""
        self._executor.spin_until_future_complete(self._never, timeout_s)


def check_params_files(args: Sequence[str]) -> None:
    """Read every `--params-file` of `args` before rcl does; ConfigFileError naming the file and the problem.

    rcl's own parser reports a YAML syntax error as "Error parsing a event near line 3" from inside
    rclpy.init (a traceback, exit code 1); this gives the file, line and column and lets main exit with 2.
    """
    argv = list(args)
    for i, arg in enumerate(argv[:-1]):
        if arg != "--params-file":
            continue
        path = Path(argv[i + 1])
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigFileError(f"cannot read parameter file {path}: {exc.strerror}") from exc
        try:
            doc = yaml.load(text, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
        except yaml.YAMLError as exc:
            raise ConfigFileError(f"parameter file {path} is not valid YAML: {exc}") from exc
        if not isinstance(doc, dict):
            raise ConfigFileError(f"parameter file {path} must map node names to 'ros__parameters'")
        for key, section in doc.items():
            if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
                raise ConfigFileError(f"parameter file {path}: section '{key}' must hold a 'ros__parameters' mapping")


def spin_node(
    make_node: Callable[[], Node],
    args: Sequence[str] | None = None,
    run: Callable[[EventsExecutor, Node], None] | None = None,
) -> int:
    """Run one node until shutdown; returns the process exit code.

    `run(executor, node)`, if given, drives the node first (a paced loop, eha_common.paced_loop); when it
    returns the node is spun as usual until shutdown.
    A bad parameter or parameter file ends the process with exit code 2 and a message naming it.
    The EventsExecutor is spun with a timeout: without one it ignores SIGTERM in this rclpy build.
    """
    argv = list(args) if args is not None else sys.argv
    try:
        check_params_files(argv)
        rclpy.init(args=argv)
    except ConfigFileError as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    except RuntimeError as exc:  # rclpy's RCLError: arguments rcl cannot parse
        print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    node: Node | None = None
    code = 0
    try:
        node = make_node()
        executor = EventsExecutor()
        executor.add_node(node)
        if run is not None:
            run(executor, node)
        spinner = Spinner(executor)
        while rclpy.ok():
            try:
                spinner.spin_for()
            except RuntimeError:
                # EventsExecutor race at Ctrl-C / SIGTERM: an event converted while the context shuts down
                # ("Unable to convert call argument '0'"). Only then is it a clean stop; otherwise re-raise.
                if rclpy.ok():
                    raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except SystemError as exc:
        # Ctrl-C / SIGINT landing inside a compiled (numba) call surfaces as SystemError caused by the
        # KeyboardInterrupt: that is a normal stop too. Anything else is a real error.
        if not isinstance(exc.__cause__, KeyboardInterrupt):
            raise
    except (ParameterError, ConfigFileError) as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        code = EXIT_BAD_PARAMETER
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
