"""Topic names and QoS profiles of the eha graph: the contract a hardware driver also honours.

Pure data (importing rclpy's QoS types only); README.md has the full table with units and rates.
"""

from __future__ import annotations

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_sensor_data,
)

# Plant / hardware driver outputs (sensor samples, 1 kHz, one header stamp per sample).
POSITION = "/eha/sensors/position"  # sensor_msgs/JointState, name ['piston'], position [m]
PRESSURE_P1 = "/eha/sensors/p1"  # sensor_msgs/FluidPressure [Pa], pump line
PRESSURE_HEAD = "/eha/sensors/p_head"  # sensor_msgs/FluidPressure [Pa], head chamber
PRESSURE_ROD = "/eha/sensors/p_rod"  # sensor_msgs/FluidPressure [Pa], rod chamber
PRESSURES = (PRESSURE_P1, PRESSURE_HEAD, PRESSURE_ROD)
# Evaluation only: no FTC node subscribes to these.
TRUTH = "/eha/truth/state"  # sensor_msgs/JointState, labelled (TRUTH_NAMES), SI values in `position`
TRUTH_NAMES = ("piston_velocity", "piston_position", "p1", "p_head", "p_rod", "sensor_fault")
# Plant input.
COMMAND = "/eha/command"  # sensor_msgs/JointState, name ['pump_motor'], effort [V], stamp of the sample it answers
# What the plant (or a hardware driver) actually applied over [t_{k-1}, t_k], stamped t_k (published with sample k):
# the voltage after its command guard and its safe state, and whether the valves were held closed.
APPLIED_INPUT = "/eha/plant/applied_input"  # sensor_msgs/JointState APPLIED_NAMES, effort [V, hold 0/1]
VALVE_HOLD = "valve_hold"
# Observer outputs.
ESTIMATE = "/eha/observer/estimate"  # sensor_msgs/JointState ['piston'] position [m], velocity [m/s]
ESTIMATE_PRESSURES = "/eha/observer/pressures"  # sensor_msgs/JointState labelled ['p1','p_head','p_rod'] [Pa]
FAULT_ESTIMATE = "/eha/observer/sensor_fault"  # sensor_msgs/JointState ['sensor_fault'] position = d^s [m]
FAULT_FLAG = "/eha/observer/fault_flag"  # std_msgs/Bool, transient local
# Sensor-fault isolation (eha_observer.isolation): JointState ISOLATION_NAMES, position = isolated 0/1,
# velocity = residual (d^s m for the position, normalised residual for the pressures), effort = statistic / threshold.
ISOLATION = "/eha/observer/isolation"  # sensor_msgs/JointState, reliable, every sample
ISOLATION_NAMES = ("position", "p1", "p_head", "p_rod")
ISOLATED_SENSORS = "/eha/observer/isolated_sensors"  # std_msgs/String 'p_head,position' ('' = none), latched, on change
# Online effective-parameter estimate (eha_observer.adaptation): JointState of the estimated factors, position =
# factor (1 = nominal), velocity = its std, effort = the group's first effective parameter (SI); at the
# diagnostics period, stamped with the latest sample.
MODEL_PARAMETERS = "/eha/observer/model_parameters"
# FTC switch outputs.
FEEDBACK = "/eha/ftc/feedback"  # sensor_msgs/JointState ['piston'] position [m], stamp of the sample
FEEDBACK_SOURCE = "/eha/ftc/source"  # std_msgs/String 'sensor' | 'estimate' | 'none', transient local
# Controller.
REFERENCE = "/eha/controller/reference"  # sensor_msgs/JointState ['piston'] position [m] (external reference)
CONTROLLER_SIGNALS = "/eha/controller/signals"  # sensor_msgs/JointState labelled internals
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"

PISTON = "piston"
PUMP_MOTOR = "pump_motor"
APPLIED_NAMES = (PUMP_MOTOR, VALVE_HOLD)

SENSOR_QOS: QoSProfile = qos_profile_sensor_data  # best effort, keep last 5, volatile
# The ring nodes' readers of best-effort inputs (sensors, applied input): best effort like the writers (so any
# writer matches), but deep. A best-effort reader's history is its only buffer: a burst of other traffic on the
# topic (a foreign publisher, dropped by the input guard only once taken) or a node briefly descheduled must
# outrun it by SENSOR_READER_DEPTH samples (1 s at 1 kHz) before a real sample is overwritten, unrepaired.
SENSOR_READER_DEPTH = 1000
SENSOR_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=SENSOR_READER_DEPTH,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
# Keep last, deep: the writer holds the last RELIABLE_DEPTH samples (10 s at 1 kHz) until every reader has
# acknowledged them, so a slow reader (the recorder on a loaded machine) loses nothing, while a reader that
# stops reading altogether (a SIGSTOPped tool) costs at most that many samples of memory and never blocks
# the writer: a keep-all writer would block each publish (Fast DDS max_blocking_time) once its history is
# full of samples the stalled reader never acknowledges, stalling the 1 kHz loop (docs/security.md).
RELIABLE_DEPTH = 10_000
RELIABLE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=RELIABLE_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
