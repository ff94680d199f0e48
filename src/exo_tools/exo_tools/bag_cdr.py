"""Fast CDR (XCDR1, little endian) encoding and decoding of "flat" ROS 2 messages.

A flat message has only primitive fields, strings, nested non-array messages (e.g.
std_msgs/Header) and arrays/sequences of primitives or strings -- JointState,
ValveCommand, ControllerState, PlantDiagnostics, Clock. For these types:

- `FlatLayout.encode(msg)` writes exactly the bytes mcap_ros2's dynamic serializer and
  Fast DDS produce (zero padding, no trailing bytes), from a generated Python function,
  about 5x faster than mcap_ros2;
- `FlatLayout.decode(data)` parses one message with `struct`;
- `FlatLayout.columns(buf, offsets, lengths)` decodes many messages at once into numpy
  columns: messages of equal length and equal strings/sequence counts share one byte
  layout, so each numeric field is a strided view of an N x L byte matrix.

The tests check all three against mcap_ros2 on the project's types. Types that are not
flat (JointTrajectory: a sequence of messages) return None from `compile_layout`, and
the callers use mcap_ros2.
"""
from __future__ import annotations

import struct
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .bag_mcap import gather
from .bag_schema import PRIMITIVE_TYPES, STRING_TYPES, Field, parse_schema_text, short_type_name

__all__ = ["Leaf", "FlatLayout", "compile_layout", "compile_encoder", "CdrError"]

CDR_LE_HEADER = b"\x00\x01\x00\x00"

SCALAR, STRING, SEQ, ARR, STR_SEQ, STR_ARR = "scalar", "string", "seq", "arr", "str_seq", "str_arr"

_NP_DTYPES = {
    "?": np.dtype("u1"), "B": np.dtype("u1"), "b": np.dtype("i1"), "h": np.dtype("<i2"),
    "H": np.dtype("<u2"), "i": np.dtype("<i4"), "I": np.dtype("<u4"), "q": np.dtype("<i8"),
    "Q": np.dtype("<u8"), "f": np.dtype("<f4"), "d": np.dtype("<f8"),
}


class CdrError(ValueError):
    """Bytes that do not parse as the expected message type."""


@dataclass(frozen=True)
class Leaf:
    """One leaf field of a flattened message: a path of field names and a kind."""
    path: tuple[str, ...]
    kind: str            # SCALAR | STRING | SEQ | ARR | STR_SEQ | STR_ARR
    code: str = ""       # struct code of the primitive ("" for strings)
    size: int = 0        # bytes of one primitive element
    count: int = 0       # fixed array length (ARR, STR_ARR)
    is_bool: bool = False

    @property
    def key(self) -> str:
        return ".".join(self.path)


def _flatten(types: dict[str, list[Field]], name: str, prefix: tuple[str, ...], depth: int = 0):
    if depth > 20:
        raise CdrError(f"{name}: nesting too deep")
    leaves = []
    for f in types[name]:
        path = prefix + (f.name,)
        if f.is_complex:
            if f.array is not None:
                return None  # a sequence of messages: not flat
            sub = _flatten(types, f.type, path, depth + 1)
            if sub is None:
                return None
            leaves.extend(sub)
        elif f.type in STRING_TYPES:
            if f.type == "wstring":
                return None
            if f.array is None:
                leaves.append(Leaf(path, STRING))
            elif f.array < 0:
                leaves.append(Leaf(path, STR_SEQ))
            else:
                leaves.append(Leaf(path, STR_ARR, count=f.array))
        else:
            code, size = PRIMITIVE_TYPES[f.type]
            is_bool = f.type == "bool"
            if f.array is None:
                leaves.append(Leaf(path, SCALAR, code, size, is_bool=is_bool))
            elif f.array < 0:
                leaves.append(Leaf(path, SEQ, code, size, is_bool=is_bool))
            else:
                leaves.append(Leaf(path, ARR, code, size, count=f.array, is_bool=is_bool))
    return leaves


def compile_layout(type_name: str, schema_text: str) -> "FlatLayout | None":
    """A FlatLayout for a flat message type, None if the type is not flat."""
    types = parse_schema_text(type_name, schema_text)
    leaves = _flatten(types, short_type_name(type_name), ())
    if leaves is None or not leaves:
        return None
    return FlatLayout(type_name, leaves)


def _get(obj: Any, name: str) -> Any:
    if isinstance(obj, Mapping):
        return obj[name]
    return getattr(obj, name)


class FlatLayout:
    """Encoder and decoders of one flat message type (see the module doc)."""

    def __init__(self, type_name: str, leaves: list[Leaf]):
        self.type_name = type_name
        self.leaves = leaves
        self.keys = [leaf.key for leaf in leaves]
        self._cache: dict[tuple, Any] = {}
        self._encode_dict = self._build_encoder("dict")
        self._encode_attr = self._build_encoder("attr")
        self._encode_any = self._build_encoder("generic")

    # ---------------------------------------------------------------- encoding
    def _build_encoder(self, access: str = "generic"):
        """Generate the encoder; access "dict" (m["f"]), "attr" (m.f) or "generic" (either).

        The encoder reads every leaf, forms a key of the strings and sequence lengths (which
        fix the byte layout), and calls a function specialised for that key: one
        struct.pack of the numbers with the string parts, lengths and padding as constants.
        """
        lines = ["def encode(m):"]
        env: dict[str, Any] = {"_get": _get, "CACHE": self._cache, "make": self._make_packer}
        known: dict[tuple[str, ...], str] = {(): "m"}

        def get(parent: str, name: str) -> str:
            if access == "dict":
                return f"{parent}[{name!r}]"
            if access == "attr":
                return f"{parent}.{name}"
            return f"_get({parent}, {name!r})"

        def var_for(path: tuple[str, ...]) -> str:
            if path in known:
                return known[path]
            parent = var_for(path[:-1])
            name = "v_" + "_".join(path)
            lines.append(f"    {name} = {get(parent, path[-1])}")
            known[path] = name
            return name

        key_parts, args = [], []
        for i, leaf in enumerate(self.leaves):
            parent = var_for(leaf.path[:-1])
            v = f"x{i}"
            lines.append(f"    {v} = {get(parent, leaf.path[-1])}")
            if leaf.kind == STRING:
                key_parts.append(v)
            elif leaf.kind in (STR_SEQ, STR_ARR):
                key_parts.append(f"tuple({v})")
            elif leaf.kind in (SEQ, ARR):
                key_parts.append(f"len({v})")
                args.append(v)
            else:
                args.append(v)
        lines.append(f"    key = ({', '.join(key_parts)}{',' if len(key_parts) == 1 else ''})")
        lines.append("    f = CACHE.get(key)")
        lines.append("    if f is None: f = make(key)")
        lines.append(f"    return f({', '.join(args)})")
        exec("\n".join(lines), env)  # noqa: S102 - generated from the parsed schema only
        return env["encode"]

    def _make_packer(self, key: tuple):
        """The specialised packing function for one key (strings + sequence lengths)."""
        if len(self._cache) > 256:
            self._cache.clear()
        fmt = ["<"]
        consts: list[bytes] = []
        call: list[str] = []
        params: list[str] = []
        pos = 0  # bytes after the 4-byte encapsulation header (the alignment origin)
        k = iter(key)

        def pad(size: int) -> None:
            nonlocal pos
            p = (-pos) % size if size > 1 else 0
            if p:
                fmt.append(f"{p}x")
                pos += p

        def const(blob: bytes) -> None:
            nonlocal pos
            fmt.append(f"{len(blob)}s")
            call.append(f"C{len(consts)}")
            consts.append(blob)
            pos += len(blob)

        def str_blob(text: str) -> bytes:
            b = text.encode("utf-8")
            return struct.pack("<I", len(b) + 1) + b + b"\x00"

        const(CDR_LE_HEADER)
        pos = 0
        for i, leaf in enumerate(self.leaves):
            if leaf.kind == SCALAR:
                pad(leaf.size)
                fmt.append(leaf.code)
                params.append(f"a{i}")
                call.append(f"a{i}")
                pos += leaf.size
            elif leaf.kind == STRING:
                pad(4)
                const(str_blob(next(k)))
            elif leaf.kind in (STR_SEQ, STR_ARR):
                items = next(k)
                pad(4)
                if leaf.kind == STR_ARR and len(items) != leaf.count:
                    raise CdrError(f"{leaf.key}: expected {leaf.count} strings, got {len(items)}")
                blob = struct.pack("<I", len(items)) if leaf.kind == STR_SEQ else b""
                for text in items:
                    p = (-(pos + len(blob))) % 4
                    blob += b"\x00" * p + str_blob(text)
                const(blob)
            else:  # SEQ / ARR of numbers
                n = next(k)
                if leaf.kind == SEQ:
                    pad(4)
                    const(struct.pack("<I", n))
                elif n != leaf.count:
                    raise CdrError(f"{leaf.key}: expected {leaf.count} elements, got {n}")
                params.append(f"a{i}")
                if n:
                    pad(leaf.size)
                    fmt.append(f"{n}{leaf.code}")
                    call.append(f"*a{i}")
                    pos += n * leaf.size
        packer = struct.Struct("".join(fmt))
        env: dict[str, Any] = {"P": packer.pack}
        env.update({f"C{j}": c for j, c in enumerate(consts)})
        src = f"def f({', '.join(params)}):\n    return P({', '.join(call)})\n"
        exec(src, env)  # noqa: S102 - generated from the parsed schema only
        fn = env["f"]
        self._cache[key] = fn
        return fn


    def encode(self, msg: Any) -> bytes:
        """CDR bytes of `msg` (a nested dict or an object with the fields as attributes)."""
        try:
            try:
                if type(msg) is dict:
                    return self._encode_dict(msg)
                if not isinstance(msg, Mapping):
                    return self._encode_attr(msg)
            except (KeyError, AttributeError, TypeError):
                pass  # mixed dicts and objects: the generic encoder below
            return self._encode_any(msg)
        except (KeyError, AttributeError) as err:
            raise CdrError(f"{self.type_name}: message lacks field {err}") from None
        except (TypeError, struct.error) as err:
            raise CdrError(f"{self.type_name}: bad field value: {err}") from None

    # ---------------------------------------------------------------- decoding
    def walk(self, data, start: int = 0, end: int | None = None):
        """Parse one message at data[start:end]: (values, positions), one per leaf.

        positions[i] = (offset of the count/length word or -1, offset of the payload, count),
        offsets relative to `start`.
        """
        if end is None:
            end = len(data)
        if bytes(data[start:start + 2]) != CDR_LE_HEADER[:2]:
            raise CdrError(f"{self.type_name}: not little-endian CDR (header "
                           f"{bytes(data[start:start + 4]).hex()})")
        pos = start + 4
        values: list[Any] = []
        positions: list[tuple[int, int, int]] = []
        unpack = struct.unpack_from
        try:
            for leaf in self.leaves:
                kind = leaf.kind
                if kind == SCALAR:
                    if leaf.size > 1:
                        pos += (start + 4 - pos) % leaf.size
                    (val,) = unpack("<" + leaf.code, data, pos)
                    positions.append((-1, pos - start, 1))
                    values.append(val)
                    pos += leaf.size
                elif kind == STRING:
                    pos += (start + 4 - pos) % 4
                    (n,) = unpack("<I", data, pos)
                    if n == 0 or pos + 4 + n > end:
                        raise CdrError(f"{self.type_name}.{leaf.key}: bad string length {n}")
                    values.append(bytes(data[pos + 4:pos + 3 + n]).decode("utf-8"))
                    positions.append((pos - start, pos + 4 - start, n))
                    pos += 4 + n
                elif kind in (SEQ, ARR):
                    cpos = -1
                    if kind == SEQ:
                        pos += (start + 4 - pos) % 4
                        (n,) = unpack("<I", data, pos)
                        cpos = pos - start
                        pos += 4
                    else:
                        n = leaf.count
                    if n and leaf.size > 1:
                        pos += (start + 4 - pos) % leaf.size
                    if pos + n * leaf.size > end:
                        raise CdrError(f"{self.type_name}.{leaf.key}: {n} elements overrun the message")
                    vals = unpack(f"<{n}{leaf.code}", data, pos)
                    positions.append((cpos, pos - start, n))
                    values.append(vals)
                    pos += n * leaf.size
                else:  # STR_SEQ / STR_ARR
                    cpos = -1
                    if kind == STR_SEQ:
                        pos += (start + 4 - pos) % 4
                        (n,) = unpack("<I", data, pos)
                        cpos = pos - start
                        pos += 4
                    else:
                        n = leaf.count
                    if n > end - pos:
                        raise CdrError(f"{self.type_name}.{leaf.key}: bad count {n}")
                    first = pos
                    strs = []
                    for _ in range(n):
                        pos += (start + 4 - pos) % 4
                        (k,) = unpack("<I", data, pos)
                        if k == 0 or pos + 4 + k > end:
                            raise CdrError(f"{self.type_name}.{leaf.key}: bad string length {k}")
                        strs.append(bytes(data[pos + 4:pos + 3 + k]).decode("utf-8"))
                        pos += 4 + k
                    values.append(tuple(strs))
                    positions.append((cpos if cpos >= 0 else first - start, first - start, pos - first))
        except struct.error as err:
            raise CdrError(f"{self.type_name}: message truncated ({err})") from None
        if end - pos > 3:
            raise CdrError(f"{self.type_name}: {end - pos} unexpected bytes after the message")
        return values, positions

    def decode(self, data) -> dict[str, Any]:
        """One message -> {leaf key ("header.stamp.sec", "position", ...): value}."""
        values, _ = self.walk(data)
        return dict(zip(self.keys, values))

    def nested(self, flat: Mapping[str, Any]) -> dict[str, Any]:
        """{leaf key: value} -> nested dicts of field names (the shape mcap_ros2 encodes)."""
        out: dict[str, Any] = {}
        for leaf in self.leaves:
            d = out
            for name in leaf.path[:-1]:
                d = d.setdefault(name, {})
            value = flat[leaf.key]
            if leaf.kind in (SEQ, ARR, STR_SEQ, STR_ARR):
                value = list(value)
            d[leaf.path[-1]] = value
        return out

    # ---------------------------------------------------------------- columns
    def columns(self, buf, offsets: np.ndarray, lengths: np.ndarray) -> dict[str, Any]:
        """Decode the messages buf[offsets[i]:offsets[i]+lengths[i]] into columns.

        Returns {leaf key: column}: a numeric scalar -> (N,) array; a numeric sequence ->
        (N, n) array when every message has n elements, else a list of 1-D arrays; a string
        -> list of str; a string sequence -> list of tuples. Bools come as bool arrays.
        """
        arr = None
        offsets = np.asarray(offsets, dtype=np.int64)
        lengths = np.asarray(lengths, dtype=np.int64)
        n_msgs = len(offsets)
        # per leaf: list of (row indices, values) pieces
        pieces: list[list[tuple[np.ndarray, Any]]] = [[] for _ in self.leaves]
        if n_msgs:
            uniq = np.unique(lengths)
            for length in uniq:
                rows = np.nonzero(lengths == length)[0]
                self._columns_group(arr, buf, offsets, rows, int(length), pieces)
        return {leaf.key: self._assemble(leaf, pieces[i], n_msgs) for i, leaf in enumerate(self.leaves)}

    def _columns_group(self, arr, buf, offsets, rows, length, pieces) -> None:
        o0 = int(offsets[rows[0]])
        values, positions = self.walk(buf, o0, o0 + length)
        struct_cols: list[int] = [0, 1]
        for leaf, (cpos, ppos, n) in zip(self.leaves, positions):
            if leaf.kind == STRING:
                struct_cols.extend(range(cpos, ppos + n))
            elif leaf.kind in (SEQ, ARR):
                if cpos >= 0:
                    struct_cols.extend(range(cpos, cpos + 4))
            elif leaf.kind in (STR_SEQ, STR_ARR):
                struct_cols.extend(range(cpos, ppos + n))
        mat = gather(buf, offsets[rows], length)
        cols = np.array(sorted(set(struct_cols)), dtype=np.int64)
        same = np.all(mat[:, cols] == mat[0, cols][None, :], axis=1) if len(cols) else np.ones(len(rows), bool)
        if same.all():
            good = rows
        else:
            good = rows[same]
            mat = mat[same]
        for i, (leaf, (cpos, ppos, n)) in enumerate(zip(self.leaves, positions)):
            if leaf.kind == SCALAR:
                col = np.ascontiguousarray(mat[:, ppos:ppos + leaf.size]).view(_NP_DTYPES[leaf.code])[:, 0]
                if leaf.is_bool:
                    col = col != 0
                pieces[i].append((good, col))
            elif leaf.kind in (SEQ, ARR):
                if n:
                    block = np.ascontiguousarray(mat[:, ppos:ppos + n * leaf.size]).view(_NP_DTYPES[leaf.code])
                else:
                    block = np.empty((len(good), 0), dtype=_NP_DTYPES[leaf.code])
                if leaf.is_bool:
                    block = block != 0
                pieces[i].append((good, block))
            else:
                pieces[i].append((good, [values[i]] * len(good)))
        # messages whose strings or counts differ from the template: one by one
        for r in rows[~same]:
            o = int(offsets[r])
            vals, _ = self.walk(buf, o, o + length)
            for i, leaf in enumerate(self.leaves):
                v = vals[i]
                if leaf.kind == SCALAR:
                    v = np.array([v], dtype=bool if leaf.is_bool else _NP_DTYPES[leaf.code])
                elif leaf.kind in (SEQ, ARR):
                    v = np.array(v, dtype=bool if leaf.is_bool else _NP_DTYPES[leaf.code])[None, :]
                else:
                    v = [v]
                pieces[i].append((np.array([r]), v))

    @staticmethod
    def _assemble(leaf: Leaf, parts, n_msgs: int):
        if len(parts) == 1 and len(parts[0][0]) == n_msgs:
            rows, col = parts[0]  # one group holds every message, rows in order
            if leaf.kind in (SCALAR, SEQ, ARR):
                return col if isinstance(col, np.ndarray) else np.asarray(col)
            return list(col)
        if leaf.kind == SCALAR:
            dtype = bool if leaf.is_bool else _NP_DTYPES[leaf.code]
            out = np.empty(n_msgs, dtype=dtype)
            for rows, col in parts:
                out[rows] = col
            return out
        if leaf.kind in (SEQ, ARR):
            dtype = bool if leaf.is_bool else _NP_DTYPES[leaf.code]
            widths = {block.shape[1] for _, block in parts}
            if len(widths) <= 1:
                width = widths.pop() if widths else 0
                out = np.empty((n_msgs, width), dtype=dtype)
                for rows, block in parts:
                    out[rows] = block
                return out
            ragged: list[Any] = [None] * n_msgs
            for rows, block in parts:
                for r, row in zip(rows, block):
                    ragged[int(r)] = row
            return ragged
        out_list: list[Any] = [None] * n_msgs
        for rows, vals in parts:
            for r, v in zip(rows, vals):
                out_list[int(r)] = v
        return out_list


# ---------------------------------------------------------------------------- any type
def _tree_encoder(types: dict[str, list[Field]], type_name: str, access: str):
    env: dict[str, Any] = {"pack": struct.pack, "_get": _get, "ndarray": np.ndarray, "np": np,
                           "Z": b"\x00" * 8, "CdrError": CdrError, "HDR": CDR_LE_HEADER}
    src: list[str] = []
    fname = {name: "enc_" + name.replace("/", "__") for name in types}

    for name, fields in types.items():
        lines = [f"def {fname[name]}(b, m):"]
        for f in fields:
            v = f"v_{f.name}"
            lines.append(f"    {v} = m[{f.name!r}]" if access == "dict" else f"    {v} = _get(m, {f.name!r})")
            ind = "    "
            if f.array is not None:
                lines.append(f"    n = len({v})")
                if f.array < 0:
                    lines.append("    p = (4 - len(b)) % 4")
                    lines.append("    if p: b += Z[:p]")
                    lines.append("    b += pack('<I', n)")
                else:
                    lines.append(f"    if n != {f.array}: raise CdrError("
                                 f"'{name}.{f.name}: expected {f.array} elements, got %d' % n)")
            if f.is_complex:
                target = fname[f.type]
                if f.array is None:
                    lines.append(f"    {target}(b, {v})")
                else:
                    lines.append(f"    for e in {v}: {target}(b, e)")
            elif f.type in STRING_TYPES:
                if f.type == "wstring":
                    raise CdrError(f"{name}.{f.name}: wstring is not supported")
                body = ["p = (4 - len(b)) % 4", "if p: b += Z[:p]", "s = e.encode('utf-8')",
                        "b += pack('<I', len(s) + 1); b += s; b += Z[:1]"]
                if f.array is None:
                    lines.append(f"    e = {v}")
                    lines.extend(ind + x for x in body)
                else:
                    lines.append(f"    for e in {v}:")
                    lines.extend(ind * 2 + x for x in body)
            else:
                code, size = PRIMITIVE_TYPES[f.type]
                conv = "bool" if f.type == "bool" else ("float" if code in "fd" else "int")
                if f.array is None:
                    if size > 1:
                        lines.append(f"    p = (4 - len(b)) % {size}")
                        lines.append("    if p: b += Z[:p]")
                    lines.append(f"    b += pack('<{code}', {conv}({v}))")
                else:
                    lines.append("    if n:")
                    if size > 1:
                        lines.append(f"        p = (4 - len(b)) % {size}")
                        lines.append("        if p: b += Z[:p]")
                    if f.type == "bool":
                        lines.append(f"        b += bytes([1 if x else 0 for x in {v}])")
                    else:
                        dt = _NP_DTYPES[code].str
                        lines.append(f"        if type({v}) is ndarray: b += np.ascontiguousarray({v}, "
                                     f"dtype='{dt}').tobytes()")
                        lines.append(f"        else: b += pack('<%d{code}' % n, *{v})")
        if len(lines) == 1:
            lines.append("    b += Z[:1]")  # an empty message is one uint8 (rosidl's structure_needs_at_least_one_member)
        src.append("\n".join(lines))
    root = fname[short_type_name(type_name)]
    src.append(f"def encode(m):\n    b = bytearray(HDR)\n    {root}(b, m)\n    return bytes(b)")
    exec("\n\n".join(src), env)  # noqa: S102 - generated from the parsed schema only
    return env["encode"]


def compile_encoder(type_name: str, schema_text: str):
    """A CDR encoder for any message type without wstrings (nested sequences included).

    Generated per type: a function per (sub)message appending to one bytearray, aligning
    relative to the end of the 4-byte encapsulation header. Byte-identical to mcap_ros2's
    serializer (the tests check), and much faster for messages with many sub-messages.
    Nested dicts take a subscripting fast path; objects (or a mix) the generic one.
    """
    types = parse_schema_text(type_name, schema_text)
    enc_dict = _tree_encoder(types, type_name, "dict")
    enc_any = _tree_encoder(types, type_name, "generic")

    def safe_encode(msg: Any) -> bytes:
        try:
            if type(msg) is dict:
                try:
                    return enc_dict(msg)
                except (KeyError, TypeError, AttributeError):
                    pass
            return enc_any(msg)
        except (KeyError, AttributeError) as err:
            raise CdrError(f"{type_name}: message lacks field {err}") from None
        except (TypeError, struct.error) as err:
            raise CdrError(f"{type_name}: bad field value: {err}") from None

    return safe_encode
