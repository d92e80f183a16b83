"""`eha play BAG` into an observer node, as docs/tuning.md shows it: the observer started with its default
configuration (it pins its sources: docs/security.md) processes the replayed samples, because the player
publishes each ring topic from the node a reader expects by default (`plant_sim`, `controller`). An
observer that expects another source (`sources.plant: lab_driver`, a bench set up for a hardware driver)
makes `eha play` refuse at once (exit 2), naming the reader and the option or parameter that fixes it;
with the option it names, the replay goes through.

The observer node runs in this process on the player's private domain; what it publishes on
/eha/observer/estimate is compared with the bag: every estimate carries a stamp of a replayed sample, the
samples after the first one processed are (nearly) all there, and the estimated position follows the
recorded true position (an independent reference: the simulated plant's truth in the bag)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_bringup.bag.reader import read_recording
from eha_bringup.bag.synthetic import SyntheticBag, write_closed_loop_bag
from eha_bringup.graph.testing import eha, ros_env
from eha_common import testing, topics
from eha_observer.observer_node import ObserverNode

pytestmark = pytest.mark.ros
NS = 1_000_000_000
N = 1500  # samples (1.5 s) in the bag


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> SyntheticBag:
    return write_closed_loop_bag(tmp_path_factory.mktemp("bags") / "run", duration=N / 1000, seed=11)


class Bench:
    """An observer node (parameters as given, else config/observer.yaml) and a listener of its estimate."""

    def __init__(self, ctx, overrides: list[Parameter]) -> None:  # type: ignore[no-untyped-def]
        self.node = ObserverNode(
            context=ctx, parameter_overrides=[Parameter("calibration_time", value=0.3), *overrides]
        )
        self.peer = rclpy.create_node("estimate_listener", context=ctx)
        self.estimates: dict[int, float] = {}
        self.peer.create_subscription(JointState, topics.ESTIMATE, self._on_estimate, topics.RELIABLE_QOS)
        self.exe = testing.make_executor(ctx)
        self.exe.add_node(self.node)
        self.exe.add_node(self.peer)

    def _on_estimate(self, m: JointState) -> None:
        self.estimates[int(m.header.stamp.sec) * NS + int(m.header.stamp.nanosec)] = float(m.position[0])

    def run(self, *args: str, env: dict[str, str], timeout: float = 90.0):  # type: ignore[no-untyped-def]
        proc = eha("play", *args, env=env)
        testing.spin_until(self.exe, lambda: proc.p.poll() is not None, timeout)
        # A loaded machine's observer may be seconds behind the player: spin until no estimate came for 2 s.
        deadline = time.monotonic() + timeout
        seen = -1
        while len(self.estimates) != seen and time.monotonic() < deadline:
            seen = len(self.estimates)
            testing.spin_until(self.exe, lambda: False, 2.0)
        return proc

    def close(self) -> None:
        self.exe.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


def check_replayed(estimates: dict[int, float], bag: SyntheticBag) -> None:
    stamps = np.round(bag.t * NS).astype(np.int64)
    index = {int(s): i for i, s in enumerate(stamps)}
    assert estimates, "the observer published no estimate of the replay"
    got = sorted(estimates)
    assert set(got) <= set(index), "estimates carry stamps that are not the bag's samples"
    first = index[got[0]]
    # From its first processed sample on, the observer answered (nearly) every replayed sample (best-effort
    # sensor messages may be lost on a loaded machine: 80 % at least), up to the end of the bag.
    assert len(got) >= 0.8 * (N - first), (len(got), first)
    assert index[got[-1]] >= N - 50
    assert first < N // 2, f"the observer started only at sample {first}"
    # The estimate follows the recorded true position (no fault in this bag; measured: ~0.25 mm off, the
    # position sensor's noise is ~10 mm).
    rec = read_recording(bag.path)
    truth = dict(zip(rec.stamp_ns.tolist(), rec.truth_position.tolist(), strict=True))  # type: ignore[union-attr]
    err = np.array([estimates[s] - truth[s] for s in got])
    assert np.median(np.abs(err)) < 1e-3, np.median(np.abs(err))


def test_play_into_an_observer_with_its_default_configuration(bag: SyntheticBag) -> None:
    env = ros_env()
    with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx:
        bench = Bench(ctx, [])
        try:
            # docs/tuning.md: start the observer, then `eha play BAG --rate R` (with a wait for the reader).
            proc = bench.run(str(bag.path), "--rate", "0.5", "--wait-for-subscribers", "20", env=env)
            assert proc.wait() == 0, proc.text()
        finally:
            bench.close()
    text = proc.text()
    assert "/eha/sensors/position [sensor_msgs/msg/JointState]" in text and "from /plant_sim" in text, text
    assert "from /controller" in text, text
    check_replayed(bench.estimates, bag)


def test_play_names_the_reader_that_rejects_it_and_plays_with_the_fix_it_names(bag: SyntheticBag) -> None:
    env = ros_env()
    with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx:
        bench = Bench(ctx, [Parameter("sources.plant", value="lab_driver")])  # a bench for a hardware driver
        try:
            refused = bench.run(str(bag.path), "--rate", "0.5", "--wait-for-subscribers", "20", env=env)
            assert refused.wait() == 2, refused.text()
            assert not bench.estimates, "a refused replay reached the observer"
            fixed = bench.run(
                str(bag.path), "--rate", "0.5", "--wait-for-subscribers", "20", "--node-name", "plant=lab_driver",
                env=env,
            )  # fmt: skip
            assert fixed.wait() == 0, fixed.text()
        finally:
            bench.close()
    text = refused.text()
    assert "refused" in text and "observer accepts /eha/sensors/position only from /lab_driver" in text, text
    assert "--node-name plant=lab_driver" in text and "-p sources.plant:=plant_sim" in text, text
    assert "playing" not in text, text  # refused before publishing anything
    assert "from /lab_driver" in fixed.text(), fixed.text()
    check_replayed(bench.estimates, bag)


def test_bad_node_names_are_named(bag: SyntheticBag) -> None:
    env = ros_env()
    p = eha("play", str(bag.path), "--node-name", "pump=lab_driver", env=env)
    assert p.wait() == 2 and "unknown role 'pump'" in p.text(), p.text()
    p = eha("play", str(bag.path), "--node-name", "plant=9lab", env=env)
    assert p.wait() == 2 and "'9lab' is not a ROS node name" in p.text(), p.text()
