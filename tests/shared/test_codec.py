import dataclasses
import hashlib

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hanging import codec, schema

from .examples import FRAME, TRIPLE, examples


def _equal(a, b):
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(_equal(getattr(a, f.name), getattr(b, f.name))
                                          for f in dataclasses.fields(a))
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(_equal, a, b))
    return a == b


def test_every_registered_type_has_an_example():
    assert set(examples()) == set(schema.MESSAGE_TYPES)


@pytest.mark.parametrize("name", sorted(schema.MESSAGE_TYPES))
def test_round_trip(name):
    msg = examples()[name]
    out = codec.decode(codec.encode(msg, "test", 1, 0), type(msg))
    assert _equal(msg, out)


# Golden digests pin the wire format: a change here is a protocol change (bump SCHEMA_VERSION).
GOLDEN = {
    "Triple": "ec9e1349",
    "Frame": "8bd0a5d9",  # gripper_pose added (session 26; read from older senders as None)
}


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_golden_bytes(name):
    payload = codec.encode(examples()[name], "golden", 1, 0)
    assert hashlib.sha256(payload).hexdigest()[:8] == GOLDEN[name]


def test_arrays_keep_dtype_and_shape():
    out = codec.decode(codec.encode(FRAME))
    assert out.depth.dtype == np.float32 and out.depth.shape == (3, 4)
    assert out.rgb.dtype == np.uint8 and out.rgb.shape == (3, 4, 3)


def _reason(payload, expected=None):
    with pytest.raises(codec.DecodeError) as info:
        codec.decode(payload, expected)
    return info.value.reason


def test_bad_payloads_raise_one_error_type_with_a_reason():
    good = codec.encode(TRIPLE)
    assert _reason(b"\xc1garbage") == "not_msgpack"
    assert _reason(msgpack.packb({"a": 1})) == "not_envelope"
    assert _reason(msgpack.packb([99, "Triple", "", 0, 0, {}])) == "schema_version"
    assert _reason(msgpack.packb([1, "Nope", "", 0, 0, {}])) == "wrong_type"
    assert _reason(good, schema.Frame) == "wrong_type"
    assert _reason(msgpack.packb([1, "Triple", "", 0, 0, {"predicate": 3, "subject": "a"}])) == "bad_field"
    assert _reason(msgpack.packb([1, "Triple", "", 0, 0, {"subject": "a"}])) == "bad_field"
    assert _reason(good[:-3]) == "not_msgpack"
    with pytest.raises(codec.DecodeError) as info:
        codec.decode_envelope(good, max_bytes=10)
    assert info.value.reason == "too_large"


def test_truncated_array_is_refused():
    payload = codec.encode(FRAME)
    raw = msgpack.unpackb(payload, raw=False)
    ext = raw[5]["depth"]
    dtype, shape, data = msgpack.unpackb(ext.data)
    raw[5]["depth"] = msgpack.ExtType(1, msgpack.packb([dtype, shape, data[:-4]]))
    assert _reason(msgpack.packb(raw)) == "bad_array"


def test_unregistered_type_cannot_be_encoded():
    @dataclasses.dataclass(frozen=True)
    class Rogue:
        x: int = 1
    with pytest.raises(TypeError):
        codec.encode(Rogue())


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=256))
def test_random_bytes_never_escape_as_other_errors(data):
    try:
        codec.decode(data)
    except codec.DecodeError:
        pass


@settings(max_examples=300, deadline=None)
@given(st.integers(min_value=0), st.integers(min_value=0, max_value=255))
def test_single_byte_mutations_never_escape(pos_seed, value):
    payload = bytearray(codec.encode(examples()["TripleBatch"]))
    payload[pos_seed % len(payload)] = value
    try:
        codec.decode(bytes(payload))
    except codec.DecodeError:
        pass
