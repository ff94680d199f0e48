"""The one CDR codec of the rig's messages: what the nodes publish and what the bags store
(why one codec, and rclpy's serialiser's uninitialised padding: docs/BAGS.md, "One codec").

Pure Python (``struct``), no rclpy, no numpy. Plain CDR (XCDR1) as Fast DDS sends it: a
4-byte encapsulation header, then every value aligned to its size relative to the end of
that header; zero padding and no trailing bytes, so the bytes are deterministic.

The flat types (:data:`FLAT_TYPES`) hold only a header, strings, a u8/bool and float64/bool
sequences, so for given strings and lengths every number sits at a fixed offset; the reference
windows are trajectory_msgs/JointTrajectory; other types: rosbags' typestore, in the bag writer.
"""
from __future__ import annotations

import functools
import struct
from collections.abc import Mapping, Sequence
from typing import Any

from exo_rig.contract import NS_PER_S

CDR_LE = b"\x00\x01\x00\x00"

__all__ = [
    "CdrError", "CDR_LE", "FLAT_TYPES", "FlatMessage", "FlatType", "flat_type",
    "flat_layout", "decode_stamped_arrays", "encode_joint_trajectory",
    "decode_joint_trajectory", "cdr_stamp_ns", "HEADER", "STRING", "STRINGS", "DOUBLES", "U8", "BOOL", "BOOLS",
]


class CdrError(ValueError):
    """Bytes that do not parse as the expected message, or a message that does not encode."""


# ----------------------------------------------------------------------------- flat layouts
# Field kinds of a flat message, each with the constant that fixes its bytes:
HEADER = "header"    # std_msgs/Header: stamp (int32 sec, uint32 nanosec), frame_id; constant frame_id
STRING = "string"    # a string; constant: the text
STRINGS = "strings"  # string[]; constant: the tuple of texts
DOUBLES = "doubles"  # float64[]; constant: the length
U8 = "u8"            # uint8; no constant
BOOL = "bool"        # bool; no constant
BOOLS = "bools"      # bool[]; constant: the length

#: The rig's flat message types: their fields (name, kind) in message order, as in the
#: .msg files (test_bag checks them against the installed definitions).
FLAT_TYPES: dict[str, tuple[tuple[str, str], ...]] = {
    "sensor_msgs/msg/JointState": (
        ("header", HEADER), ("name", STRINGS), ("position", DOUBLES), ("velocity", DOUBLES),
        ("effort", DOUBLES)),
    "exo_msgs/msg/ValveCommand": (
        ("header", HEADER), ("name", STRINGS), ("delta_p", DOUBLES), ("pressure_a", DOUBLES),
        ("pressure_b", DOUBLES)),
    "exo_msgs/msg/PlantDiagnostics": (
        ("header", HEADER), ("name", STRINGS), ("delta_p_applied", DOUBLES),
        ("pressure_a", DOUBLES), ("pressure_b", DOUBLES), ("force_a", DOUBLES),
        ("force_b", DOUBLES), ("actuator_torque", DOUBLES), ("stop_torque", DOUBLES),
        ("safe_state", BOOL)),
    "exo_msgs/msg/ControllerState": (
        ("header", HEADER), ("controller_type", STRING), ("mode", U8), ("name", STRINGS),
        ("reference", DOUBLES), ("position", DOUBLES), ("error", DOUBLES),
        ("proxy_position", DOUBLES), ("sliding_variable", DOUBLES), ("saturated", BOOLS),
        ("delta_p", DOUBLES)),
}

_CONSTANT_KINDS = (HEADER, STRING, STRINGS, DOUBLES, BOOLS)
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")


def _string_bytes(text: str) -> bytes:
    data = str.encode(text) + b"\0"   # TypeError for what is not a str
    return _U32.pack(len(data)) + data


class FlatMessage:
    """The CDR bytes of a flat message with fixed strings and lengths, packed in one call.

    ``fields``: (kind, constant) pairs in message order (see the kinds above): one ``struct``
    format, the constant parts (encapsulation header, counts, strings, zero padding) as byte
    blobs and the numbers between them. :meth:`encode` takes one value per HEADER (the stamp,
    int ns), DOUBLES/BOOLS (a sequence of that length), U8 and BOOL field, in order:
    publishing these bytes costs about half of publishing a message object (rclpy converts
    the object field by field). ``decode(data)`` reads them back in one unpack: the values as
    :meth:`FlatType.walk` gives them, None if ``data`` (as long as the layout) lacks this
    layout's constant parts.
    """

    def __init__(self, fields: Sequence[tuple[str, Any]]) -> None:
        fmt = ["<"]
        blobs: list[bytes] = []
        args: list[str] = []     # the arguments of the one pack() call
        params: list[str] = []   # encode's parameters
        # decode's format: the same, but of the encapsulation header only the kind is checked
        # (the options may count trailing padding); the constant parts are compared, not copied
        dfmt = ["<2s2x"]
        checks = [f"v[0] != {CDR_LE[:2]!r}"]
        outs: list[str] = []     # decode's value of each field, as walk() gives it
        n_values = 1             # of decode's unpack
        pending = bytearray(CDR_LE)
        size = 0                 # bytes after the encapsulation header (the alignment origin)

        def const(data: bytes) -> None:
            nonlocal size
            pending.extend(data)
            size += len(data)

        def align(n: int) -> None:
            const(b"\0" * (-size % n))

        def end_constant() -> None:
            nonlocal n_values
            if pending:
                fmt.append(f"{len(pending)}s")
                args.append(f"C{len(blobs)}")
                blob = bytes(pending[4:] if not blobs else pending)
                blobs.append(bytes(pending))
                pending.clear()
                if blob:
                    dfmt.append(f"{len(blob)}s")
                    checks.append(f"v[{n_values}] != {blob!r}")
                    n_values += 1

        def number(code: str, nbytes: int, arg: str, count: int = 1) -> int:
            nonlocal size, n_values
            end_constant()
            fmt.append(code)
            dfmt.append(code)
            args.append(arg)
            size += nbytes
            n_values += count
            return n_values - count

        for i, (kind, c) in enumerate(fields):
            v = f"v{i}"
            if kind not in (U8, BOOL):
                align(4)
            if kind == HEADER:
                params.append(v)
                k = number("iI", 8, f"*divmod({v}, {NS_PER_S})", 2)
                outs.append(f"(v[{k}] * {NS_PER_S} + v[{k + 1}], {c!r})")
                const(_string_bytes(c))
            elif kind == STRING:
                const(_string_bytes(c))
                outs.append(repr(c))
            elif kind == STRINGS:
                const(_U32.pack(len(c)))
                for text in c:
                    align(4)
                    const(_string_bytes(text))
                outs.append(repr(tuple(c)))
            elif kind in (DOUBLES, BOOLS):
                const(_U32.pack(c))
                params.append(v)
                code, nbytes = ("d", 8) if kind == DOUBLES else ("?", 1)
                if c:
                    align(nbytes)
                    k = number(f"{c}{code}", c * nbytes, f"*{v}", c)
                outs.append(f"v[{k}:{k + c}]" if c else "()")
            elif kind in (U8, BOOL):
                params.append(v)
                outs.append(f"v[{number('B' if kind == U8 else '?', 1, v)}]")
            else:
                raise ValueError(f"unknown field kind {kind!r}")
        end_constant()
        env: dict[str, Any] = {"P": struct.Struct("".join(fmt)).pack, "U": struct.Struct("".join(dfmt)).unpack_from}
        env.update({f"C{j}": blob for j, blob in enumerate(blobs)})
        # One generated function each way per layout: the pack call with its constants in
        # place, and the unpack that checks them.
        exec(f"def encode({', '.join(params)}):\n    return P({', '.join(args)})\n"  # noqa: S102
             f"def decode(data):\n    v = U(data)\n    if {' or '.join(checks)}:\n        return None\n"
             f"    return [{', '.join(outs)}]\n", env)
        self.encode = env["encode"]
        self.decode = env["decode"]


def _get(msg: Any, name: str) -> Any:
    return msg[name] if isinstance(msg, Mapping) else getattr(msg, name)


def _encoder(fields, access: str, cache: dict, make):
    """Generate ``encode(m) -> bytes`` for a message given as nested dicts (``access``
    "dict"), objects ("attr") or either ("any"): it reads the fields, looks up the packing
    function of the message's strings and lengths in ``cache`` (``make(key)`` on a miss)
    and calls it with the numbers."""
    get = {"dict": "{0}[{1!r}]", "attr": "{0}.{1}", "any": "_get({0}, {1!r})"}[access].format

    lines = ["def encode(m):"]
    key: list[str] = []
    values: list[str] = []
    for i, (name, kind) in enumerate(fields):
        v = f"x{i}"
        lines.append(f"    {v} = {get('m', name)}")
        if kind == HEADER:
            lines.append(f"    s{i} = {get(v, 'stamp')}")
            key.append(get(v, 'frame_id'))
            values.append(f"{get(f's{i}', 'sec')} * {NS_PER_S} + {get(f's{i}', 'nanosec')}")
        elif kind == STRING:
            key.append(v)
        elif kind == STRINGS:
            key.append(f"tuple({v})")
        elif kind in (DOUBLES, BOOLS):
            key.append(f"len({v})")
            values.append(v)
        else:
            values.append(v)
    lines += [f"    k = ({', '.join(key)},)", "    f = CACHE.get(k)", "    if f is None:",
              "        f = make(k)", f"    return f({', '.join(values)})"]
    env: dict[str, Any] = {"_get": _get, "CACHE": cache, "make": make}
    exec("\n".join(lines), env)  # noqa: S102 - generated from FLAT_TYPES only
    return env["encode"]


class FlatType:
    """Encoder and parser of one flat message type of :data:`FLAT_TYPES` (``fields``, by
    default ``FLAT_TYPES[type_name]``, serves types of one layout under one name), through a
    cached :class:`FlatMessage` per strings and lengths.
    """

    def __init__(self, type_name: str, fields: tuple[tuple[str, str], ...] | None = None) -> None:
        self.type_name = type_name
        self.fields = FLAT_TYPES[type_name] if fields is None else fields
        self._by_length: dict[int, FlatMessage] = {}   # the last layout seen at each length
        self._messages: dict[tuple, FlatMessage] = {}
        self._packers: dict[tuple, Any] = {}
        self._from_dict, self._from_attrs, self._from_any = (
            _encoder(self.fields, access, self._packers, self._packer)
            for access in ("dict", "attr", "any"))

    def message(self, constants: Sequence[Any]) -> FlatMessage:
        """The FlatMessage of this type for the constants (one per field of a constant kind:
        frame_id, texts, lengths; in field order)."""
        key = tuple(constants)
        fm = self._messages.get(key)
        if fm is None:
            if len(self._messages) > 256:   # messages whose names or lengths keep changing
                for cache in (self._messages, self._packers, self._by_length):
                    cache.clear()
            it = iter(key)
            fm = self._messages[key] = FlatMessage(
                [(kind, next(it) if kind in _CONSTANT_KINDS else None) for _, kind in self.fields])
        return fm

    def _packer(self, key: tuple):
        fn = self._packers[key] = self.message(key).encode
        return fn

    def encode(self, msg: Any) -> bytes:
        """The CDR bytes of ``msg`` (nested dicts, an object, or a mix). Raises CdrError."""
        try:
            try:
                if type(msg) is dict:
                    return self._from_dict(msg)
                if not isinstance(msg, Mapping):
                    return self._from_attrs(msg)
            except (KeyError, AttributeError, TypeError):
                pass   # dicts and objects mixed: the generic reader below
            return self._from_any(msg)
        except (KeyError, AttributeError) as err:
            raise CdrError(f"{self.type_name}: message lacks field {err}") from None
        except (TypeError, ValueError, struct.error) as err:
            raise CdrError(f"{self.type_name}: bad field value: {err}") from None

    def walk(self, data, start: int = 0, end: int | None = None) -> tuple[list, list]:
        """Parse the message at ``data[start:end]``: ``(values, places)``, one per field.

        values: HEADER (stamp_ns, frame_id), STRING str, STRINGS tuple of str, DOUBLES and
        BOOLS tuples, U8 int, BOOL bool. places: ``(fixed_from, fixed_to, at, n)`` offsets
        from ``start``: the bytes ``[fixed_from, fixed_to)`` are fixed by the constants
        (counts, strings; empty for U8/BOOL) and the ``n`` values start at ``at`` (the stamp
        for HEADER). Raises CdrError.
        """
        end = len(data) if end is None else end
        if bytes(data[start:start + 2]) != CDR_LE[:2]:
            raise CdrError(f"{self.type_name}: not little-endian CDR")
        base = start + 4   # the alignment origin
        pos = base
        values: list = []
        places: list = []
        u32 = _U32.unpack_from

        def string() -> str:
            nonlocal pos
            pos += -(pos - base) % 4
            (n,) = u32(data, pos)
            if n < 1 or pos + 4 + n > end:
                raise CdrError(f"{self.type_name}: bad string length {n}")
            text = str(bytes(data[pos + 4:pos + 3 + n]), "utf-8")
            pos += 4 + n
            return text

        try:
            for name, kind in self.fields:
                if kind in (U8, BOOL):
                    if pos >= end:
                        raise CdrError(f"{self.type_name}.{name}: message truncated")
                    v = data[pos]
                    values.append(v if kind == U8 else bool(v))
                    places.append((pos - start, pos - start, pos - start, 1))
                    pos += 1
                    continue
                pos += -(pos - base) % 4
                first = pos
                if kind == HEADER:
                    sec, nsec = _STAMP.unpack_from(data, pos)
                    pos += 8
                    values.append((sec * NS_PER_S + nsec, string()))
                    places.append((first + 8 - start, pos - start, first - start, 1))
                elif kind == STRING:
                    values.append(string())
                    places.append((first - start, pos - start, pos - start, 0))
                elif kind == STRINGS:
                    (n,) = u32(data, pos)
                    pos += 4
                    if n > end - pos:
                        raise CdrError(f"{self.type_name}.{name}: bad count {n}")
                    values.append(tuple(string() for _ in range(n)))
                    places.append((first - start, pos - start, pos - start, 0))
                else:   # DOUBLES / BOOLS
                    (n,) = u32(data, pos)
                    pos += 4
                    size, code = (8, "d") if kind == DOUBLES else (1, "?")
                    if n and size > 1:
                        pos += -(pos - base) % size
                    if pos + n * size > end:
                        raise CdrError(f"{self.type_name}.{name}: {n} elements overrun the message")
                    values.append(struct.unpack_from(f"<{n}{code}", data, pos))
                    places.append((first - start, first + 4 - start, pos - start, n))
                    pos += n * size
        except (struct.error, UnicodeDecodeError) as err:
            raise CdrError(f"{self.type_name}: malformed message ({err})") from None
        if end - pos > 3:
            raise CdrError(f"{self.type_name}: {end - pos} unexpected bytes after the message")
        return values, places

    def values(self, data) -> list:
        """The values of one message, as :meth:`walk` gives them. Raises CdrError.

        A message with the constant parts (strings, counts) of the last one of its length is
        read by that layout's compiled decoder; any other is walked and its layout compiled."""
        fm = self._by_length.get(len(data))
        if fm is not None:
            values = fm.decode(data)
            if values is not None:
                return values
        values, _ = self.walk(data)
        self._by_length[len(data)] = self.message(
            [v[1] if kind == HEADER else len(v) if kind in (DOUBLES, BOOLS) else v
             for v, (_, kind) in zip(values, self.fields) if kind in _CONSTANT_KINDS])
        return values


@functools.cache
def flat_type(type_name: str) -> FlatType | None:
    """The FlatType of a message type (``pkg/msg/Type``), None if it is not a flat type."""
    return FlatType(type_name) if type_name in FLAT_TYPES else None


def flat_layout(type_name: str, names: Sequence[str], **constants) -> FlatMessage:
    """The FlatMessage of the flat type ``type_name`` for the joint ``names``: empty frame_id,
    every array one value per joint unless its length is in ``constants`` by field name
    (``effort=0``: an empty JointState effort, given as ``()``), which also gives the strings
    (``controller_type="psmc"``). Built once at start-up; encoding with it is the per-tick cost."""
    const = []
    for name, kind in FLAT_TYPES[type_name]:
        if kind == HEADER:
            const.append("")
        elif kind == STRINGS:
            const.append(tuple(names))
        elif kind in _CONSTANT_KINDS:
            const.append(constants[name] if kind == STRING else constants.get(name, len(names)))
    return flat_type(type_name).message(const)


# ----------------------------------------------------------------------------- fast readers


def cdr_stamp_ns(data: bytes) -> int:
    """``header.stamp`` [ns] of a message that begins with a std_msgs/Header, read from its
    little-endian CDR bytes without decoding the rest (a monitor counting 2 kHz streams)."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec * NS_PER_S + nanosec


# sensor_msgs/JointState (position, velocity, effort) and exo_msgs/ValveCommand (delta_p,
# pressure_a, pressure_b) have one layout: a header, string[] name, three float64[].
_STAMPED_ARRAYS = FlatType("JointState/ValveCommand", FLAT_TYPES["sensor_msgs/msg/JointState"])


def decode_stamped_arrays(data: bytes):
    """``(stamp_ns, names, arrays)`` (a list, a list of three tuples) of a JointState or a
    ValveCommand from its CDR bytes: about 10 times cheaper than rclpy's conversion, which
    matters at 2 kHz. Raises CdrError (little-endian CDR only)."""
    header, names, *arrays = _STAMPED_ARRAYS.values(data)
    return header[0], list(names), arrays


# ----------------------------------------------------------------------------- reference windows
# trajectory_msgs/JointTrajectory windows are large (1000 points per 0.5 s). Through rclpy's
# message conversion one costs about 10 ms to take and 40 ms to publish, time during which
# a controller would answer no JointState. So the reference node publishes the bytes written
# here, and the controller takes them with a raw subscription and reads only what it needs
# (point times and positions, about 2 ms per 1000 points).


def encode_joint_trajectory(epoch_ns: int, joint_names: Sequence[str],
                            times_ns: Sequence[int], positions: Sequence[Sequence[float]],
                            velocities: Sequence[Sequence[float]] = (),
                            accelerations: Sequence[Sequence[float]] = (),
                            frame_id: str = "") -> bytes:
    """The CDR bytes of a trajectory_msgs/JointTrajectory: ``header.stamp = epoch_ns``, point i
    at ``time_from_start = times_ns[i]`` with ``positions[i]`` (and, when given,
    ``velocities[i]``, ``accelerations[i]``), no effort."""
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
        data = _string_bytes(text)
        align(4)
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
    return CDR_LE + struct.pack("".join(fmt), *values)


def decode_joint_trajectory(data: bytes):
    """``(stamp_ns, joint_names, times_ns, positions)`` of a JointTrajectory's CDR bytes (a raw
    subscription's): the header stamp, the ``time_from_start`` of each point [ns] and its
    positions (a tuple per point, ``()`` where it has none); velocities, accelerations and
    efforts skipped. Raises CdrError for bytes that do not parse."""
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise CdrError("not a plain CDR message")
    e = "<" if data[1] == 1 else ">"
    u32 = struct.Struct(e + "I").unpack_from
    i32u32 = struct.Struct(e + "iI").unpack_from
    buf = memoryview(data)[4:]
    size = len(buf)
    try:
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
    return sec * NS_PER_S + nanosec, names, times, positions
