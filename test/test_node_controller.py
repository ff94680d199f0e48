"""The controller node in-process, driven and observed through real topics: every answer
equals the shared ControlLoop fed the same samples; WAITING before the control start; a
sample beyond the reference held (lockstep) or answered safe (realtime); stale and gappy
feedback; bad feedback; repeats; run-time parameters with refusals; the lifecycle."""
import math
import time

import pytest
from conformance.harness import DT_NS, JOINTS, Probe, executor, joint_state, probe_node, spin_for  # noqa: F401 (fixtures)
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from ros_fixtures import spin_until, wait_for_subscribers
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_control.control_loop import Mode, control_loop_from_config
from exo_control.controller_node import ControllerNode
from exo_msgs.msg import ControllerState as CS
from exo_rig.codec import encode_joint_trajectory
from exo_rig.config import load_config
from exo_rig.contract import NS_PER_S, stamp_ns
from exo_rig.nodes import default_config_file
from exo_rig.qos import reference_qos, stream_qos
from exo_tools.trajectories import make_reference

CFG = load_config(default_config_file())
TRAJ = make_reference(CFG)
EPOCH = 1000 * NS_PER_S   # the experiment's t = 0 in ROS time
K_START = 10_000          # control_start_s = 5 s


def ref_q(k):
    return TRAJ.sample(k * CFG.integrator.step_s)[0]


def window(k0, n, epoch=EPOCH, names=JOINTS):
    times = [k * DT_NS for k in range(k0, k0 + n)]
    qs = [ref_q(k) for k in range(k0, k0 + n)]
    if names != JOINTS:
        qs = [tuple(q[JOINTS.index(j)] for j in names) for q in qs]
    return encode_joint_trajectory(epoch, names, times, qs)


def measured(k):
    """Some leg positions near the reference."""
    q = ref_q(k)
    return (q[0] - 0.05 + 1e-4 * math.sin(0.1 * k), q[1] + 0.03 * math.cos(0.07 * k))


class Rig:
    """The test's side of the topic contract for one controller."""

    def __init__(self, node, executor):
        self.executor = executor
        self.probe = Probe(node, topics=("valve_command", "controller_state", "/diagnostics"))
        self.js = node.create_publisher(JointState, "joint_states", stream_qos())
        self.ref = node.create_publisher(JointTrajectory, "reference", reference_qos())
        self.node = node

    def connect(self):
        wait_for_subscribers(self.executor, self.js)
        wait_for_subscribers(self.executor, self.ref)

    def send(self, stamp, q, names=JOINTS, answer=True):
        """Publish a sample; with ``answer`` wait for its command and return (cmd, state)."""
        n, m = len(self.probe.valve_commands), len(self.probe.controller_states)
        self.js.publish(joint_state(stamp, q, names))
        if not answer:
            return None
        spin_until(self.executor, lambda: len(self.probe.valve_commands) > n
                   and len(self.probe.controller_states) > m, 10, f"answer to {stamp}")
        return self.probe.valve_commands[n][1], self.probe.controller_states[m][1]

    def publish_window(self, controller, data):
        """Publish a reference window and wait until the controller holds it."""
        n = controller.references.received
        self.ref.publish(data)
        spin_until(self.executor, lambda: controller.references.received > n, 10, "window")


@pytest.fixture
def start_controller(ros_context, executor):
    def start(**params):
        params.setdefault("mode", "lockstep")   # no wall-clock staleness unless asked for
        node = ControllerNode(context=ros_context,
                              parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
        executor.add_node(node)
        return node
    return start


@pytest.fixture
def rig(probe_node, executor):
    return Rig(probe_node, executor)


def offline_loop():
    return control_loop_from_config(CFG.controller, CFG.experiment.control_start_s)


def test_answers_each_sample_with_the_shared_control_loop_output(start_controller, rig):
    node = start_controller()
    rig.connect()
    rig.publish_window(node, window(K_START - 100, 400))
    loop = offline_loop()
    for k in range(K_START - 20, K_START + 150):
        q = measured(k)
        cmd, st = rig.send(EPOCH + k * DT_NS, q)
        dp = loop.compute(k * CFG.integrator.step_s, q, ref_q(k))
        assert stamp_ns(cmd.header.stamp) == EPOCH + k * DT_NS
        assert list(cmd.name) == JOINTS
        assert tuple(cmd.delta_p) == tuple(dp), f"tick {k}"
        assert tuple(cmd.pressure_a) == tuple(4.0 + x for x in dp)
        assert tuple(cmd.pressure_b) == tuple(4.0 - x for x in dp)
        assert st.mode == (CS.MODE_WAITING if k < K_START else CS.MODE_TRACKING)
        assert stamp_ns(st.header.stamp) == stamp_ns(cmd.header.stamp)
        assert tuple(st.reference) == ref_q(k) and tuple(st.position) == q
        assert tuple(st.delta_p) == tuple(dp) and st.controller_type == "psmc"
        if k < K_START:
            assert dp == [0.0, 0.0]
    assert any(abs(x) > 0.1 for x in cmd.delta_p)


def test_window_joint_order_is_by_name(start_controller, rig):
    node = start_controller()
    rig.connect()
    rig.publish_window(node, window(K_START, 50, names=["knee", "hip"]))
    loop = offline_loop()
    for k in range(K_START, K_START + 30):
        names = JOINTS if k % 2 else ["knee", "hip"]
        q = measured(k)
        cmd, st = rig.send(EPOCH + k * DT_NS, q if k % 2 else (q[1], q[0]), names=names)
        assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, q, ref_q(k)))


def test_lockstep_holds_a_sample_until_its_window_arrives(start_controller, rig):
    start_controller(mode="lockstep")
    rig.connect()
    k = K_START + 5
    rig.send(EPOCH + k * DT_NS, measured(k), answer=False)
    spin_for(rig.executor, 0.5)
    assert not rig.probe.valve_commands, "answered without a reference"
    rig.ref.publish(window(K_START, 100))
    spin_until(rig.executor, lambda: rig.probe.valve_commands and rig.probe.controller_states,
               10, "held sample answered")
    loop = offline_loop()
    cmd = rig.probe.valve_commands[0][1]
    assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, measured(k), ref_q(k)))
    assert rig.probe.controller_states[-1][1].mode == CS.MODE_TRACKING


def now_grid(node):
    """An epoch on this clock such that stamps epoch + k*dt are 'now' for small k."""
    return node.get_clock().now().nanoseconds - K_START * DT_NS


def test_realtime_sample_beyond_the_reference_is_answered_safe_then_resumes(start_controller,
                                                                             rig):
    node = start_controller(mode="realtime", feedback_timeout_s=1.0)
    rig.connect()
    epoch = now_grid(rig.node)
    rig.publish_window(node, window(K_START, 20, epoch=epoch))
    loop = offline_loop()
    for k in range(K_START, K_START + 40):   # the window ends at K_START + 19
        q = measured(k)
        cmd, st = rig.send(epoch + k * DT_NS, q)
        if k < K_START + 20:
            expected = loop.compute(k * 0.0005, q, ref_q(k))
            assert st.mode == CS.MODE_TRACKING
        else:
            expected = loop.hold_safe(Mode.SAFE_STALE_REFERENCE)
            assert st.mode == CS.MODE_SAFE_STALE_REFERENCE
        assert tuple(cmd.delta_p) == tuple(expected)
    rig.publish_window(node, window(K_START + 40, 100, epoch=epoch))
    for k in range(K_START + 40, K_START + 60):
        q = measured(k)
        cmd, st = rig.send(epoch + k * DT_NS, q)
        # reset on the first tracking tick: the proxy starts on the leg
        assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, q, ref_q(k)))
    assert st.mode == CS.MODE_TRACKING


def test_realtime_stale_feedback_is_answered_safe_and_resets(start_controller, rig):
    node = start_controller(mode="realtime", feedback_timeout_s=0.05)
    rig.connect()
    epoch = now_grid(rig.node) - 2 * NS_PER_S  # samples 2 s old
    rig.publish_window(node, window(K_START, 4000, epoch=epoch))
    cmd, st = rig.send(epoch + K_START * DT_NS, measured(K_START))
    assert st.mode == CS.MODE_SAFE_STALE_FEEDBACK and tuple(cmd.delta_p) == (0.0, 0.0)
    k = K_START + 4001 - 1
    fresh = rig.node.get_clock().now().nanoseconds
    epoch2 = fresh - k * DT_NS
    rig.publish_window(node, window(k - 10, 100, epoch=epoch2))
    loop = offline_loop()
    loop.hold_safe(Mode.SAFE_STALE_FEEDBACK)
    for _ in range(50):
        q = measured(k)
        cmd, st = rig.send(epoch2 + k * DT_NS, q)
        if st.mode == CS.MODE_TRACKING:
            break
    assert st.mode == CS.MODE_TRACKING
    assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, q, ref_q(k))), \
        "first tick after stale feedback starts from the leg (reset)"


def test_a_gap_in_the_feedback_resets_on_the_next_sample(start_controller, rig):
    node = start_controller(feedback_timeout_s=0.02)
    rig.connect()
    rig.publish_window(node, window(K_START, 1000))
    loop = offline_loop()
    ks = list(range(K_START, K_START + 60)) + list(range(K_START + 200, K_START + 230))
    for k in ks:
        q = measured(k)
        cmd, st = rig.send(EPOCH + k * DT_NS, q)
        if k == K_START + 200:
            loop.hold_safe(Mode.SAFE_STALE_FEEDBACK)   # 70 ms gap > 20 ms
        assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, q, ref_q(k)))
    assert st.mode == CS.MODE_TRACKING


def test_bad_feedback_gives_zero_output_for_the_tick(start_controller, rig):
    node = start_controller()
    rig.connect()
    rig.publish_window(node, window(K_START, 100))
    for k in range(K_START, K_START + 20):
        rig.send(EPOCH + k * DT_NS, measured(k))
    k = K_START + 20
    cmd, st = rig.send(EPOCH + k * DT_NS, (math.nan, measured(k)[1]))
    assert st.mode == CS.MODE_SAFE_BAD_INPUT and cmd.delta_p[0] == 0.0
    assert math.isfinite(cmd.delta_p[1])
    cmd, st = rig.send(EPOCH + (k + 1) * DT_NS, (0.1,), names=["hip"])   # knee missing
    assert st.mode == CS.MODE_SAFE_BAD_INPUT and tuple(cmd.delta_p) == (0.0, 0.0)
    cmd, st = rig.send(EPOCH + (k + 2) * DT_NS, (0.1, 0.2, 0.3), names=["hip", "knee", "ankle"])
    assert st.mode == CS.MODE_TRACKING, "extra joints are ignored, hip and knee are there"
    cmd, st = rig.send(EPOCH + (k + 3) * DT_NS, (math.inf, math.inf))
    assert st.mode == CS.MODE_SAFE_BAD_INPUT and tuple(cmd.delta_p) == (0.0, 0.0)


def test_a_repeated_sample_gets_the_same_command_and_the_loop_steps_once(start_controller, rig):
    node = start_controller()
    rig.connect()
    rig.publish_window(node, window(K_START, 100))
    loop = offline_loop()
    for k in range(K_START, K_START + 10):
        q = measured(k)
        dp = tuple(loop.compute(k * 0.0005, q, ref_q(k)))
        first, _ = rig.send(EPOCH + k * DT_NS, q)
        first = tuple(first.delta_p)
        n = len(rig.probe.valve_commands)
        rig.send(EPOCH + k * DT_NS, q, answer=False)
        spin_until(rig.executor, lambda n=n: len(rig.probe.valve_commands) > n, 10, "repeat answered")
        again = rig.probe.valve_commands[n][1]
        assert first == dp and tuple(again.delta_p) == dp
        assert stamp_ns(again.header.stamp) == EPOCH + k * DT_NS


def set_params(node, executor, **values):
    client = AsyncParameterClient(node, "controller")
    spin_until(executor, client.services_are_ready, 10, "parameter services")
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    spin_until(executor, future.done, 10, "set_parameters answer")
    return future.result().results


@pytest.mark.parametrize("name,value,reason", [
    ("hip.K_bar_per_rad", -1.0, "K"),
    ("knee.B_bar_s_per_rad", -0.5, "B"),
    ("hip.H_s", math.nan, "hip.H_s"),          # rclpy's range check answers first
    ("hip.L_bar_per_rad_s", math.inf, "hip.L_bar_per_rad_s"),
    ("knee.F_bar", 5.0, "P0"),
    ("hip.P0b_bar", 2.0, "P0"),
    ("controller_type", "bang_bang", "controller_type"),
    ("control_start_s", -3.0, "control_start_s"),
])
def test_invalid_parameter_values_are_refused_with_a_reason(start_controller, rig, name, value,
                                                           reason):
    node = start_controller()
    before = node.get_parameter(name).value
    (result,) = set_params(rig.node, rig.executor, **{name: value})
    assert not result.successful
    assert reason in result.reason, result.reason
    assert node.get_parameter(name).value == before or (
        isinstance(before, float) and math.isnan(before))


def test_gains_type_and_p0_change_at_run_time(start_controller, rig):
    node = start_controller()
    rig.connect()
    rig.publish_window(node, window(K_START, 400))
    loop = offline_loop()
    k = K_START
    for _ in range(20):
        q = measured(k)
        cmd, _ = rig.send(EPOCH + k * DT_NS, q)
        assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, q, ref_q(k)))
        k += 1
    results = set_params(rig.node, rig.executor, **{"hip.K_bar_per_rad": 80.0, "knee.H_s": 0.1})
    assert all(r.successful for r in results)
    loop.set_gains("hip", K_bar_per_rad=80.0)
    loop.set_gains("knee", H_s=0.1)
    for _ in range(20):
        q = measured(k)
        cmd, _ = rig.send(EPOCH + k * DT_NS, q)
        assert tuple(cmd.delta_p) == tuple(loop.compute(k * 0.0005, q, ref_q(k)))
        k += 1
    (result,) = set_params(rig.node, rig.executor, controller_type="pid")
    assert result.successful
    loop.set_kind("pid")
    (result,) = set_params(rig.node, rig.executor, **{"hip.P0a_bar": 5.0})
    assert result.successful
    for _ in range(20):
        q = measured(k)
        cmd, st = rig.send(EPOCH + k * DT_NS, q)
        dp = loop.compute(k * 0.0005, q, ref_q(k))
        assert tuple(cmd.delta_p) == tuple(dp) and st.controller_type == "pid"
        assert cmd.pressure_a[0] == 5.0 + dp[0]
        k += 1
    assert node.get_parameter("hip.K_bar_per_rad").value == 80.0


def lifecycle(node, executor, transition=None):
    if transition is None:
        client = node.create_client(GetState, "/controller/get_state")
        request = GetState.Request()
    else:
        client = node.create_client(ChangeState, "/controller/change_state")
        request = ChangeState.Request(transition=Transition(id=transition))
    # generous: a new client is matched by discovery, slow on a loaded machine
    spin_until(executor, client.service_is_ready, 30, "lifecycle service")
    future = client.call_async(request)
    spin_until(executor, future.done, 30, "lifecycle answer")
    node.destroy_client(client)
    return future.result()


def test_lifecycle_without_autostart(start_controller, rig):
    node = start_controller(autostart=False)
    assert lifecycle(rig.node, rig.executor).current_state.label == "unconfigured"
    assert lifecycle(rig.node, rig.executor, Transition.TRANSITION_CONFIGURE).success
    rig.connect()
    rig.publish_window(node, window(K_START, 100))
    rig.send(EPOCH + K_START * DT_NS, measured(K_START), answer=False)
    spin_for(rig.executor, 0.3)
    assert not rig.probe.valve_commands, "inactive: no command"
    assert lifecycle(rig.node, rig.executor, Transition.TRANSITION_ACTIVATE).success
    assert lifecycle(rig.node, rig.executor).current_state.label == "active"
    cmd, st = rig.send(EPOCH + (K_START + 1) * DT_NS, measured(K_START + 1))
    assert st.mode == CS.MODE_TRACKING
    assert lifecycle(rig.node, rig.executor, Transition.TRANSITION_DEACTIVATE).success
    n = len(rig.probe.valve_commands)
    rig.send(EPOCH + (K_START + 2) * DT_NS, measured(K_START + 2), answer=False)
    spin_for(rig.executor, 0.3)
    assert len(rig.probe.valve_commands) == n


def test_diagnostics_and_descriptors(start_controller, rig):
    node = start_controller(diagnostics_period_s=0.1)
    desc = node.describe_parameter("hip.K_bar_per_rad")
    assert "bar/rad" in desc.description and desc.floating_point_range
    assert "[s]" in node.describe_parameter("feedback_timeout_s").description
    assert node.describe_parameter("mode").read_only
    values = rig.probe.wait_for_diagnostics(rig.executor, "controller", lambda v: True, 5)
    for key in ("lifecycle_state", "mode", "commands", "stale_feedback", "stale_reference",
                "compute_p99_us", "reference_windows"):
        assert key in values
    assert values["lifecycle_state"] == "active"


def test_invalid_config_gains_refuse_to_start(ros_context):
    with pytest.raises(ValueError, match="P0"):
        ControllerNode(context=ros_context, parameter_overrides=[
            Parameter("knee.P0a_bar", value=3.0)])


def test_integers_are_accepted_for_float_parameters_at_start_up_and_at_run_time(
        start_controller, rig):
    # `-p hip.K_bar_per_rad:=80` gives an integer override, as these do
    node = start_controller(**{"hip.K_bar_per_rad": 80, "control_start_s": 3})
    value = node.get_parameter("hip.K_bar_per_rad").value
    assert value == 80.0 and isinstance(value, float)
    assert node.gains["hip"]["K_bar_per_rad"] == 80.0 and node.control_start_s == 3.0
    # `ros2 param set /controller hip.K_bar_per_rad 90` sends an INTEGER parameter
    (result,) = set_params(rig.node, rig.executor, **{"hip.K_bar_per_rad": 90})
    assert result.successful, result.reason
    value = node.get_parameter("hip.K_bar_per_rad").value
    assert value == 90.0 and isinstance(value, float)
    assert node.gains["hip"]["K_bar_per_rad"] == 90.0
    assert node.describe_parameter("hip.K_bar_per_rad").type == Parameter.Type.DOUBLE.value
    (result,) = set_params(rig.node, rig.executor, **{"hip.K_bar_per_rad": "ninety"})
    assert not result.successful
    (result,) = set_params(rig.node, rig.executor, **{"hip.K_bar_per_rad": -5})
    assert not result.successful and "K" in result.reason


def test_a_wrongly_typed_start_up_value_names_the_parameter(ros_context):
    with pytest.raises(ValueError, match="hip.K_bar_per_rad"):
        ControllerNode(context=ros_context, parameter_overrides=[
            Parameter("hip.K_bar_per_rad", value="eighty")])


def test_reference_coverage_reads_in_experiment_time_and_time_ahead(start_controller, rig):
    node = start_controller(diagnostics_period_s=0.1)
    rig.connect()
    epoch = rig.node.get_clock().now().nanoseconds
    rig.publish_window(node, window(K_START, 400, epoch=epoch))
    values = rig.probe.wait_for_diagnostics(
        rig.executor, "controller", lambda v: v.get("reference_covered_until_s"), 5)
    # the last point held: sample K_START + 399 = 5.1995 s of experiment time, about
    # 5.2 s after now (not an absolute time such as 1.79746e+09)
    assert float(values["reference_covered_until_s"]) == pytest.approx(5.1995)
    assert 3.0 < float(values["reference_ahead_s"]) <= 5.2


def test_realtime_start_holds_the_first_sample_until_the_first_window(start_controller, rig):
    """Start-up: the reference takes its epoch from the first sample, so its first window
    comes just after it. The controller holds that sample until the window arrives and
    answers it as a normal tick (no safe output, no stale-reference warning)."""
    node = start_controller(mode="realtime", feedback_timeout_s=1.0, state_decimation=1)
    rig.connect()
    epoch = now_grid(rig.node)
    k = K_START - 4   # WAITING: before the control start
    rig.send(epoch + k * DT_NS, measured(k), answer=False)
    spin_for(rig.executor, 0.2)
    assert not rig.probe.valve_commands, "answered before any reference window arrived"
    rig.ref.publish(window(k, 20, epoch=epoch))
    spin_until(rig.executor, lambda: rig.probe.valve_commands and rig.probe.controller_states,
               10, "the held sample's answer")
    cmd, st = rig.probe.valve_commands[0][1], rig.probe.controller_states[0][1]
    assert stamp_ns(cmd.header.stamp) == epoch + k * DT_NS
    assert st.mode == CS.MODE_WAITING and tuple(cmd.delta_p) == (0.0, 0.0)
    assert node.counts["stale_reference"] == 0 and node.counts["held_for_reference"] == 1


def test_realtime_start_without_a_reference_answers_safe_after_the_feedback_timeout(
        start_controller, rig):
    node = start_controller(mode="realtime", feedback_timeout_s=0.05)
    rig.connect()
    epoch = now_grid(rig.node)
    cmd, st = rig.send(epoch + K_START * DT_NS, measured(K_START))
    assert st.mode == CS.MODE_SAFE_STALE_REFERENCE and tuple(cmd.delta_p) == (0.0, 0.0)
    assert node.counts["stale_reference"] == 1


def test_realtime_controller_state_decimation(start_controller, rig):
    node = start_controller(mode="realtime", feedback_timeout_s=1.0, state_decimation=4,
                            qos_depth=100)   # keep every sample of the burst below
    rig.connect()
    epoch = now_grid(rig.node)
    rig.publish_window(node, window(K_START, 40, epoch=epoch))
    for k in range(K_START, K_START + 12):
        rig.send(epoch + k * DT_NS, measured(k), answer=False)
    spin_until(rig.executor, lambda: len(rig.probe.valve_commands) >= 12, 10, "12 commands")
    spin_for(rig.executor, 0.2)
    assert len(rig.probe.valve_commands) == 12   # every sample answered
    assert [stamp_ns(m.header.stamp) for _, m in rig.probe.controller_states] == [
        epoch + k * DT_NS for k in range(K_START + 3, K_START + 12, 4)]


@pytest.mark.parametrize("reliability", ["best_effort", "reliable"])
def test_a_late_realtime_controller_answers_the_newest_sample_not_a_queue(
        start_controller, rig, reliability):
    """Twelve samples arrive while the controller cannot run (the executor is not spun):
    with the default input QoS (best effort, the newest sample only) it answers the newest
    one alone; a reader that keeps and repeats (reliable, 100 deep) answers the stale queue."""
    node = start_controller(mode="realtime", feedback_timeout_s=1.0,
                            **({} if reliability == "best_effort"
                               else {"input_reliability": reliability, "qos_depth": 100}))
    rig.connect()
    (info,) = rig.node.get_subscriptions_info_by_topic("/joint_states")
    assert info.qos_profile.reliability.name.lower() == reliability
    epoch = now_grid(rig.node)
    rig.publish_window(node, window(K_START, 40, epoch=epoch))
    stamps = [epoch + k * DT_NS for k in range(K_START, K_START + 12)]
    for k, stamp in zip(range(K_START, K_START + 12), stamps):
        rig.send(stamp, measured(k), answer=False)
    time.sleep(0.3)   # all of them delivered to the controller's reader meanwhile
    spin_until(rig.executor, lambda: stamps[-1] in
               [stamp_ns(m.header.stamp) for _, m in rig.probe.valve_commands], 10, "newest")
    spin_for(rig.executor, 0.2)
    answered = [stamp_ns(m.header.stamp) for _, m in rig.probe.valve_commands]
    assert answered == (stamps[-1:] if reliability == "best_effort" else stamps)
