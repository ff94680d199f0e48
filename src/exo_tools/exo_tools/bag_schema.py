"""Message definitions from the ament index, as rosbag2 (Jazzy) puts them into a bag (no rclpy;
the schema text: docs/BAGS.md, Layout; the venv is an ament prefix here). rosbags' typestore,
registered from that text, encodes any type, computes RIHS01 type hashes and checks that a
bag's schema is one of the rig's flat types (docs/BAGS.md, One codec).
"""
from __future__ import annotations

import functools
import os
import re
import sys
from pathlib import Path

__all__ = [
    "SchemaError", "normalize_type_name", "ament_prefixes", "find_interface_file",
    "message_definition", "type_hash", "typestore", "flat_kinds", "encoder",
]

DELIMITER = "=" * 80

_NUMPY_TYPES = {"bool": "?", "byte": "u1", "char": "u1", "octet": "u1", "int8": "i1",
                "uint8": "u1", "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4",
                "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8"}
_BUILTIN_TYPES = frozenset((*_NUMPY_TYPES, "string", "wstring"))


class SchemaError(Exception):
    """A message type that cannot be found or a definition that cannot be parsed."""


def normalize_type_name(type_name: str) -> str:
    """`pkg/Type` or `pkg/msg/Type` -> `pkg/msg/Type`."""
    parts = type_name.strip().split("/")
    if len(parts) in (2, 3) and all(parts):
        return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else type_name.strip()
    raise SchemaError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")


def ament_prefixes() -> list[Path]:
    """The ament prefixes searched: AMENT_PREFIX_PATH in order, then sys.prefix."""
    listed = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    return list(dict.fromkeys([*listed, Path(sys.prefix)]))


def find_interface_file(type_name: str, ext: str = ".msg") -> Path:
    """Path of `share/<pkg>/msg/<Type><ext>` for a message type, from the prefixes whose ament
    index lists the package first; SchemaError if none."""
    pkg, _, name = normalize_type_name(type_name).split("/")
    index = Path("share", "ament_index", "resource_index", "packages", pkg)
    for prefix in sorted(ament_prefixes(), key=lambda p: not (p / index).exists()):   # stable sort
        candidate = prefix / "share" / pkg / "msg" / f"{name}{ext}"
        if candidate.is_file():
            return candidate
    raise SchemaError(
        f"message type {type_name!r}: no msg/{name}{ext} for package {pkg!r} under the ament "
        f"prefixes {[str(p) for p in ament_prefixes()]} (is the package installed and "
        f"AMENT_PREFIX_PATH set?)")


_FIELD_LINE = re.compile(r"^\s*([A-Za-z0-9_/]+)(<=\d+)?(\[[^\]]*\])?\s+([A-Za-z][A-Za-z0-9_]*)\s*(=)?")


def _dependencies(text: str, package: str) -> list[str]:
    """Complex field types of one .msg text, as `pkg/Type`, sorted (rosbag2 keeps a std::set)."""
    # (a '#' in a string constant: the line is a constant, skipped anyway)
    fields = (_FIELD_LINE.match(line.split("#", 1)[0]) for line in text.splitlines())
    return sorted({_resolve(m.group(1), package) for m in fields
                   if m and m.group(1) not in _BUILTIN_TYPES})


def _resolve(base: str, package: str) -> str:
    """A field type as written in a .msg file -> `pkg/Type`."""
    parts = base.split("/")
    if len(parts) == 1:
        return "std_msgs/Header" if base == "Header" else f"{package}/{base}"
    if len(parts) in (2, 3):
        return f"{parts[0]}/{parts[-1]}"
    raise SchemaError(f"cannot resolve field type {base!r}")


@functools.cache
def message_definition(type_name: str) -> str:
    """The full `ros2msg` schema text of a message type, as rosbag2 (Jazzy) writes it."""
    seen: set[str] = set()   # each dependency once: the recursion ends

    def append(short: str) -> str:
        try:
            out = text = find_interface_file(short).read_text(encoding="utf-8")
        except OSError as err:  # pragma: no cover - unreadable file
            raise SchemaError(f"cannot read the definition of {short}: {err}") from err
        for dep in _dependencies(text, short.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + "\n" + "MSG: " + dep + "\n" + append(dep)
        return out

    return append(normalize_type_name(type_name))


# ---------------------------------------------------------------------------- typestore
@functools.lru_cache(maxsize=64)
def typestore(type_name: str, definition: str | None = None):
    """A rosbags Typestore holding ``type_name`` (and its dependencies) registered from
    ``definition`` (``ros2msg`` schema text; default :func:`message_definition`)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from rosbags.typesys.base import TypesysError

    full = normalize_type_name(type_name)
    text = message_definition(full) if definition is None else definition
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(get_types_from_msg(text, full))
    except TypesysError as err:
        raise SchemaError(f"cannot parse the definition of {full}: {err}") from None
    return store


@functools.cache
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of an installed message type ("" if it is not installed)."""
    full = normalize_type_name(type_name)
    try:
        return typestore(full).hash_rihs01(full)
    except SchemaError:
        return ""


def flat_kinds(type_name: str, definition: str) -> tuple[tuple[str, str], ...] | None:
    """The fields (name, exo_rig.codec kind) of a definition if it is a flat type, else None
    (checked against exo_rig.codec.FLAT_TYPES before the codec's layout is trusted)."""
    from rosbags.interfaces import Nodetype

    from exo_rig import codec

    full = normalize_type_name(type_name)
    store = typestore(full, definition)
    scalars = {"string": codec.STRING, "uint8": codec.U8, "bool": codec.BOOL}
    sequences = {"string": codec.STRINGS, "float64": codec.DOUBLES, "bool": codec.BOOLS}
    out = []
    for name, (node, detail) in store.fielddefs[full][1]:
        kind = None
        if node == Nodetype.NAME and detail == "std_msgs/msg/Header":
            kind = codec.HEADER
        elif node == Nodetype.BASE:
            kind = scalars.get(detail[0])
        elif node == Nodetype.SEQUENCE and detail[0][0] == Nodetype.BASE and not detail[1]:
            kind = sequences.get(detail[0][1][0])
        if kind is None:
            return None
        out.append((name, kind))
    return tuple(out)


def encoder(type_name: str, definition: str | None = None):
    """A CDR encoder (message -> bytes) for any type, through rosbags' typestore: the message
    (nested dicts or objects with the fields as attributes) becomes the typestore's classes."""
    import numpy as np
    from rosbags.interfaces import Nodetype

    full = normalize_type_name(type_name)
    store = typestore(full, definition)

    def value(node, detail, v):
        if node == Nodetype.BASE:
            return v
        if node == Nodetype.NAME:
            return message(detail, v)
        (sub, subdetail), _length = detail
        if sub == Nodetype.BASE and subdetail[0] in _NUMPY_TYPES:
            return np.asarray(v, dtype=_NUMPY_TYPES[subdetail[0]])
        return [value(sub, subdetail, x) for x in v]

    def message(typ, v):
        fields = store.fielddefs[typ][1]
        get = v.__getitem__ if isinstance(v, dict) else v.__getattribute__
        return store.types[typ](**{name: value(node, detail, get(name))
                                   for name, (node, detail) in fields})

    def encode(msg) -> bytes:
        return bytes(store.serialize_cdr(message(full, msg), full))

    return encode
