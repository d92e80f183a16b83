"""The bag Writer in a child process: the recorder's file work off the control loop's CPU.

ROS-free. rosbags' MCAP writer costs ~10-15 us of Python per message; at 1 kHz x 13 topics that is 15-20 % of
the loop thread (docs/performance.md). `WriterProcess` offers the calls the recorder makes on a rosbags
Writer (add_connection, write, set_custom_data, close, abort, counts) and runs the real Writer in a child
process (spawned: it never inherits the middleware's threads). Messages are batched (`BATCH` per send) into a
pipe enlarged to `PIPE_BYTES`, so the loop pays one small pickle per batch; when the child falls behind the pipe
holds ~1 s of a run, after that a send waits (never loses). `flush()` hands the open chunk to the OS in the
child (bag/writer.flush: what a SIGKILL of the recording process loses is bounded as before). `close()` waits
until the child has written everything and the bag is complete.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import subprocess
import sys
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from eha_bringup.errors import BagExistsError, RecorderError

BATCH = 64  # messages per send
PIPE_BYTES = 1 << 20  # requested pipe capacity (Linux F_SETPIPE_SZ; capped by /proc/sys/fs/pipe-max-size)
_F_SETPIPE_SZ = 1031
_CLOSE_TIMEOUT_S = 300.0


@dataclass(frozen=True)
class ConnectionHandle:
    """The parent's stand-in for a rosbags Connection (what `write` is given)."""

    id: int
    topic: str
    msgtype: str


def _serve(inbox: Any, outbox: Any, path: str) -> None:
    """Child: own the rosbags Writer; apply the parent's commands in order."""
    from eha_bringup.bag import writer as bag_writer

    try:
        w = bag_writer.open_writer(path)
    except BagExistsError as exc:
        outbox.send(("error", str(exc)))
        return
    outbox.send(("ok", ""))
    conns: dict[int, Any] = {}
    while True:
        try:
            cmd = inbox.recv()
        except EOFError:  # the parent died: finish what we have, so the bag is readable
            w.close()
            return
        op = cmd[0]
        if op == "w":
            write = w.write
            for cid, stamp, data in cmd[1]:
                write(conns[cid], stamp, data)
        elif op == "conn":
            _, cid, topic, msgtype, kwargs = cmd
            conns[cid] = w.add_connection(topic, msgtype, **kwargs)
        elif op == "custom":
            w.set_custom_data(cmd[1], cmd[2])
        elif op == "flush":
            bag_writer.flush(w)
        elif op == "close":
            try:
                w.close()
            except OSError as exc:
                outbox.send(("error", str(exc)))
                return
            outbox.send(("ok", ""))
            return
        elif op == "abort":
            return


class WriterProcess:
    """A rosbags Writer (MCAP, v9) for the new bag directory `path`, running in a child process."""

    def __init__(self, path: str | Path) -> None:
        path = Path(path)
        if path.exists():
            raise BagExistsError(
                f"output bag directory '{path}' exists already; choose another name with -o "
                "(a recorded bag is never overwritten)"
            )
        # A fresh interpreter (`python -m eha_bringup.bag.writer_process IN_FD OUT_FD PATH`): it inherits neither
        # the middleware's threads (fork) nor re-runs the parent's __main__ (multiprocessing's spawn).
        child_in, parent_out = os.pipe()
        parent_in, child_out = os.pipe()
        with contextlib.suppress(OSError):  # else the default 64 KiB pipe: sends wait sooner, nothing is lost
            fcntl.fcntl(parent_out, _F_SETPIPE_SZ, PIPE_BYTES)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "eha_bringup.bag.writer_process", str(child_in), str(child_out), str(path)],
            pass_fds=(child_in, child_out),
            start_new_session=True,  # a Ctrl-C at the terminal reaches the recorder, which then closes the bag
        )
        os.close(child_in)
        os.close(child_out)
        self._out = Connection(parent_out, readable=False)
        self._in = Connection(parent_in, writable=False)
        status, text = self._reply(60.0)
        if status != "ok":
            self._proc.wait(5.0)
            raise BagExistsError(text)
        self._batch: list[tuple[int, int, bytes]] = []
        self._next_id = 0
        self.counts: dict[int, int] = {}
        self._closed = False

    def _reply(self, timeout: float) -> tuple[str, str]:
        if not self._in.poll(timeout):
            raise RecorderError(f"bag writer process did not answer within {timeout:g} s")
        try:
            reply: tuple[str, str] = self._in.recv()
        except EOFError:
            raise RecorderError("bag writer process ended unexpectedly") from None
        return reply

    def _send(self, cmd: tuple[Any, ...]) -> None:
        try:
            self._out.send(cmd)
        except (BrokenPipeError, OSError) as exc:
            raise RecorderError(f"bag writer process is gone: {exc}") from exc

    def _send_batch(self) -> None:
        if self._batch:
            batch, self._batch = self._batch, []
            self._send(("w", batch))

    def add_connection(self, topic: str, msgtype: str, **kwargs: Any) -> ConnectionHandle:
        self._send_batch()  # messages of earlier connections keep their order relative to this one
        cid = self._next_id
        self._next_id += 1
        self._send(("conn", cid, topic, msgtype, kwargs))
        self.counts[cid] = 0
        return ConnectionHandle(cid, topic, msgtype)

    def write(self, connection: ConnectionHandle, timestamp: int, data: bytes) -> None:
        self._batch.append((connection.id, timestamp, bytes(data)))
        self.counts[connection.id] += 1
        if len(self._batch) >= BATCH:
            self._send_batch()

    def set_custom_data(self, key: str, value: str) -> None:
        self._send(("custom", str(key), str(value)))

    def flush(self) -> bool:
        """Send what is batched and have the child hand its open chunk to the OS."""
        self._send_batch()
        self._send(("flush",))
        return True

    def close(self) -> None:
        """Write everything, finish the bag; returns when the child is done. OSError if the child failed."""
        if self._closed:
            return
        self._closed = True
        self._send_batch()
        self._send(("close",))
        status, text = self._reply(_CLOSE_TIMEOUT_S)
        self._proc.wait(10.0)
        if status != "ok":
            raise OSError(text)

    def abort(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(RecorderError):  # already gone: nothing to stop
            self._send(("abort",))
        self._proc.wait(10.0)


def main(argv: list[str] | None = None) -> int:
    """Child entry point: `python -m eha_bringup.bag.writer_process IN_FD OUT_FD BAG_PATH`."""
    args = sys.argv[1:] if argv is None else argv
    _serve(Connection(int(args[0]), writable=False), Connection(int(args[1]), readable=False), args[2])
    return 0


if __name__ == "__main__":
    sys.exit(main())
