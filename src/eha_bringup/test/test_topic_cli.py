"""`eha topic list | echo | hz | info` and `eha node list` against a test talker in another process.

The talker publishes best effort (like the plant's sensor topics): a reliable subscriber would receive
nothing, so echo / hz prove they matched the publisher's QoS.
"""

from __future__ import annotations

import re
import signal
import time
from collections.abc import Iterator

import pytest

from eha_bringup.graph.testing import Proc, eha, ros_env, talker

pytestmark = pytest.mark.ros
TOPIC = "/eha/test/joint"
RATE = 200.0


@pytest.fixture(scope="module")
def graph() -> Iterator[tuple[dict[str, str], Proc]]:
    env = ros_env()
    pub = talker("--topic", TOPIC, "--rate", str(RATE), "--best-effort", "--node-name", "eha_test_talker", env=env)
    try:
        yield env, pub
    finally:
        pub.stop(signal.SIGINT)


def run(env: dict[str, str], *args: str, timeout: float = 60.0) -> Proc:
    proc = eha(*args, env=env)
    assert proc.wait(timeout) == 0, proc.text()
    return proc


def test_topic_list_shows_the_topic_and_its_type(graph) -> None:  # type: ignore[no-untyped-def]
    env, _ = graph
    out = run(env, "topic", "list", "-t").out
    assert f"{TOPIC} [sensor_msgs/msg/JointState]" in out
    assert "/eha/test/latched [std_msgs/msg/String]" in out


def test_topic_echo_once_prints_the_message(graph) -> None:  # type: ignore[no-untyped-def]
    env, _ = graph
    out = run(env, "topic", "echo", TOPIC, "--once", "--timeout", "20").out
    assert out[-1] == "---" and out.count("---") == 1
    i = out.index("position:")
    k = float(out[i + 1].removeprefix("- "))
    assert k >= 0 and k == int(k)  # the talker sends position [k]
    assert "velocity: []" in out and "name:" in out and "- piston" in out
    # A latched topic is received by a transient-local subscription, long after it was published.
    latched = run(env, "topic", "echo", "/eha/test/latched", "-n", "1", "--timeout", "20").out
    assert latched == ["data: hello", "---"]


def sent_rate(pub: Proc, since_ns: int, until_ns: int) -> float:
    """The talker's achieved send rate [Hz] between two of its ticks inside [since_ns, until_ns]."""
    ticks = [(int(m[1]), int(m[2])) for line in list(pub.out) if (m := re.match(r"^tick (\d+) (\d+)$", line))]
    inside = [(n, t) for n, t in ticks if since_ns <= t <= until_ns]
    assert len(inside) >= 2, (since_ns, until_ns, ticks[-3:])
    (n0, t0), (n1, t1) = inside[0], inside[-1]
    return (n1 - n0) / ((t1 - t0) / 1e9)


def test_topic_hz_reports_the_rate(graph) -> None:  # type: ignore[no-untyped-def]
    env, pub = graph
    start = time.monotonic_ns()
    out = "\n".join(run(env, "topic", "hz", TOPIC, "--duration", "2.5", "--timeout", "20").out)
    # Judged against the rate the talker achieved meanwhile (measured here: a starved talker sends late and
    # catches up), not against its nominal 200 Hz; 15 % covers the hz window's edges and receive jitter.
    rate = sent_rate(pub, start, time.monotonic_ns())
    rates = [float(x) for x in re.findall(r"average rate: ([0-9.]+)", out)]
    assert rates, out
    assert rates[-1] == pytest.approx(rate, rel=0.15), (rates[-1], rate)
    m = re.findall(r"min: ([0-9.]+)s max: ([0-9.]+)s std dev: ([0-9.]+)s window: (\d+)", out)[-1]
    lo, hi, _std, window = float(m[0]), float(m[1]), float(m[2]), int(m[3])
    # min / max are printed to 1 ms (as `ros2 topic hz` does): the mean period lies between them to within half
    # of that last digit (a steady 200 Hz talker prints "max: 0.005s" for a true max of up to 5.0005 ms).
    half_digit = 0.0005
    assert lo - half_digit <= 1.0 / rate <= hi + half_digit and window >= 0.5 * rate


def test_topic_info_names_the_publisher_qos(graph) -> None:  # type: ignore[no-untyped-def]
    env, _ = graph
    out = run(env, "topic", "info", "-v", TOPIC).out
    assert out[0] == "Type: sensor_msgs/msg/JointState" and "Publisher count: 1" in out
    assert any(line.strip().startswith("/eha_test_talker: best_effort, volatile") for line in out)


def test_node_list_shows_the_node(graph) -> None:  # type: ignore[no-untyped-def]
    env, _ = graph
    out = run(env, "node", "list").out
    assert "/eha_test_talker" in out
    assert not any(n.startswith("/_eha") for n in out)  # our own hidden CLI node is not listed


def test_unknown_topic_is_a_clear_error(graph) -> None:  # type: ignore[no-untyped-def]
    env, _ = graph
    proc = eha("topic", "echo", "/eha/nothing/here", "--timeout", "1", env=env)
    assert proc.wait(60.0) == 2
    assert "no publisher on topic '/eha/nothing/here' within 1 s" in "\n".join(proc.err)
