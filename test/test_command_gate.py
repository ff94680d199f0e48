"""The command gate (exo_rig.command_gate), without ROS: the acceptance rules, the held
command and the timeout rule that the plant, the bridge template and `exo replay` share."""
import math

import pytest

from exo_rig.codec import flat_layout
from exo_rig.command_gate import REJECT_REASONS, CommandGate, default_delta_p_limits
from exo_rig.config import default_config_path, load_config

DT = 500_000
T0 = 1_000 * 10**9
JOINTS = ("hip", "knee")


def gate(limits=(4.0, 3.0), timeout_s=0.02):
    return CommandGate(JOINTS, limits, timeout_s)


@pytest.mark.parametrize("reason,names,dp,pa,pb,stamp", [
    ("non_finite", JOINTS, (math.nan, 0.0), (), (), T0),
    ("non_finite", JOINTS, (0.0, 0.0), (4.0, math.inf), (), T0),
    ("bad_names", ("hip", "ankle"), (1.0, 1.0), (), (), T0),
    ("bad_names", ("hip",), (1.0,), (), (), T0),
    ("bad_names", ("hip", "hip"), (1.0, 1.0), (), (), T0),
    ("bad_names", ("hip", "knee", "ankle"), (1.0, 1.0, 1.0), (), (), T0),
    ("bad_length", JOINTS, (1.0,), (), (), T0),
    ("bad_length", JOINTS, (1.0, 1.0, 1.0), (), (), T0),
    ("bad_length", JOINTS, (1.0, 1.0), (5.0,), (), T0),
    ("future_stamp", JOINTS, (1.0, 1.0), (), (), T0 + DT),
    ("stale_stamp", JOINTS, (1.0, 1.0), (), (), 0),                     # a stamp left unset
    ("stale_stamp", JOINTS, (1.0, 1.0), (), (), T0 - 41 * DT),           # past the timeout
])
def test_each_malformed_command_is_rejected_with_its_reason(reason, names, dp, pa, pb, stamp):
    g = gate()
    v = g.offer(stamp, names, dp, pa, pb, newest_sample_ns=T0)
    assert not v.accepted and v.reason == reason and v.detail
    assert g.held is None and g.rejected[reason] == 1 and g.counts["rejected"] == 1
    assert set(g.rejected) == set(REJECT_REASONS)


def test_undecodable_bytes_are_a_rejection():
    g = gate()
    assert g.offer_cdr(b"\x00\x01\x00\x00garbage", T0).reason == "undecodable"
    good = flat_layout("exo_msgs/msg/ValveCommand", ["knee", "hip"]).encode(T0, (0.5, -0.25), (4.5, 3.75), (3.5, 4.25))
    assert g.offer_cdr(good, T0).accepted and g.held == (T0, (-0.25, 0.5))


def test_values_by_name_clipped_and_the_newest_by_stamp_held():
    g = gate(limits=(2.0, 3.5))
    v = g.offer(T0, ("knee", "hip"), (-10.0, 10.0), newest_sample_ns=T0)
    assert v.accepted and v.clipped and g.held == (T0, (2.0, -3.5))
    assert g.counts["clipped"] == 1
    # the stamp held again: a repeat, ignored (not a rejection)
    v = g.offer(T0, JOINTS, (1.0, 1.0), newest_sample_ns=T0)
    assert v.repeat and not v.accepted and g.held == (T0, (2.0, -3.5))
    assert g.counts["repeated"] == 1 and g.counts["rejected"] == 0
    # older than the held one: stale, a rejection of its own
    v = g.offer(T0 - DT, JOINTS, (1.0, 1.0), newest_sample_ns=T0 + DT)
    assert v.reason == "stale_stamp" and g.held[0] == T0
    # newer, answering a sample already stepped past: accepted, counted late
    v = g.offer(T0 + DT, JOINTS, (1.0, 1.0), newest_sample_ns=T0 + 2 * DT)
    assert v.accepted and v.late and g.counts["late"] == 1 and g.held == (T0 + DT, (1.0, 1.0))


def test_timeout_rule_safe_state_and_its_entries():
    g = gate(timeout_s=0.02)
    assert g.select(T0) == (0.0, 0.0) and g.safe_state     # no command yet
    assert g.counts["safe_state_entries"] == 0              # safe from the start: no entry
    g.offer(T0, JOINTS, (1.0, -1.0), newest_sample_ns=T0)
    assert g.select(T0) == (1.0, -1.0) and not g.safe_state
    assert g.expiry_ns(T0) == T0 + 40 * DT
    assert g.select(T0 + 40 * DT) == (1.0, -1.0)            # exactly the timeout: still held
    assert g.select(T0 + 41 * DT) == (0.0, 0.0) and g.safe_state
    assert g.select(T0 + 42 * DT) == (0.0, 0.0)
    assert g.counts["safe_state_entries"] == 1
    # a command within the timeout of the newest sample brings it back
    g.offer(T0 + 42 * DT, JOINTS, (0.5, 0.5), newest_sample_ns=T0 + 42 * DT)
    assert g.select(T0 + 42 * DT) == (0.5, 0.5) and not g.safe_state


def test_lockstep_start_at_time_zero_is_accepted():
    g = gate()
    assert g.offer(0, JOINTS, (1.0, 1.0), newest_sample_ns=0).accepted


def test_default_limits_are_the_nominal_pressures():
    cfg = load_config(default_config_path("default.yaml"))
    p0 = cfg.model.nominal_pressure_bar
    assert default_delta_p_limits(p0, JOINTS) == [min(p0.hip.a, p0.hip.b),
                                                  min(p0.knee.a, p0.knee.b)]


@pytest.mark.parametrize("limits,timeout", [((1.0,), 0.02), ((1.0, -1.0), 0.02),
                                            ((1.0, math.nan), 0.02), ((1.0, 1.0), 0.0)])
def test_bad_gate_settings_are_refused(limits, timeout):
    with pytest.raises(ValueError):
        CommandGate(JOINTS, limits, timeout)
