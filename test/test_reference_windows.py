"""The controller's reference windows (exo_control.reference_windows), without ROS."""
import pytest

from exo_control.reference_windows import ReferenceWindows
from exo_rig.codec import CdrError, encode_joint_trajectory

DT = 500_000
EPOCH = 50 * 10**9


def window(k0, n, names=("hip", "knee"), epoch=EPOCH, offset=0.0):
    times = [(k0 + i) * DT for i in range(n)]
    pos = [(offset + 0.001 * (k0 + i), -0.002 * (k0 + i)) for i in range(n)]
    if list(names) == ["knee", "hip"]:
        pos = [(b, a) for a, b in pos]
    return encode_joint_trajectory(epoch, list(names), times, pos)


def test_lookup_by_stamp_within_half_a_period():
    w = ReferenceWindows(("hip", "knee"), DT // 2)
    w.add(window(0, 1000))
    assert w.lookup(EPOCH + 10 * DT) == (EPOCH, (0.010, -0.020))
    assert w.lookup(EPOCH + 10 * DT + DT // 2) == (EPOCH, (0.010, -0.020))
    assert w.lookup(EPOCH + 1000 * DT) is None          # not covered: a stale reference
    assert w.covered_until_ns() == EPOCH + 999 * DT and w.epoch_ns() == EPOCH


def test_joint_order_by_name_and_the_newest_window_wins():
    w = ReferenceWindows(("hip", "knee"), DT // 2)
    w.add(window(0, 100))
    w.add(window(50, 100, names=("knee", "hip"), offset=1.0))
    assert w.lookup(EPOCH + 60 * DT) == (EPOCH, (1.060, -0.120))
    assert w.lookup(EPOCH + 10 * DT) == (EPOCH, (0.010, -0.020))


def test_old_windows_are_forgotten():
    w = ReferenceWindows(("hip", "knee"), DT // 2, keep=2)
    for m in range(4):
        w.add(window(100 * m, 100))
    assert w.received == 4 and len(w.windows) == 2
    assert w.lookup(EPOCH + 50 * DT) is None
    w.prune(EPOCH + 350 * DT)
    assert len(w.windows) == 1


@pytest.mark.parametrize("data,match", [
    (window(0, 10, names=("hip", "ankle")), "lack"),
    (window(0, 10, names=("hip", "knee", "hip")), "positions|duplicate"),
    (encode_joint_trajectory(EPOCH, ["hip", "knee"], [], []), "without points"),
    (encode_joint_trajectory(EPOCH, ["hip", "knee"], [DT, DT], [(0, 0), (0, 0)]), "increase"),
])
def test_unusable_windows_are_refused_with_the_reason(data, match):
    w = ReferenceWindows(("hip", "knee"), DT // 2)
    with pytest.raises(ValueError, match=match):
        w.add(data)
    assert w.received == 0


def test_bytes_that_do_not_parse():
    with pytest.raises(CdrError):
        ReferenceWindows(("hip", "knee"), DT // 2).add(b"\x00\x01\x00\x00\x01")
