"""Hold-aware observer: five realtime watchdog trips, zero false flags (ROS-free, the node's own path).

The plant core steps as the realtime plant_sim does after a watchdog trip: the controller falls silent for
1 s, the plant holds (0 V, every valve closed) from 50 ms after its last command until the controller answers
again. The observer runs exactly as its node does in realtime: the sample matcher (SampleAssembler, realtime)
fed the four sensor parts, the commands and the plant's applied input (what /eha/plant/applied_input carries),
then SupervisedObserver (EKBUIO + detector) with the matched voltage and hold. Counter-check: without the
applied input (a driver that does not publish it, i.e. the observer before) the estimate is several mm off in
every hold and the filter inconsistent (mean NIS ~40x its 4 dof).
"""

from __future__ import annotations

import numpy as np

from eha_observer.config import ObserverConfig
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.sample_sync import Process, SampleAssembler
from eha_observer.supervisor import SupervisedObserver
from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

MS = 1_000_000
TRIPS = (2500, 4000, 5500, 7000, 8500)  # samples at which the controller falls silent
SILENCE = 1000  # samples without commands (1 s: a stalled or restarting controller)
TIMEOUT = 50  # samples: the plant's watchdog.command_timeout (50 ms)
N = 10000


def _run(publish_applied: bool) -> tuple[int, int, int, float, float]:
    """(flagged samples, held samples, observer hold samples, max position-estimate error m after the 2 s
    start-up, mean NIS over the held samples) of one run."""
    sim = PlantSimulator(SimulatorConfig.from_config({"seed": 5}))
    sync = SampleAssembler(MS, lockstep=False, timeout=1.0)
    sup = SupervisedObserver(make_observer(ObserverConfig.from_config()), FaultDetector())
    reference, last_cmd, hold = 0.3, 0.0, False
    flagged = held = 0
    silent_until = -1
    est_err = 0.0
    nis_hold: list[float] = []
    for k in range(N):
        s = sim.measure(k)
        actions = []
        if publish_applied and k > 0:
            volts, h = sim.applied_input
            actions += sync.add_applied(k * MS, volts, h, 0.0)
        for ch, value in enumerate(s.values()):
            actions += sync.add_sensor(k * MS, ch, float(value), 0.0)
        for a in actions:
            assert isinstance(a, Process)
            out = sup.process(a.y, a.valid, a.voltage, a.initialise, a.hold)
            flagged += int(out.flag)
            if out.estimate is not None and k >= 2000:
                est_err = max(est_err, abs(out.estimate.position - float(s.truth[1])))
                if hold:
                    nis_hold.append(out.estimate.nis)
        if k in TRIPS:
            silent_until = k + SILENCE
        if k < silent_until:
            # No command: the realtime plant holds the last one, then trips into its safe state.
            hold = hold or k >= silent_until - SILENCE + TIMEOUT
        else:
            x = float(s.truth[1])
            if x > 0.295:
                reference = 0.2
            elif x < 0.205:
                reference = 0.3
            last_cmd = float(np.clip(40.0 * (reference - x), -3.0, 3.0))
            sync.add_command(k * MS, last_cmd, 0.0)
            hold = False  # a fresh valid command resumes
        held += int(hold)
        sim.step(0.0 if hold else last_cmd, hold=hold)
    return flagged, held, sync.counters.hold_samples, est_err, float(np.mean(nis_hold))


def test_five_realtime_watchdog_trips_raise_no_false_flag() -> None:
    flagged, held, observed, err, nis = _run(publish_applied=True)
    print(
        f"\nhold-aware: {len(TRIPS)} trips, {held} samples in hold, {flagged} flagged samples, position-estimate"
        f" error max {err * 1e3:.2f} mm, mean NIS in hold {nis:.2f} (4 dof)"
    )
    assert held == len(TRIPS) * (SILENCE - TIMEOUT)
    assert observed == held  # every held interval predicted in hold
    assert flagged == 0
    assert err < 1e-3
    assert 3.5 < nis < 4.5  # consistent through the holds: chi-square with 4 dof
    # The same run, the observer on the commands only (a driver without the topic; the observer before): it
    # predicts a moving piston in every hold. On this plant the pressure updates pull it back enough that d^s
    # stayed below kappa here (max ~15 mm), but the estimate is 6 mm off and the filter inconsistent.
    flagged_u, _, observed_u, err_u, nis_u = _run(publish_applied=False)
    print(
        f"on the commands only: {flagged_u} flagged samples, position-estimate error max {err_u * 1e3:.2f} mm,"
        f" mean NIS in hold {nis_u:.1f}"
    )
    assert observed_u == 0
    assert err_u > 4 * err and nis_u > 10.0
