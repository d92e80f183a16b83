"""The Jazzy `main()` form shared by every eha node: init, spin with timeouts, clean shutdown."""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from eha_common.errors import ConfigFileError, ParameterError
from eha_common.param_names import check_ros_args, read_params_document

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
        read_params_document(argv[i + 1])
    check_ros_args(argv)  # section keys naming no node, `-p` node prefixes and spelling (eha_common.param_names)


def spin_node(
    make_node: Callable[[], Node],
    args: Sequence[str] | None = None,
    run: Callable[[EventsExecutor, Node], None] | None = None,
) -> int:
    """Run one node until shutdown; returns the process exit code, or, called with `args` None (the node's
    console script: the process's own command line), ends the process with it (`exit_now`).

    SIGINT / SIGTERM (Ctrl-C) stop the node between two spin slices (<= SPIN_SLICE_S), then it is destroyed and
    rclpy shut down: no callback ever runs on a shut-down context. A second signal while the first is pending
    (a node still starting up) raises KeyboardInterrupt at once.

    `run(executor, node)`, if given, drives the node first (a paced loop, eha_common.paced_loop); when it
    returns the node is spun as usual until shutdown.
    A bad parameter or parameter file ends the process with exit code 2 and a message naming it.
    The EventsExecutor is spun with a timeout: without one it ignores SIGTERM in this rclpy build.
    """
    argv = list(args) if args is not None else sys.argv
    stop = _StopRequest()
    try:
        check_params_files(argv)
        # No rclpy signal handlers: theirs shut the context down from the signal, while a callback may be running,
        # whose next publish or log then fails ("RCLError: ... context is invalid", a traceback at every Ctrl-C
        # under load). SIGINT / SIGTERM only ask the spin loop to stop between two slices; it shuts down after.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except ConfigFileError as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    except RuntimeError as exc:  # rclpy's RCLError: arguments rcl cannot parse
        print(f"[FATAL] cannot start: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_PARAMETER
    node: Node | None = None
    code = 0
    stop.install()
    try:
        node = make_node()
        executor = EventsExecutor()
        executor.add_node(node)
        if run is not None and not stop.requested:
            # A driving loop (the realtime plant's paced loop) watches rclpy.ok(): a stop now shuts the context
            # down at once, as rclpy's own handler would (the loop handles that); back to a plain request after.
            stop.shutdown_at_once = True
            run(executor, node)
            stop.shutdown_at_once = False
        spinner = Spinner(executor)
        while rclpy.ok() and not stop.requested:
            try:
                spinner.spin_for()
            except RuntimeError:
                # EventsExecutor race at Ctrl-C / SIGTERM: an event converted while the context shuts down
                # ("Unable to convert call argument '0'"). Only then is it a clean stop; otherwise re-raise.
                if rclpy.ok():
                    raise
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # SIGINT / SIGTERM while the node is still being made or driven (a cold numba cache compiles for seconds
        # under load): rclpy's handler shut the context down and the next rcl call fails with "RCLError: ...
        # context is invalid". That is a requested stop, not an error (exit 0, no traceback); a RuntimeError
        # while the context is still valid is a real error.
        if rclpy.ok():
            raise
    except SystemError as exc:
        # Ctrl-C / SIGINT landing inside a compiled (numba) call surfaces as SystemError caused by the
        # KeyboardInterrupt: that is a normal stop too. Anything else is a real error.
        if not isinstance(exc.__cause__, KeyboardInterrupt):
            raise
    except (ParameterError, ConfigFileError) as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        code = EXIT_BAD_PARAMETER
    finally:
        stop.closing = True  # a second Ctrl-C now must not cut the clean-up short (a traceback, a half-closed node)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.uninstall()
    if args is None:  # the process's own command line (`ros2 run`, the console script): the node is the program
        exit_now(code)
    return code


def exit_now(code: int) -> None:
    """End the process with `code` once the node is destroyed and rclpy shut down: the exit handlers run and
    stdout / stderr are flushed, the interpreter's teardown of numba, llvmlite and numpy is skipped (0.5-1.4 s
    of a node's exit on this machine, nothing of the node's left to do by then)."""
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):  # a closed or broken pipe: nothing more can be said on it
            stream.flush()
    os._exit(code)


class _StopRequest:
    """SIGINT / SIGTERM as a request the spin loop reads (`requested`); a second signal while the first is
    pending (a node stuck in start-up) raises KeyboardInterrupt, like Python's default handler; once the node is
    being closed (`closing`) signals are ignored."""

    def __init__(self) -> None:
        self.requested = False
        self.shutdown_at_once = False
        self.closing = False
        self._old: dict[int, Any] = {}

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)

    def uninstall(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, _signum: int, _frame: FrameType | None) -> None:
        if self.closing:
            return
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        if self.shutdown_at_once:
            rclpy.try_shutdown()
