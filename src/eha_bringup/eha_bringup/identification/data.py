"""Identification data of one bag: the sensor samples and the plant's applied inputs on the sample grid.

Only what a rig publishes is read (docs/identification.md): /eha/sensors/position, /eha/sensors/p1, p_head,
p_rod and /eha/plant/applied_input (the voltage the plant held over [t_{k-1}, t_k] and whether its valves
were held closed, stamped t_k). The simulator's /eha/truth/* topics are never read, so a bag of a real
rig and a bag of `eha run` are identified the same way.

Samples are placed on the grid t_k = t_0 + k dt by header stamp (dt from the median stamp spacing of the
position topic). A sensor sample that is missing is NaN (weight 0 in the fit); a missing applied input
ends a stretch, because the model cannot be stepped over an unknown input. `stretches` are the runs of
consecutive samples k0..k1 whose inputs u[k0+1..k1] are all known.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import BagDataError, RawTopic, Segment, open_bag
from eha_bringup.identification.errors import IdentificationDataError
from eha_common import topics

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

SENSOR_TOPICS: tuple[str, str, str, str] = (topics.POSITION, *topics.PRESSURES)
CHANNELS: tuple[str, str, str, str] = ("position", "p1", "p_head", "p_rod")
CHANNEL_UNITS: tuple[str, str, str, str] = ("m", "Pa", "Pa", "Pa")
READ_TOPICS: tuple[str, ...] = (*SENSOR_TOPICS, topics.APPLIED_INPUT)


@dataclass(frozen=True)
class IdData:
    """One bag on the sample grid (shape (n,) or (n, 4)); see the module docstring."""

    path: Path
    sample_period: float  # s
    t: FloatArray  # (n,) s since the first sample
    y: FloatArray  # (n, 4) [m, Pa, Pa, Pa], NaN where missing
    voltage: FloatArray  # (n,) V applied over [t_{k-1}, t_k], NaN where unknown (and at k = 0)
    hold: BoolArray  # (n,) valves held closed over [t_{k-1}, t_k] (safe state)
    stretches: tuple[Segment, ...]  # samples start..stop-1, every input u[start+1 .. stop-1] known

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return sum(s.n - 1 for s in self.stretches) * self.sample_period


def _decode(raw: RawTopic, fields: list[tuple[str, str]]) -> tuple[npt.NDArray[np.int64], FloatArray]:
    stamps: list[npt.NDArray[np.int64]] = []
    values: list[FloatArray] = []
    for _idx, rows in raw.by_length():
        if raw.msgtype == cdr.FLUID_PRESSURE:
            st, v, ok, _bad = cdr.decode_fluid_pressures(rows, raw.topic)
            vals = v[:, None]
        else:
            st, vals, ok, _bad = cdr.decode_joint_states(rows, fields, raw.topic)
        stamps.append(st[ok])
        values.append(vals[ok])
    if not stamps:
        return np.zeros(0, dtype=np.int64), np.zeros((0, max(len(fields), 1)))
    return np.concatenate(stamps), np.concatenate(values)


def read_id_data(path: str | Path) -> IdData:
    """Read one bag (directory or .mcap / .db3 file). Raises IdentificationDataError naming what is missing."""
    p = Path(path)
    try:
        with open_bag(p) as bag:
            missing = [t for t in READ_TOPICS if t not in bag.topics or bag.topics[t].count == 0]
            if missing:
                present = ", ".join(sorted(bag.topics)) or "none"
                raise IdentificationDataError(
                    f"bag '{p}' has no messages on {', '.join(missing)} (topics in the bag: {present}); identification "
                    f"needs the sensors and {topics.APPLIED_INPUT} (the voltage the plant applied)"
                )
            for t in READ_TOPICS:
                want = cdr.FLUID_PRESSURE if t in topics.PRESSURES else cdr.JOINT_STATE
                if bag.topics[t].msgtype != want:
                    raise IdentificationDataError(
                        f"bag '{p}': topic {t} has type {bag.topics[t].msgtype}, expected {want}"
                    )
            raw = bag.read_raw(list(READ_TOPICS))
    except BagDataError as exc:
        raise IdentificationDataError(str(exc)) from exc
    decoded = {
        topics.POSITION: _decode(raw[topics.POSITION], [("position", topics.PISTON)]),
        **{t: _decode(raw[t], []) for t in topics.PRESSURES},
        topics.APPLIED_INPUT: _decode(raw[topics.APPLIED_INPUT], [("effort", n) for n in topics.APPLIED_NAMES]),
    }
    for t, (st, _v) in decoded.items():
        if st.size == 0:
            raise IdentificationDataError(f"bag '{p}': no message on {t} could be decoded")
    pos_st = np.unique(decoded[topics.POSITION][0])
    if pos_st.size < 20:
        raise IdentificationDataError(f"bag '{p}': only {pos_st.size} position samples; nothing to identify")
    dt_ns = int(np.median(np.diff(pos_st)))
    if dt_ns <= 0:
        raise IdentificationDataError(f"bag '{p}': the position samples carry no increasing header stamps")
    t0 = int(min(int(st.min()) for t, (st, _v) in decoded.items() if t in SENSOR_TOPICS))
    last = int(max(int(st.max()) for st, _v in decoded.values()))
    n = (last - t0 + dt_ns // 2) // dt_ns + 1

    def place(stamps: npt.NDArray[np.int64]) -> tuple[npt.NDArray[np.int64], BoolArray]:
        k = (stamps - t0 + dt_ns // 2) // dt_ns
        on_grid = (k >= 0) & (k < n) & (np.abs(stamps - t0 - k * dt_ns) * 4 <= dt_ns)
        return k, on_grid

    y = np.full((n, 4), np.nan)
    for ch, t in enumerate(SENSOR_TOPICS):
        st, vals = decoded[t]
        k, ok = place(st)
        y[k[ok], ch] = vals[ok, 0]
    y[~np.isfinite(y)] = np.nan
    voltage = np.full(n, np.nan)
    hold = np.zeros(n, dtype=np.bool_)
    st, vals = decoded[topics.APPLIED_INPUT]
    k, ok = place(st)
    good = ok & np.isfinite(vals[:, 0])
    voltage[k[good]] = vals[good, 0]
    hold[k[good]] = np.nan_to_num(vals[good, 1], nan=0.0) >= 0.5
    # A stretch k0..k1: the inputs of steps k0+1..k1 known.
    known = np.isfinite(voltage)
    known[0] = False
    stretches: list[Segment] = []
    i = 0
    while i < n - 1:
        if not known[i + 1]:
            i += 1
            continue
        start = i
        while i + 1 < n and known[i + 1]:
            i += 1
        stretches.append(Segment(start, i + 1))
    if not stretches:
        raise IdentificationDataError(
            f"bag '{p}': no two consecutive samples with a known applied input on {topics.APPLIED_INPUT}"
        )
    return IdData(
        path=p,
        sample_period=dt_ns / 1e9,
        t=np.arange(n, dtype=np.float64) * (dt_ns / 1e9),
        y=y,
        voltage=voltage,
        hold=hold,
        stretches=tuple(stretches),
    )
