"""A TensorFlow frozen graph cut down to the part OpenCV's ``dnn`` importer can run.

A TensorFlow Object Detection API export (``frozen_inference_graph.pb``) wraps its
network in a preprocessor (a ``while`` loop resizing each image) and a postprocessor
(anchor generation, box decoding, NMS) that ``cv2.dnn`` cannot import. `subgraph` keeps
only the nodes the requested outputs need, starting from a new float ``Placeholder``
that stands for the preprocessor's output, so the network's raw predictions come out of
``cv2.dnn`` and the rest is done in numpy (`stare.vision.tracking.ssd`).

The graph is edited at the protobuf wire level (a ``GraphDef`` is a list of ``NodeDef``
messages, field 1; a node's name is its field 1, op field 2, inputs field 3), so no
TensorFlow or protobuf package is needed: the nodes kept are copied byte for byte.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Node:
    """One ``NodeDef``: its name, op, inputs (as written: ``^name`` control inputs,
    ``name:1`` outputs) and its serialised bytes."""

    name: str
    op: str
    inputs: tuple[str, ...]
    raw: bytes


def _varint(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(data):
            raise ValueError("truncated protobuf: a varint runs past the end")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, pos
        shift += 7


def _fields(data: bytes):
    """(field number, wire type, value) of a message: ints for varints, bytes otherwise."""
    pos = 0
    while pos < len(data):
        key, pos = _varint(data, pos)
        number, kind = key >> 3, key & 7
        if kind == 0:
            value, pos = _varint(data, pos)
        elif kind == 2:
            size, pos = _varint(data, pos)
            if pos + size > len(data):
                raise ValueError("truncated protobuf: a field runs past the end")
            value, pos = data[pos:pos + size], pos + size
        elif kind in (1, 5):
            width = 8 if kind == 1 else 4
            value, pos = data[pos:pos + width], pos + width
        else:
            raise ValueError(f"not a protobuf message (wire type {kind})")
        yield number, kind, value


def _encode_varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    return _encode_varint(number << 3 | 2) + _encode_varint(len(payload)) + payload


def read_graph(data: bytes) -> tuple[list[Node], bytes]:
    """The nodes of a serialised ``GraphDef`` and its other fields (versions, library),
    serialised as they were."""
    nodes: list[Node] = []
    rest = bytearray()
    for number, kind, value in _fields(data):
        if number == 1 and kind == 2:
            name = op = ""
            inputs: list[str] = []
            for n, k, v in _fields(value):
                if k != 2:
                    continue
                if n == 1:
                    name = v.decode()
                elif n == 2:
                    op = v.decode()
                elif n == 3:
                    inputs.append(v.decode())
            nodes.append(Node(name, op, tuple(inputs), value))
        elif kind == 2:
            rest += _field(number, value)
    if not nodes:
        raise ValueError("not a TensorFlow GraphDef: no node in it")
    return nodes, bytes(rest)


def placeholder(name: str) -> bytes:
    """A float ``Placeholder`` node named ``name``, serialised (attr ``dtype``: DT_FLOAT)."""
    dtype = _field(1, b"dtype") + _field(2, _encode_varint(6 << 3) + _encode_varint(1))
    return _field(1, name.encode()) + _field(2, b"Placeholder") + _field(5, dtype)


def subgraph(data: bytes, outputs, input_node: str) -> bytes:
    """A serialised ``GraphDef`` with only what ``outputs`` (node names) need, with the
    node ``input_node`` replaced by a float ``Placeholder`` of the same name (its own
    inputs, the preprocessor, are dropped)."""
    nodes, rest = read_graph(data)
    by_name = {n.name: n for n in nodes}
    missing = [o for o in [*outputs, input_node] if o not in by_name]
    if missing:
        raise ValueError(f"the graph has no node {missing[0]!r}: not the network expected")
    keep: set[str] = set()
    todo = list(outputs)
    while todo:
        name = todo.pop()
        if name in keep:
            continue
        keep.add(name)
        if name == input_node:
            continue
        for ref in by_name[name].inputs:
            todo.append(ref.lstrip("^").split(":")[0])
    if input_node not in keep:
        raise ValueError(f"the outputs do not depend on {input_node!r}")
    out = bytearray()
    for n in nodes:  # in the graph's own order, which is topological for a frozen export
        if n.name == input_node:
            out += _field(1, placeholder(n.name))
        elif n.name in keep:
            out += _field(1, n.raw)
    return bytes(out + rest)
