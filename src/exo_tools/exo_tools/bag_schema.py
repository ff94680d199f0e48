"""Message definitions from the ament index, as rosbag2 puts them into a bag.

Pure Python (no rclpy). Finds `share/<pkg>/msg/<Type>.msg` and the type hash
(`share/<pkg>/msg/<Type>.json`, key "type_hashes") under the prefixes of
AMENT_PREFIX_PATH, falling back to sys.prefix (the venv is an ament prefix here).

The schema text is what rosbag2 (Jazzy) writes: the type's .msg file, then each
dependency once, depth first (dependencies of one file in sorted order, as rosbag2's
std::set), each preceded by a line of 80 '=' and `MSG: pkg/Type`.

It also parses `ros2msg` schema text (the root definition and its `MSG:` sections)
into field lists, which `bag_cdr` compiles into fast encoders and decoders.
"""
from __future__ import annotations

import functools
import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "SchemaError", "Field", "normalize_type_name", "short_type_name", "ament_prefixes",
    "find_interface_file", "message_definition", "type_hash", "parse_schema_text",
    "PRIMITIVE_TYPES",
]

DELIMITER = "=" * 80

# primitive type -> (struct code, size); strings are handled apart
PRIMITIVE_TYPES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1), "byte": ("B", 1), "char": ("B", 1), "octet": ("B", 1),
    "int8": ("b", 1), "uint8": ("B", 1), "int16": ("h", 2), "uint16": ("H", 2),
    "int32": ("i", 4), "uint32": ("I", 4), "int64": ("q", 8), "uint64": ("Q", 8),
    "float32": ("f", 4), "float64": ("d", 8),
}
STRING_TYPES = ("string", "wstring")


class SchemaError(Exception):
    """A message type that cannot be found or a definition that cannot be parsed."""


def normalize_type_name(type_name: str) -> str:
    """`pkg/Type` or `pkg/msg/Type` -> `pkg/msg/Type`."""
    parts = type_name.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and all(parts):
        return type_name.strip()
    raise SchemaError(f"not a ROS message type name: {type_name!r} (expected pkg/msg/Type)")


def short_type_name(type_name: str) -> str:
    """`pkg/msg/Type` -> `pkg/Type` (the form of `MSG:` lines and .msg field types)."""
    parts = normalize_type_name(type_name).split("/")
    return f"{parts[0]}/{parts[2]}"


def ament_prefixes() -> list[Path]:
    """The ament prefixes searched: AMENT_PREFIX_PATH in order, then sys.prefix."""
    out: list[Path] = []
    for item in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if item and Path(item) not in out:
            out.append(Path(item))
    if Path(sys.prefix) not in out:
        out.append(Path(sys.prefix))
    return out


def _package_share(package: str) -> list[Path]:
    """Share directories of `package`: those with the ament index marker first."""
    marked, unmarked = [], []
    for prefix in ament_prefixes():
        share = prefix / "share" / package
        if (prefix / "share" / "ament_index" / "resource_index" / "packages" / package).exists():
            marked.append(share)
        elif share.is_dir():
            unmarked.append(share)
    return marked + unmarked


def find_interface_file(type_name: str, ext: str = ".msg") -> Path:
    """Path of `share/<pkg>/msg/<Type><ext>` for a message type; SchemaError if none."""
    pkg, _, name = normalize_type_name(type_name).split("/")
    for share in _package_share(pkg):
        candidate = share / "msg" / f"{name}{ext}"
        if candidate.is_file():
            return candidate
    raise SchemaError(
        f"message type {type_name!r}: no msg/{name}{ext} for package {pkg!r} under the ament "
        f"prefixes {[str(p) for p in ament_prefixes()]} (is the package installed and "
        f"AMENT_PREFIX_PATH set?)")


_FIELD_LINE = re.compile(r"^\s*([A-Za-z0-9_/]+)(<=\d+)?(\[[^\]]*\])?\s+([A-Za-z][A-Za-z0-9_]*)\s*(=)?")


def _strip_comment(line: str) -> str:
    # a '#' inside a quoted string default is rare in msg files; constants are skipped anyway
    idx = line.find("#")
    return line if idx < 0 else line[:idx]


def _dependencies(text: str, package: str) -> list[str]:
    """Complex field types of one .msg text, as `pkg/Type`, sorted (rosbag2 keeps a std::set)."""
    deps = set()
    for raw in text.splitlines():
        m = _FIELD_LINE.match(_strip_comment(raw))
        if not m:
            continue
        base = m.group(1)
        if base in PRIMITIVE_TYPES or base in STRING_TYPES:
            continue
        deps.add(_resolve(base, package))
    return sorted(deps)


def _resolve(base: str, package: str) -> str:
    """A field type as written in a .msg file -> `pkg/Type`."""
    parts = base.split("/")
    if len(parts) == 1:
        return "std_msgs/Header" if base == "Header" else f"{package}/{base}"
    if len(parts) == 2:
        return base
    if len(parts) == 3:
        return f"{parts[0]}/{parts[2]}"
    raise SchemaError(f"cannot resolve field type {base!r}")


@functools.lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The full `ros2msg` schema text of a message type, as rosbag2 (Jazzy) writes it."""
    root = normalize_type_name(type_name)
    seen: set[str] = set()

    def text_of(short: str) -> str:
        try:
            return find_interface_file(short).read_text(encoding="utf-8")
        except OSError as err:  # pragma: no cover - unreadable file
            raise SchemaError(f"cannot read the definition of {short}: {err}") from err

    def append(short: str, depth: int) -> str:
        if depth > 50:
            raise SchemaError(f"definition of {root} nests too deeply")
        text = text_of(short)
        out = text
        for dep in _dependencies(text, short.split("/")[0]):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + "\n" + "MSG: " + dep + "\n" + append(dep, depth + 1)
        return out

    return append(short_type_name(root), 0)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type hash of a message type from its .json, or "" if there is none."""
    full = normalize_type_name(type_name)
    try:
        path = find_interface_file(full, ".json")
    except SchemaError:
        return ""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""


@dataclass(frozen=True)
class Field:
    """One field of a message definition.

    type: a primitive name, "string"/"wstring", or a complex type as `pkg/Type`.
    array: None (scalar), -1 (unbounded or bounded sequence) or N (fixed array of N).
    """
    name: str
    type: str
    array: int | None = None
    bound: int | None = None           # sequence bound ([<=N]); None = unbounded

    @property
    def is_complex(self) -> bool:
        return self.type not in PRIMITIVE_TYPES and self.type not in STRING_TYPES


def _parse_fields(text: str, package: str) -> list[Field]:
    fields = []
    for raw in text.splitlines():
        line = _strip_comment(raw).strip()
        if not line:
            continue
        m = _FIELD_LINE.match(line)
        if not m:
            raise SchemaError(f"cannot parse definition line {raw!r}")
        if m.group(5):  # constant
            continue
        base, arr, name = m.group(1), m.group(3), m.group(4)
        typ = base if (base in PRIMITIVE_TYPES or base in STRING_TYPES) else _resolve(base, package)
        array = bound = None
        if arr is not None:
            inner = arr[1:-1].strip()
            if inner == "":
                array = -1
            elif inner.startswith("<="):
                array, bound = -1, int(inner[2:])
            else:
                array = int(inner)
        fields.append(Field(name=name, type=typ, array=array, bound=bound))
    return fields


def parse_schema_text(type_name: str, text: str) -> dict[str, list[Field]]:
    """Parse `ros2msg` schema text into {`pkg/Type`: [Field, ...]} for the root and its `MSG:` parts."""
    root = short_type_name(type_name)
    sections: list[tuple[str, list[str]]] = [(root, [])]
    for line in text.splitlines():
        if line.strip() == DELIMITER:
            sections.append(("", []))
            continue
        name, lines = sections[-1]
        if name == "" and line.startswith("MSG:"):
            sections[-1] = (short_type_name(line[4:].strip()), lines)
            continue
        lines.append(line)
    out: dict[str, list[Field]] = {}
    for name, lines in sections:
        if not name:
            raise SchemaError(f"schema of {type_name}: a section after '====' has no 'MSG:' line")
        out[name] = _parse_fields("\n".join(lines), name.split("/")[0])
    for name, fields in out.items():
        for f in fields:
            if f.is_complex and f.type not in out:
                raise SchemaError(f"schema of {type_name}: {name}.{f.name} uses {f.type}, "
                                  f"which the schema does not define")
    return out
