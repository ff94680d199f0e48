"""The CDR codec of the rig's messages (pure Python, no rclpy): the fixed-layout writer
of the 2 kHz streams (:class:`FlatMessage` and the ``*_layout`` functions), the readers of
their raw bytes (:func:`decode_stamped_arrays`) and of the reference windows
(:func:`encode_joint_trajectory`, :func:`decode_joint_trajectory`).

The rest of the rig contract lives beside it: ``exo_rig.contract`` (joint names, topics,
QoS rows, stamps), ``exo_rig.qos``, ``exo_rig.params`` and ``exo_rig.nodes``.
"""
from __future__ import annotations

import struct
from typing import Sequence

from exo_rig.contract import NS_PER_S

# ----------------------------------------------------------------------------- reference CDR
# trajectory_msgs/JointTrajectory windows are large (1000 points per 0.5 s). Through rclpy's
# message conversion one costs about 10 ms to take and 40 ms to publish, time during which
# a controller would answer no JointState. So the reference node publishes the serialised
# bytes it writes itself, and the controller takes them with a raw subscription and reads
# only what it needs (point times and positions, about 2 ms per 1000 points).
# Plain CDR (XCDR1), as Fast DDS sends it: 4-byte encapsulation header, then every value
# aligned to its size relative to the end of that header.

_CDR_LE = b"\x00\x01\x00\x00"


class CdrError(ValueError):
    """Bytes that are not a well-formed JointTrajectory."""


def encode_joint_trajectory(epoch_ns: int, joint_names: Sequence[str],
                            times_ns: Sequence[int], positions: Sequence[Sequence[float]],
                            velocities: Sequence[Sequence[float]] = (),
                            accelerations: Sequence[Sequence[float]] = (),
                            frame_id: str = "") -> bytes:
    """The CDR bytes of a trajectory_msgs/JointTrajectory: ``header.stamp = epoch_ns``,
    point i at ``time_from_start = times_ns[i]`` with ``positions[i]`` (and, when given,
    ``velocities[i]``, ``accelerations[i]``), no effort. Exactly what Fast DDS would send
    for the same message (zero padding, no trailing bytes)."""
    fmt = ["<"]
    values: list = []
    offset = 0

    def align(n: int) -> None:
        nonlocal offset
        pad = -offset % n
        if pad:
            fmt.append(f"{pad}x")
            offset += pad

    def put(code: str, size: int, *vals) -> None:
        nonlocal offset
        fmt.append(code)
        values.extend(vals)
        offset += size

    def string(text: str) -> None:
        data = text.encode() + b"\0"
        align(4)
        put("I", 4, len(data))
        put(f"{len(data)}s", len(data), data)

    def doubles(vals: Sequence[float]) -> None:
        align(4)
        put("I", 4, len(vals))
        if vals:
            align(8)
            put(f"{len(vals)}d", 8 * len(vals), *vals)

    put("iI", 8, *divmod(int(epoch_ns), NS_PER_S))
    string(frame_id)
    align(4)
    put("I", 4, len(joint_names))
    for name in joint_names:
        string(name)
    align(4)
    put("I", 4, len(times_ns))
    for i, t_ns in enumerate(times_ns):
        doubles(positions[i])
        doubles(velocities[i] if velocities else ())
        doubles(accelerations[i] if accelerations else ())
        doubles(())  # effort
        align(4)
        put("iI", 8, *divmod(int(t_ns), NS_PER_S))
    return _CDR_LE + struct.pack("".join(fmt), *values)


def _header_and_names(buf, u32, i32u32):
    """The start both decoders share: std_msgs/Header (stamp, frame_id) and a string[]
    (joint names), from the CDR body ``buf`` (after the 4-byte encapsulation header) with
    the unpackers of its byte order. Returns (stamp_ns, names, offset of what follows)."""
    size = len(buf)
    sec, nanosec = i32u32(buf, 0)
    (n,) = u32(buf, 8)
    o = (12 + n + 3) & ~3
    (count,) = u32(buf, o)
    o += 4
    if count > size:
        raise CdrError("bad name sequence")
    names = []
    for _ in range(count):
        (n,) = u32(buf, o)
        o += 4
        if n < 1 or o + n > size:
            raise CdrError("bad string")
        names.append(str(buf[o:o + n - 1], "utf-8"))
        o = (o + n + 3) & ~3
    return sec * NS_PER_S + nanosec, names, o


def decode_joint_trajectory(data: bytes):
    """Read a JointTrajectory from its CDR bytes (a raw subscription's message).

    Returns ``(stamp_ns, joint_names, times_ns, positions)``: header stamp, names, the
    ``time_from_start`` of each point [ns] and its positions (a tuple per point, ``()``
    where a point has none). Velocities, accelerations and efforts are skipped.
    Raises CdrError for bytes that do not parse."""
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise CdrError("not a plain CDR message")
    e = "<" if data[1] == 1 else ">"
    u32 = struct.Struct(e + "I").unpack_from
    i32u32 = struct.Struct(e + "iI").unpack_from
    buf = memoryview(data)[4:]
    size = len(buf)
    try:
        t_ns, names, o = _header_and_names(buf, u32, i32u32)
        (npts,) = u32(buf, o)
        o += 4
        if npts * 24 > size:
            raise CdrError("bad points length")
        times = [0] * npts
        positions = [()] * npts
        formats = {}
        for i in range(npts):
            (c,) = u32(buf, o)
            o += 4
            if c:
                o = (o + 7) & ~7
                fmt = formats.get(c)
                if fmt is None:
                    fmt = formats[c] = struct.Struct(f"{e}{c}d").unpack_from
                positions[i] = fmt(buf, o)
                o += 8 * c
            for _ in range(3):  # velocities, accelerations, effort
                o = (o + 3) & ~3
                (c,) = u32(buf, o)
                o += 4
                if c:
                    o = ((o + 7) & ~7) + 8 * c
            o = (o + 3) & ~3
            s, ns = i32u32(buf, o)
            o += 8
            times[i] = s * NS_PER_S + ns
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f"truncated JointTrajectory: {exc}") from None
    return t_ns, names, times, positions


_U32 = struct.Struct("<I").unpack_from
_STAMP = struct.Struct("<iI").unpack_from
_DOUBLES = {n: struct.Struct(f"<{n}d").unpack_from for n in range(1, 9)}


def cdr_stamp_ns(data: bytes) -> int:
    """``header.stamp`` [ns] of a message that begins with a std_msgs/Header, read from its
    little-endian CDR bytes without decoding the rest (a monitor counting 2 kHz streams)."""
    sec, nanosec = _STAMP(data, 4)
    return sec * NS_PER_S + nanosec


def cdr_stamp_ns(data: bytes) -> int:
    """``header.stamp`` [ns] of a message that begins with a std_msgs/Header, read from its
    little-endian CDR bytes without decoding the rest (a monitor counting 2 kHz streams)."""
    sec, nanosec = _STAMP(data, 4)
    return sec * NS_PER_S + nanosec


def decode_stamped_arrays(data: bytes, n_arrays: int = 3):
    """Read the messages of the form header, string[] name, then ``n_arrays`` float64[]
    from their CDR bytes: sensor_msgs/JointState (position, velocity, effort) and
    exo_msgs/ValveCommand (delta_p, pressure_a, pressure_b). About 10 times cheaper than
    rclpy's conversion to a message object, which matters at 2 kHz.

    Returns ``(stamp_ns, names, arrays)``, ``arrays`` a list of tuples. Raises CdrError
    for bytes that do not parse (little-endian CDR only)."""
    if len(data) < 16 or data[0] != 0 or data[1] != 1:
        raise CdrError("not a little-endian CDR message")
    buf = memoryview(data)[4:]
    size = len(buf)
    try:
        t_ns, names, o = _header_and_names(buf, _U32, _STAMP)
        arrays = []
        for _ in range(n_arrays):
            o = (o + 3) & ~3
            (c,) = _U32(buf, o)
            o += 4
            if c:
                o = (o + 7) & ~7
                if o + 8 * c > size:
                    raise CdrError("truncated array")
                fmt = _DOUBLES.get(c) or struct.Struct(f"<{c}d").unpack_from
                arrays.append(fmt(buf, o))
                o += 8 * c
            else:
                arrays.append(())
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f"malformed message: {exc}") from None
    return t_ns, names, arrays


class FlatMessage:
    """The CDR bytes of a message with a fixed layout, written into a template.

    For the 2 kHz streams (JointState, ValveCommand, PlantDiagnostics, ControllerState) the
    strings and array lengths never change, so every value sits at a fixed offset: the
    template holds the constant part (encapsulation header, counts, strings, zero padding)
    and :meth:`encode` packs the stamp and the numbers into a copy. Publishing these bytes
    costs about half of publishing a message object (rclpy converts the object field by
    field), and the bytes are deterministic (rclpy's serialiser leaves padding
    uninitialised). The layout is plain CDR (XCDR1, little endian) as Fast DDS writes it.

    ``fields`` (in message order): ``("stamp",)`` a std_msgs/Header with an empty frame_id,
    ``("string", text)``, ``("strings", names)``, ``("doubles", n)``, ``("u8",)``,
    ``("bool",)``, ``("bools", n)``. ``encode(*values)`` takes one value per stamp (int ns),
    doubles/bools (a sequence of that length), u8 and bool field, in order.
    """

    def __init__(self, fields) -> None:
        out = bytearray()
        self._slots = []   # (offset, struct, kind)

        def align(n):
            out.extend(b"\0" * (-len(out) % n))

        def put_u32(v):
            align(4)
            out.extend(struct.pack("<I", v))

        def put_string(text):
            data = text.encode() + b"\0"
            put_u32(len(data))
            out.extend(data)

        for field in fields:
            kind = field[0]
            if kind == "stamp":
                align(4)
                self._slots.append((len(out), struct.Struct("<iI"), "stamp"))
                out.extend(b"\0" * 8)
                put_string("")   # frame_id
            elif kind == "string":
                put_string(field[1])
            elif kind == "strings":
                put_u32(len(field[1]))
                for text in field[1]:
                    put_string(text)
            elif kind in ("doubles", "bools"):
                n = field[1]
                put_u32(n)
                if n:
                    if kind == "doubles":
                        align(8)
                        self._slots.append((len(out), struct.Struct(f"<{n}d"), "seq"))
                        out.extend(b"\0" * 8 * n)
                    else:
                        self._slots.append((len(out), struct.Struct(f"<{n}?"), "seq"))
                        out.extend(b"\0" * n)
            elif kind in ("u8", "bool"):
                self._slots.append((len(out), struct.Struct("<B" if kind == "u8" else "<?"),
                                    "scalar"))
                out.extend(b"\0")
            else:
                raise ValueError(f"unknown field kind {kind!r}")
        self._template = bytes(_CDR_LE + out)
        self._slots = [(o + 4, st.pack_into, k) for o, st, k in self._slots]

    def encode(self, *values) -> bytes:
        buf = bytearray(self._template)
        for (offset, pack_into, kind), value in zip(self._slots, values):
            if kind == "seq":
                pack_into(buf, offset, *value)
            elif kind == "stamp":
                pack_into(buf, offset, *divmod(value, NS_PER_S))
            else:
                pack_into(buf, offset, value)
        return bytes(buf)


def joint_state_layout(names: Sequence[str]) -> FlatMessage:
    """sensor_msgs/JointState: stamp, names, position, velocity, effort (one per joint)."""
    n = len(names)
    return FlatMessage([("stamp",), ("strings", list(names)), ("doubles", n),
                        ("doubles", n), ("doubles", n)])


def valve_command_layout(names: Sequence[str]) -> FlatMessage:
    """exo_msgs/ValveCommand: stamp, names, delta_p, pressure_a, pressure_b."""
    return joint_state_layout(names)  # the same layout: header, string[], 3 x float64[]


def plant_diagnostics_layout(names: Sequence[str]) -> FlatMessage:
    """exo_msgs/PlantDiagnostics: stamp, names, delta_p_applied, pressure_a, pressure_b,
    force_a, force_b, actuator_torque, stop_torque, safe_state."""
    n = len(names)
    return FlatMessage([("stamp",), ("strings", list(names))] + [("doubles", n)] * 7
                       + [("bool",)])


def controller_state_layout(controller_type: str, names: Sequence[str]) -> FlatMessage:
    """exo_msgs/ControllerState: stamp, controller_type, mode, names, reference, position,
    error, proxy_position, sliding_variable, saturated, delta_p."""
    n = len(names)
    return FlatMessage([("stamp",), ("string", controller_type), ("u8",),
                        ("strings", list(names))] + [("doubles", n)] * 5
                       + [("bools", n), ("doubles", n)])
