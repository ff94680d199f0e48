"""The topic contract of the rig graph, as data (pure Python, no rclpy): what every node, bag,
tool and hardware bridge must agree on (docs/TOPICS.md, docs/BRIDGE_CONTRACT.md). ``exo_rig.qos``
turns the QoS rows into rclpy profiles; the bag writer stores them as the offered QoS.

Units everywhere: rad, rad/s, N·m, bar, s; stamps are integer ns (matched exactly, never
as floats). Joints are always matched by name, never by position alone.
"""
from __future__ import annotations

from dataclasses import dataclass

#: The rig's joints, in the order every array of the project uses (the one definition).
JOINT_NAMES = ("hip", "knee")

NS_PER_S = 1_000_000_000

# Topic names (relative, so a namespace or a remap applies; /diagnostics and /clock are global).
JOINT_STATES = "joint_states"
VALVE_COMMAND = "valve_command"
CONTROLLER_STATE = "controller_state"
REFERENCE = "reference"
PLANT_DIAGNOSTICS = "plant_diagnostics"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

@dataclass(frozen=True)
class TopicQos:
    """The QoS a topic is offered with (rclpy names, lower case)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 100    # the 2 kHz streams: a reader may lag 50 ms without losing a sample


@dataclass(frozen=True)
class Topic:
    name: str          # relative name (global for /diagnostics, /clock)
    type_name: str     # pkg/msg/Type
    qos: TopicQos


STREAM_QOS = TopicQos()
#: What a real-time loop subscribes its 2 kHz input with (the controller /joint_states, the
#: plant or a bridge /valve_command): it never waits for a lost sample to be repeated (why:
#: docs/TOPICS.md). The offering writers stay reliable for the recorder.
LOOP_INPUT_QOS = TopicQos(reliability="best_effort")
REFERENCE_QOS = TopicQos(durability="transient_local", depth=10)
DIAGNOSTICS_QOS = TopicQos(depth=10)

#: Every topic of the graph, with the QoS it is offered with (senders, rates and meaning:
#: docs/TOPICS.md): every stream reliable, so that the recorder keeps every message. The
#: reference is transient local, so a late controller gets the windows.
TOPICS = {t.name: t for t in (
    Topic(JOINT_STATES, "sensor_msgs/msg/JointState", STREAM_QOS),
    Topic(VALVE_COMMAND, "exo_msgs/msg/ValveCommand", STREAM_QOS),
    Topic(CONTROLLER_STATE, "exo_msgs/msg/ControllerState", STREAM_QOS),
    Topic(REFERENCE, "trajectory_msgs/msg/JointTrajectory", REFERENCE_QOS),
    Topic(PLANT_DIAGNOSTICS, "exo_msgs/msg/PlantDiagnostics", STREAM_QOS),
    Topic(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", DIAGNOSTICS_QOS),
    Topic(CLOCK, "rosgraph_msgs/msg/Clock", STREAM_QOS),
)}


def absolute_name(name: str) -> str:
    """``joint_states`` -> ``/joint_states`` (a bag's name); global names as they are."""
    return name if name.startswith("/") else "/" + name


#: The rig's five streams as absolute names (a simulated run's bag, ``exo monitor``'s topics).
STREAM_TOPICS = tuple(map(absolute_name, (
    JOINT_STATES, VALVE_COMMAND, CONTROLLER_STATE, PLANT_DIAGNOSTICS, REFERENCE)))
#: What a run of the rig records (the recorder's default topics; the plant's
#: ``wait_for_recorder`` waits for a recorder to subscribe to each of them).
RIG_TOPICS = (*STREAM_TOPICS, absolute_name(DIAGNOSTICS))


# ----------------------------------------------------------------------------- time stamps


def stamp_ns(stamp) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def set_stamp(stamp, t_ns: int) -> None:
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(t_ns, NS_PER_S)


def seconds_to_ns(t_s: float) -> int:
    """Seconds (a config or parameter value) to integer nanoseconds, rounded."""
    return int(round(t_s * NS_PER_S))
