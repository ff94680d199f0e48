"""Columnar loading of the rig's flat messages from a bag: many messages at once into numpy.

Messages of equal length whose strings and sequence counts equal the first one's share its
byte layout (one :meth:`exo_rig.codec.FlatType.walk` tells where each field sits), so each
numeric field is a strided view of an N x L byte matrix; messages that differ (other names,
an empty array, another frame_id of the same length) get their own walk (speed: docs/BAGS.md).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from exo_rig.codec import BOOL, BOOLS, DOUBLES, HEADER, STRING, U8, FlatType

from .bag_mcap import gather

__all__ = ["columns"]

_NUMERIC = {DOUBLES: np.dtype("<f8"), BOOLS: np.dtype("u1")}


def columns(ft: FlatType, buf, offsets: np.ndarray, lengths: np.ndarray) -> dict[str, Any]:
    """Decode the messages ``buf[offsets[i]:offsets[i] + lengths[i]]`` (int64) of type ``ft``.

    Returns {column: values}: ``stamp_ns`` (int64) and ``frame_id`` (list of str) for the
    header; a float64[] field -> (N, n) array when every message has n elements, else a
    list of 1-D arrays; bool[] -> bool arrays likewise; uint8 -> (N,) uint8; bool -> (N,)
    bool; string -> list of str; string[] -> list of tuples. Raises CdrError.
    """
    n_msgs = len(offsets)
    pieces: list[list[tuple[np.ndarray, Any]]] = [[] for _ in ft.fields]
    frame_ids: list[tuple[np.ndarray, list]] = []
    for length in np.unique(lengths):
        _group(ft, buf, offsets, np.nonzero(lengths == length)[0], int(length), pieces, frame_ids)
    out = {"stamp_ns" if kind == HEADER else name: _assemble(kind, pieces[i], n_msgs)
           for i, (name, kind) in enumerate(ft.fields)}
    if any(kind == HEADER for _, kind in ft.fields):
        out["frame_id"] = _assemble(STRING, frame_ids, n_msgs)
    return out


def _group(ft: FlatType, buf, offsets, rows, length, pieces, frame_ids) -> None:
    o0 = int(offsets[rows[0]])
    values, places = ft.walk(buf, o0, o0 + length)
    # the bytes the layout fixes, and the encapsulation header's kind bytes
    cols = np.unique(np.array([0, 1, *(i for a, b, _, _ in places for i in range(a, b))], np.int64))
    mat = gather(buf, offsets[rows], length)
    same = np.all(mat[:, cols] == mat[0, cols][None, :], axis=1)
    _take(ft, values, places, mat[same], rows[same], pieces, frame_ids)
    for r, row in zip(rows[~same], mat[~same]):   # other strings or counts: one by one
        o = int(offsets[r])
        _take(ft, *ft.walk(buf, o, o + length), row[None, :], np.array([r]), pieces, frame_ids)


def _take(ft: FlatType, values, places, mat, good, pieces, frame_ids) -> None:
    """The fields of the messages ``mat`` (rows ``good``), all laid out as ``places``."""
    for i, ((_, kind), (_, _, at, n)) in enumerate(zip(ft.fields, places)):
        if kind == HEADER:
            sec = np.ascontiguousarray(mat[:, at:at + 4]).view("<i4")[:, 0].astype(np.int64)
            nsec = np.ascontiguousarray(mat[:, at + 4:at + 8]).view("<u4")[:, 0].astype(np.int64)
            pieces[i].append((good, sec * 1_000_000_000 + nsec))
            frame_ids.append((good, [values[i][1]] * len(good)))
        elif kind in (DOUBLES, BOOLS):
            size = 8 if kind == DOUBLES else 1
            block = np.ascontiguousarray(mat[:, at:at + n * size]).view(_NUMERIC[kind])
            pieces[i].append((good, block != 0 if kind == BOOLS else block))
        elif kind in (U8, BOOL):
            col = mat[:, at].copy()
            pieces[i].append((good, col != 0 if kind == BOOL else col))
        else:   # STRING / STRINGS: the same in every message of the group
            pieces[i].append((good, [values[i]] * len(good)))


def _assemble(kind: str, parts, n_msgs: int):
    if len(parts) == 1 and len(parts[0][0]) == n_msgs:
        return parts[0][1]   # one group holds every message, in order
    if kind in (HEADER, U8, BOOL, DOUBLES, BOOLS):
        widths = {col.shape[1:] for _, col in parts}   # () for a column of scalars
        if len(widths) <= 1:
            shape = widths.pop() if widths else ((0,) if kind in (DOUBLES, BOOLS) else ())
            dtype = {HEADER: np.int64, U8: np.uint8, DOUBLES: np.float64}.get(kind, bool)
            out = np.empty((n_msgs, *shape), dtype=dtype)
            for rows, col in parts:
                out[rows] = col
            return out
    # strings, and arrays whose length changes between messages: a list, one row per message
    out_list: list[Any] = [None] * n_msgs
    for rows, vals in parts:
        for r, v in zip(rows, vals):
            out_list[int(r)] = v
    return out_list
