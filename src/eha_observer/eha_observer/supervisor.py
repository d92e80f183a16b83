"""The observer as the node and the in-process runner run it: EKBUIO + detector + failure handling (ROS-free).

One `process` call per sample (the inputs of eha_observer.sample_sync.Process):

    sup = SupervisedObserver(Ekbuio(cfg, plant), FaultDetector(dcfg))
    out = sup.process(y_k, valid_k, u_{k-1}, initialise)
    out.estimate          # Estimate of sample k, or None (the observer could not initialise on this sample)
    out.flag              # the detector's fault flag for d^s_k
    out.estimate_usable   # False while re-calibrating after a failure: the estimate is the sensor's copy
    out.failure           # the ObserverError of this sample (the filter was reset), or None

Failure handling (docs/observer.md "Failures", docs/safety.md): a non-finite prediction, a non-positive-
definite innovation covariance, or a covariance that diverged (CovarianceError: non-finite, or normalised
trace above `health.max_covariance_trace`) resets the filter and the detector and re-initialises it at once
from the same sample's measurements (so every sample still gets its outputs). The new start-up calibration
trusts the position sensor, which may be the faulty one: until it is over, the estimate is marked unusable
(`estimate_usable` False), the node publishes the estimate without a position and the FTC switch treats it
like a missing estimate (hold, then no feedback: the loop stops instead of closing on the faulty sensor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy.typing as npt

from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import Ekbuio, Estimate
from eha_observer.errors import ObserverError
from eha_plant_sim.model import MODE_HOLD


@dataclass(frozen=True)
class SupervisedOutput:
    """Outputs of one sample (module docstring)."""

    estimate: Estimate | None
    flag: bool
    estimate_usable: bool
    failure: str | None


class SupervisedObserver:
    """EKBUIO + fault detector with the reset-and-recover rule of the module docstring."""

    def __init__(self, observer: Ekbuio, detector: FaultDetector) -> None:
        self.observer = observer
        self.detector = detector
        self.failures = 0  # resets after an ObserverError
        self.init_skipped = 0  # samples on which the observer could not (re-)initialise
        self.last_failure: str | None = None
        self.recovering = False  # re-calibrating after a failure: estimate not usable as feedback
        self.last: Estimate | None = None
        self.flag = False

    def reset(self, from_sensor: bool = False) -> None:
        """Start again (stream restart): the next sample initialises, with the normal start-up calibration.

        from_sensor : the piston is not known to be at its start-up position (a restart in mid-run): start the
        position from the reading (Ekbuio.reset).
        """
        self.observer.reset(from_sensor)
        self.detector.reset()
        self.recovering = False

    def process(
        self,
        y: npt.ArrayLike,
        valid: npt.ArrayLike | None,
        voltage: float,
        initialise: bool = False,
        hold: bool = False,
        from_sensor: bool = False,
    ) -> SupervisedOutput:
        """Predict with `voltage` (V over [t_{k-1}, t_k]; `hold`: the plant's safe state, every valve closed)
        and update with y_k [m, Pa, Pa, Pa] (module docstring). `from_sensor`: see `reset`."""
        if initialise:
            self.reset(from_sensor)
        failure: str | None = None
        mode = MODE_HOLD if hold else None  # None: the valve mode follows the voltage's sign
        try:
            est = self.observer.step(y, valid, voltage, mode)
        except ObserverError as exc:
            if not self.observer.initialized:
                self.init_skipped += 1  # no usable position to start from: try again on the next sample
                return SupervisedOutput(None, self.flag, False, None)
            failure = str(exc)
            self.failures += 1
            self.last_failure = failure
            self.observer.reset(from_sensor=True)  # mid-run: the piston is not at its start-up position
            self.detector.reset()
            self.recovering = True
            try:
                est = self.observer.step(y, valid, voltage, mode)  # re-initialise from this sample's measurements
            except ObserverError:
                self.init_skipped += 1
                self.flag = False
                return SupervisedOutput(None, False, False, failure)
        if self.recovering and not est.calibrating:
            self.recovering = False
        self.last = est
        self.flag = self.detector.update(est.sensor_fault)
        return SupervisedOutput(est, self.flag, not self.recovering, failure)
