"""The compiled CDR encoders (recording/cdr.py) write rosbags' bytes, type for type.

The reference is rosbags' own serialiser (``Typestore.serialize_cdr``) on the message
``MessageFactory`` builds from the same fields, i.e. what the recorder wrote before.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from catchctl.recording import cdr, schemas

HEADED = sorted(
    t
    for t in schemas.MSG_TYPES
    if any(n == "header" and s == "std_msgs/msg/Header" for n, (_, s) in schemas._fielddefs(t)[1])
)


def _reference(typename: str, fields: dict, sec: int, nanosec: int) -> bytes:
    store = schemas.typestore()
    types = store.types
    header = types["std_msgs/msg/Header"](
        types["builtin_interfaces/msg/Time"](sec, nanosec), schemas.FRAME_ID
    )
    msg = schemas.message_factory(typename).build(fields, header)
    return bytes(store.serialize_cdr(msg, typename, little_endian=True))


def _random_value(rng: np.random.Generator, typename: str, desc, depth: int = 0):
    kind, spec = int(desc[0]), desc[1]
    if kind == 1:
        typ = spec[0]
        if typ == "string":
            return "".join(rng.choice(list("abcxyz_")) for _ in range(int(rng.integers(0, 12))))
        if typ == "bool":
            return bool(rng.integers(0, 2))
        if typ.startswith("float"):
            return float(rng.normal() * 10.0 ** rng.integers(-3, 4))
        bits = int(typ.removeprefix("u").removeprefix("int")) if "int" in typ else 8
        hi = 2 ** (bits - 1) if not typ.startswith("u") else 2**bits
        lo = 0 if typ.startswith("u") or typ in ("byte", "char") else -hi
        return int(rng.integers(lo, hi, dtype=np.uint64 if typ == "uint64" else np.int64))
    if kind == 2:
        return _random_fields(rng, spec, depth + 1)
    inner = (int(spec[0][0]), spec[0][1])
    n = spec[1] if kind == 3 else int(rng.integers(0, 6))
    if inner[0] == 1 and inner[1][0] != "string":
        dtype = schemas._NUMPY_TYPES[inner[1][0]]
        vals = [_random_value(rng, typename, inner, depth) for _ in range(n)]
        return np.asarray(vals, dtype=dtype)
    return [_random_value(rng, typename, inner, depth) for _ in range(n)]


def _random_fields(rng: np.random.Generator, typename: str, depth: int = 0) -> dict:
    out = {}
    for name, desc in schemas._fielddefs(typename)[1]:
        if depth == 0 and name == "header":
            continue
        if rng.random() < 0.2:  # left out: the default
            continue
        out[name] = _random_value(rng, typename, desc, depth)
    return out


@pytest.mark.parametrize("typename", HEADED)
def test_encoder_writes_rosbags_bytes(typename):
    rng = np.random.default_rng(schemas.MSG_TYPES.index(typename))
    encode = cdr.encoder(typename)
    assert encode is not None
    for _ in range(60):
        fields = _random_fields(rng, typename)
        sec, nanosec = int(rng.integers(0, 2**31 - 1)), int(rng.integers(0, 10**9))
        assert encode(fields, sec, nanosec) == _reference(typename, fields, sec, nanosec)


@pytest.mark.parametrize("typename", HEADED)
def test_an_empty_message_is_all_defaults(typename):
    assert cdr.encoder(typename)({}, 7, 9) == _reference(typename, {}, 7, 9)


def test_every_topic_type_is_compiled():
    for typename in set(schemas.TOPICS.values()):
        assert cdr.encoder(typename) is not None, typename


def test_sequence_alignment_of_empty_and_full_float64_lists():
    """ControllerState's float64[] after a string: padding only when it has elements
    (rosbags' rule), the field after it aligned either way."""
    t = "catchctl_msgs/msg/ControllerState"
    for mode in ("", "p", "press", "calibrate", "approach!"):
        for state in ([], [1.0], [1.0, 2.0, 3.0]):
            f = {"mode": mode, "admittance_state": state, "boundary_value": math.pi}
            assert cdr.encoder(t)(f, 1, 2) == _reference(t, f, 1, 2)


def test_wrong_length_fixed_array_raises():
    with pytest.raises(ValueError):
        cdr.encoder("catchctl_msgs/msg/FieldSnapshot")({"spacing": [1.0, 2.0]}, 0, 0)
