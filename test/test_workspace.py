"""The workspace layout: interfaces build, ROS executables where `ros2 run` looks,
and a two-process round trip of exo_msgs/ValveCommand."""
import os
import re
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from ros_fixtures import spin_until, start_python, stop_process, wait_for_publishers

PREFIX = Path(sys.prefix)
ROOT = Path(__file__).resolve().parents[1]
EXECUTABLES = {
    "exo_rig": ["bridge_template"],
    "exo_sim": ["plant"],
    "exo_control": ["controller"],
    "exo_tools": ["reference", "recorder"],
}


@pytest.mark.parametrize("package,name", [(p, n) for p, names in EXECUTABLES.items() for n in names])
def test_executable_is_where_ros2_run_looks(package, name):
    # ros2 run needs the marker, exactly one executable file lib/PKG/EXE with a shebang.
    assert (PREFIX / "share/ament_index/resource_index/packages" / package).is_file()
    assert (PREFIX / "share" / package / "package.xml").is_file()
    exe = PREFIX / "lib" / package / name
    assert exe.is_file(), f"{exe} missing: run make setup"
    assert exe.stat().st_mode & stat.S_IXUSR
    assert exe.read_bytes().startswith(b"#!")


def test_wrapper_starts_the_node_entry_point():
    # The wrapper must start an existing console script of the venv, whatever python is on PATH.
    for package, names in EXECUTABLES.items():
        for name in names:
            text = (PREFIX / "lib" / package / name).read_text()
            target = text.strip().splitlines()[-1].split('"')[1]
            assert Path(target).is_file() and os.access(target, os.X_OK)


def test_interfaces_are_installed_for_ros2_interface_show():
    share = PREFIX / "share" / "exo_msgs"
    for msg in ("ValveCommand", "ControllerState", "PlantDiagnostics"):
        text = (share / "msg" / f"{msg}.msg").read_text()
        assert "bar" in text or "rad" in text  # units are documented in the definition
        assert (share / "msg" / f"{msg}.json").is_file()  # type hash for bags
    index = PREFIX / "share/ament_index/resource_index/rosidl_interfaces/exo_msgs"
    assert "msg/ValveCommand.msg" in index.read_text()


def test_config_is_installed_with_exo_rig():
    assert (PREFIX / "share/exo_rig/config").resolve() == (ROOT / "config").resolve()


PUBLISHER = textwrap.dedent(
    """
    import sys, time, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
    from exo_msgs.msg import ValveCommand
    rclpy.init()
    node = rclpy.create_node("valve_command_sender")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pub = node.create_publisher(ValveCommand, "valve_command_test", qos)
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1:
        if time.monotonic() > deadline:
            sys.exit("no subscriber")
        rclpy.spin_once(node, timeout_sec=0.01)
    for i in range({count}):
        msg = ValveCommand()
        msg.header.stamp.sec = i
        msg.header.stamp.nanosec = 500000 * i
        msg.name = ["hip", "knee"]
        msg.delta_p = [0.25 * i, -0.5 * i]
        msg.pressure_a = [4.0 + 0.25 * i, 4.0 - 0.5 * i]
        msg.pressure_b = [4.0 - 0.25 * i, 4.0 + 0.5 * i]
        pub.publish(msg)
        time.sleep(0.001)
    # keep the writer alive until the reader has acknowledged everything
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()
    """
)


def test_valve_command_crosses_processes_intact(executor):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    from exo_msgs.msg import ValveCommand

    count = 300
    import rclpy

    node = rclpy.create_node("valve_command_receiver", context=executor.context)
    executor.add_node(node)
    received = []
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    sub = node.create_subscription(ValveCommand, "valve_command_test", received.append, qos)
    proc = start_python(PUBLISHER.format(count=count))
    try:
        wait_for_publishers(executor, sub, timeout_s=20)
        spin_until(executor, lambda: len(received) >= count, 30, f"{count} ValveCommand messages")
        # the sender exits by itself once everything is acknowledged
        assert proc.wait(timeout=30) == 0
    finally:
        stop_process(proc)
    assert len(received) == count
    for i, msg in enumerate(received):
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (i, 500000 * i)
        assert list(msg.name) == ["hip", "knee"]
        assert list(msg.delta_p) == [0.25 * i, -0.5 * i]
        assert list(msg.pressure_a) == [4.0 + 0.25 * i, 4.0 - 0.5 * i]
        assert list(msg.pressure_b) == [4.0 - 0.25 * i, 4.0 + 0.5 * i]


# ROS packages a module may import that are not interface packages of ours or rclpy itself
_ROS_IMPORT = re.compile(r"^\s*(?:from|import)\s+([a-z_]+_(?:msgs|srvs|interfaces))\b", re.M)


@pytest.mark.parametrize("package", ["exo_rig", "exo_sim", "exo_control", "exo_tools"])
def test_package_xml_declares_every_ros_interface_package_imported(package):
    """A colcon/rosdep install resolves only what package.xml names: every *_msgs, *_srvs
    or *_interfaces package that the package's modules import must be an exec_depend."""
    root = ROOT / "src" / package
    declared = set(re.findall(r"<exec_depend>([^<]+)</exec_depend>",
                              (root / "package.xml").read_text()))
    imported = {m for f in (root / package).glob("*.py")
                for m in _ROS_IMPORT.findall(f.read_text(encoding="utf-8"))}
    assert imported, "no ROS interface import found: the pattern is wrong"
    assert imported - declared == set(), f"{package}/package.xml lacks {imported - declared}"


def test_controller_imports_no_simulator_and_no_offline_tools():
    """The controller installs with exo_rig and exo_msgs alone: its import closure holds
    no exo_sim or exo_tools module (a fresh interpreter, as `ros2 run` starts it)."""
    code = ("import exo_control.controller_node, sys; "
            "print(sorted(m for m in sys.modules if m.startswith(('exo_sim', 'exo_tools'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]", out


def test_bridge_template_imports_only_the_contract():
    code = ("import exo_rig.bridge_template, sys; "
            "print(sorted(m for m in sys.modules if m.startswith(('exo_sim', 'exo_tools', "
            "'exo_control'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]", out


@pytest.mark.parametrize("package,forbidden", [("exo_control", ("exo_sim", "exo_tools")),
                                               ("exo_rig", ("exo_sim", "exo_tools",
                                                            "exo_control"))])
def test_package_xml_names_no_simulator_or_tools_dependency(package, forbidden):
    text = (ROOT / "src" / package / "package.xml").read_text()
    deps = set(re.findall(r"<(?:\w+_)?depend>([^<]+)</(?:\w+_)?depend>", text))
    assert "exo_rig" in deps or package == "exo_rig"
    assert not deps & set(forbidden), f"{package}/package.xml depends on {deps & set(forbidden)}"


def test_reference_node_imports_neither_the_offline_loop_nor_the_controllers():
    code = ("import exo_tools.reference_node, sys; "
            "print(sorted(m for m in sys.modules if m.startswith(('exo_sim', 'exo_control', "
            "'exo_tools.simulate'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True).stdout
    assert out.strip().splitlines()[-1] == "[]", out
