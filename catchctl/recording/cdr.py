"""CDR encoders of the shipped message types, compiled from their ``.msg`` definitions.

rosbags serialises a message *object*; the recorder would first build one from keyword
fields (:class:`catchctl.recording.schemas.MessageFactory`) and then have rosbags walk it,
some 5 µs a message for ~12 000 messages a press. :func:`encoder` instead generates, once
per type, a Python function that packs the fields straight from a mapping into CDR
bytes: the recorder's header (its stamp and :data:`~schemas.FRAME_ID`) is inlined, so
every field up to the first string or sequence has an offset known when the code is
generated, and each run of such fields is one ``struct`` call with the padding built in.

The bytes are rosbags' own: the alignment rules are the ones its CDR generator applies
(``rosbags.serde.cdr``: pad before a field only where the previous field leaves less
alignment than the next needs, a sequence's elements aligned only when it is not empty,
a nested message assumed 8-aligned at its start), and ``tests/test_recording_cdr.py``
checks the output byte for byte against ``Typestore.serialize_cdr`` on random messages
of every shipped type. Fields take the defaults and conversions of ``MessageFactory``
(NaN, 0, False, "", empty); the encoder does not validate: the recorder falls back to
``MessageFactory`` and rosbags when it raises, or when the caller gives its own header.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping
from functools import cache
from typing import Any

import numpy as np

from catchctl.recording import schemas

__all__ = ["Encoder", "encoder"]

Encoder = Callable[[Mapping[str, Any], int, int], bytes]
"""``encode(fields, sec, nanosec)``: the CDR bytes (encapsulation header included) of a
message whose header is the recorder's, stamped ``sec``, ``nanosec``."""

_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4  # rosbags.interfaces.Nodetype
_SIZE = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "int64": 8,
    "uint64": 8,
    "float32": 4,
    "float64": 8,
}
_FORMAT = {
    "bool": "?",
    "byte": "B",
    "char": "B",
    "int8": "b",
    "uint8": "B",
    "int16": "h",
    "uint16": "H",
    "int32": "i",
    "uint32": "I",
    "int64": "q",
    "uint64": "Q",
    "float32": "f",
    "float64": "d",
}
_CONVERT = {"bool": "bool", "float32": "float", "float64": "float"}  # the rest: int
_DEFAULT = {"bool": "False", "float32": "_NAN", "float64": "_NAN"}  # the rest: 0
_CDR_LE = b"\x00\x01\x00\x00"
_PACKER = {f: f"_S_{'bool' if f == '?' else f}" for f in set(_FORMAT.values())}


class _Unsupported(Exception):
    """A type this generator does not compile (the recorder uses rosbags for it)."""


def _fields(typename: str) -> list[tuple[str, tuple[int, Any]]]:
    return [(n, (int(t), s)) for n, (t, s) in schemas._fielddefs(typename)[1]]


def _align(desc: tuple[int, Any]) -> int:
    """Alignment a field needs before it (rosbags.serde.utils.align)."""
    kind, spec = desc
    if kind == _BASE:
        return 4 if spec[0] == "string" else _SIZE[spec[0]]
    if kind == _NAME:
        return _align(_fields(spec)[0][1])
    if kind == _ARRAY:
        return _align((int(spec[0][0]), spec[0][1]))
    return 4


def _align_after(desc: tuple[int, Any]) -> int:
    """Alignment a field leaves after it (rosbags.serde.utils.align_after)."""
    kind, spec = desc
    if kind == _BASE:
        return 1 if spec[0] == "string" else _SIZE[spec[0]]
    if kind == _NAME:
        return _align_after(_fields(spec)[-1][1])
    if kind == _ARRAY:
        return _align_after((int(spec[0][0]), spec[0][1]))
    return min(4, _align_after((int(spec[0][0]), spec[0][1])))


class _Code:
    """The generated function's lines, with a pending run of packed scalars.

    ``pos`` is the payload offset (after the 4-byte encapsulation header), modulo 8 is
    enough, when it is known while generating, else None (after a string or a sequence:
    padding is then computed from ``len(b)`` at run time, and an 8-byte one makes the
    offset known again).
    """

    def __init__(self) -> None:
        self.lines: list[str] = []
        self.consts: dict[str, Any] = {}
        self.pos: int | None = 0
        self._fmt = ""
        self._args: list[str] = []
        self._indent = 1

    def const(self, value: Any) -> str:
        name = f"_c{len(self.consts)}"
        self.consts[name] = value
        return name

    def emit(self, line: str) -> None:
        self.flush()
        self.lines.append("    " * self._indent + line)

    def flush(self) -> None:
        if not self._fmt:
            return
        packer = self.const(struct.Struct("<" + self._fmt))
        fmt, args = self._fmt, self._args
        self._fmt, self._args = "", []
        if args:
            self.emit(f"b += {packer}.pack({', '.join(args)})")
        else:
            self.emit(f"b += {self.const(bytes(struct.calcsize('<' + fmt)))}")

    def pad(self, a: int) -> None:
        """Align the payload offset to ``a`` (rosbags' ``pos = (pos + a - 1) & -a``)."""
        if a <= 1:
            return
        if self.pos is not None:
            n = -self.pos % a
            self._fmt += "x" * n
            self.pos += n
        else:
            # payload offset = len(b) - 4, and 4 is a multiple of every a but 8
            off = "(4 - len(b))" if a == 8 else "-len(b)"
            self.emit(f"b += _ZEROS[{off} & {a - 1}]")
            if a == 8:  # the offset is known modulo 8 again: the next fields pack as one
                self.pos = 0

    def scalar(self, fmt: str, size: int, expr: str) -> None:
        if self.pos is None:
            self.emit(f"b += {_PACKER[fmt]}.pack({expr})")
        else:
            self._fmt += fmt
            self._args.append(expr)
            self.pos += size

    def raw(self, line: str) -> None:
        """A line that writes a variable number of bytes."""
        self.emit(line)
        self.pos = None

    def block(self, header: str) -> None:
        self.emit(header)
        self._indent += 1

    def end_block(self) -> None:
        self.flush()
        self._indent -= 1


def _value(src: str, name: str, default: str, convert: str) -> str:
    return f"{convert}({src}.get({name!r}, {default}))"


def _message(code: _Code, typename: str, src: str, depth: int, header: bool) -> None:
    """Generate the fields of ``typename`` read from the mapping expression ``src``."""
    aligned = 8  # rosbags assumes a message starts 8-aligned
    fields = _fields(typename)
    for i, (name, desc) in enumerate(fields):
        kind, spec = desc
        if header and depth == 0 and name == "header" and spec == "std_msgs/msg/Header":
            _recorder_header(code)
            aligned = 1
        elif kind == _NAME:
            sub = f"_m{depth}_{i}"
            code.emit(f"{sub} = {src}.get({name!r}, _EMPTY)")
            _message(code, spec, sub, depth + 1, header=False)
            aligned = _align_after(desc)
        elif kind == _BASE:
            aligned = _base(code, spec[0], _value_expr(src, name, spec[0]))
        elif kind == _ARRAY:
            aligned = _array(code, (int(spec[0][0]), spec[0][1]), spec[1], src, name)
        else:
            _sequence(code, (int(spec[0][0]), spec[0][1]), src, name, depth, i)
            aligned = min(4, _sequence_after(spec))
        if i + 1 < len(fields) and aligned < (nxt := _align(fields[i + 1][1])):
            code.pad(nxt)
            aligned = nxt


def _value_expr(src: str, name: str, typ: str) -> str:
    if typ == "string":
        return _value(src, name, '""', "str")
    return _value(src, name, _DEFAULT.get(typ, "0"), _CONVERT.get(typ, "int"))


def _recorder_header(code: _Code) -> None:
    """std_msgs/Header as the recorder stamps it: (sec, nanosec) and FRAME_ID."""
    frame = schemas.FRAME_ID.encode()
    code.scalar("i", 4, "sec")
    code.scalar("I", 4, "nanosec")
    code.scalar("I", 4, str(len(frame) + 1))
    code.scalar(f"{len(frame) + 1}s", len(frame) + 1, code.const(frame))


def _base(code: _Code, typ: str, expr: str) -> int:
    """One scalar or string field; returns the alignment it leaves."""
    if typ == "string":
        code.flush()
        code.raw(f"_s = {expr}.encode(); b += _S_I.pack(len(_s) + 1); b += _s; b += b'\\x00'")
        return 1
    code.scalar(_FORMAT[typ], _SIZE[typ], expr)
    return _SIZE[typ]


def _array(code: _Code, inner: tuple[int, Any], n: int, src: str, name: str) -> int:
    """A fixed-size array of numbers (NaN- or 0-filled when missing)."""
    kind, spec = inner
    if kind != _BASE or spec[0] == "string":
        raise _Unsupported(f"array of {spec}")
    typ = spec[0]
    dtype = np.dtype(schemas._NUMPY_TYPES[typ]).newbyteorder("<")
    fill = code.const(np.full(n, np.nan if dtype.kind == "f" else 0, dtype=dtype).tobytes())
    dt = code.const(dtype)
    code.flush()
    pos = code.pos
    code.emit(f"_v = {src}.get({name!r})")
    code.emit(f"b += {fill} if _v is None else _array_bytes(_v, {dt}, {n})")
    code.pos = None if pos is None else pos + n * _SIZE[typ]
    return _SIZE[typ]


def _sequence_after(spec: Any) -> int:
    return _align_after((int(spec[0][0]), spec[0][1]))


def _sequence(code: _Code, inner: tuple[int, Any], src: str, name: str, depth: int, i: int):
    """A variable-length sequence: its count, then numbers as bytes or messages in a loop."""
    kind, spec = inner
    v = f"_q{depth}_{i}"
    code.emit(f"{v} = {src}.get({name!r}, ())")
    if kind == _BASE and spec[0] != "string":
        typ = spec[0]
        dtype = code.const(np.dtype(schemas._NUMPY_TYPES[typ]).newbyteorder("<"))
        code.emit(f"{v} = _seq_bytes({v}, {dtype})")
        code.scalar("I", 4, f"len({v}) // {_SIZE[typ]}")
        if 4 < _SIZE[typ]:  # rosbags aligns the elements only if there are any
            code.flush()
            code.raw(f"if {v}: b += _ZEROS[(4 - len(b)) & 7]")
        code.raw(f"b += {v}")
    elif kind == _NAME:
        code.scalar("I", 4, f"len({v})")
        code.flush()
        code.pos = None
        code.block(f"for _e{depth}_{i} in {v}:")
        code.pad(_align(inner))
        _message(code, spec, f"_e{depth}_{i}", depth + 1, header=False)
        code.end_block()
        code.pos = None
    else:
        raise _Unsupported(f"sequence of {spec}")


def _array_bytes(value: Any, dtype: np.dtype, n: int) -> bytes:
    arr = np.asarray(value, dtype=dtype)
    if arr.shape != (n,):
        raise ValueError(f"expected {n} values, got shape {arr.shape}")
    return arr.tobytes()


def _seq_bytes(value: Any, dtype: np.dtype) -> bytes:
    return np.ascontiguousarray(value, dtype=dtype).reshape(-1).tobytes()


_GLOBALS: dict[str, Any] = {
    "_NAN": float("nan"),
    "_EMPTY": {},
    "_ZEROS": [bytes(n) for n in range(8)],
    "_S_I": struct.Struct("<I"),
    "_array_bytes": _array_bytes,
    "_seq_bytes": _seq_bytes,
    **{name: struct.Struct("<" + f) for f, name in _PACKER.items()},
}


@cache
def encoder(typename: str) -> Encoder | None:
    """The compiled encoder of a shipped type with a ``std_msgs/Header header``, or None
    for a type it does not cover (the recorder then uses rosbags)."""
    if not any(n == "header" and d == (_NAME, "std_msgs/msg/Header") for n, d in _fields(typename)):
        return None
    code = _Code()
    try:
        _message(code, typename, "m", 0, header=True)
    except _Unsupported:
        return None
    code.flush()
    source = "def encode(m, sec, nanosec):\n    b = bytearray(_CDR)\n"
    source += "\n".join(code.lines) + "\n    return bytes(b)\n"
    namespace = {**_GLOBALS, **code.consts, "_CDR": _CDR_LE}
    exec(compile(source, f"<cdr encoder {typename}>", "exec"), namespace)
    fn = namespace["encode"]
    fn.source = source  # for reading the generated code when debugging
    return fn
