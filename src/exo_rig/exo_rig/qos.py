"""rclpy QoS profiles of the topic contract (the rows of ``exo_rig.contract.TOPICS``)."""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from exo_rig.contract import (
    DIAGNOSTICS_QOS,
    LOOP_INPUT_QOS,
    REFERENCE_QOS,
    STREAM_QOS,
    TopicQos,
)


def profile(qos: TopicQos, depth: int | None = None) -> QoSProfile:
    """The rclpy profile of a contract QoS row (``depth`` replaces the row's depth)."""
    return QoSProfile(depth=qos.depth if depth is None else depth,
                      history=HistoryPolicy[qos.history.upper()],
                      reliability=ReliabilityPolicy[qos.reliability.upper()],
                      durability=DurabilityPolicy[qos.durability.upper()])


def stream_qos(depth: int = STREAM_QOS.depth) -> QoSProfile:
    """joint_states, valve_command, controller_state, plant_diagnostics, clock."""
    return profile(STREAM_QOS, depth)


def loop_input_qos(reliability: str, depth: int, lockstep: bool = False) -> QoSProfile:
    """The 2 kHz input of a loop node (parameter ``input_reliability``): 'best_effort' (the
    contract's LOOP_INPUT_QOS) or 'reliable'; in lockstep always reliable, since there every
    sample is awaited."""
    best_effort = reliability == LOOP_INPUT_QOS.reliability and not lockstep
    return profile(LOOP_INPUT_QOS if best_effort else STREAM_QOS, depth)


def reference_qos(depth: int = REFERENCE_QOS.depth) -> QoSProfile:
    """reference: transient local, so a late (or restarted) controller gets the windows."""
    return profile(REFERENCE_QOS, depth)


def diagnostics_qos() -> QoSProfile:
    """/diagnostics (1 Hz)."""
    return profile(DIAGNOSTICS_QOS)
