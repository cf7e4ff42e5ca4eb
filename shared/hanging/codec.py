"""msgpack <-> schema dataclasses, inside one envelope; strict decoding.

Wire format: a msgpack array ``[schema_version, type_name, source, seq, stamp_ns, body]``
where ``body`` maps field names to values. Numpy arrays are msgpack ext type 1 holding
``[dtype, shape, raw bytes]`` (C order). Decoding checks everything - msgpack validity, the
schema version, the message type, every field's type, array dtype/shape/length, payload size -
and raises one error type, ``DecodeError``, whose ``reason`` says which kind of bad payload it
was. Decoded arrays are read-only views of the payload (zero-copy); copy before writing.
"""

from __future__ import annotations

import dataclasses
import time
import types
import typing
from dataclasses import dataclass
from functools import lru_cache

import msgpack
import numpy as np

from .schema import MESSAGE_TYPES, SCHEMA_VERSION

ARRAY_EXT = 1
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
ALLOWED_DTYPES = frozenset(
    np.dtype(t).str for t in ("u1", "i1", "u2", "i2", "u4", "i4", "i8", "f4", "f8", "?")
)


class DecodeError(ValueError):
    """A payload that is not a valid hanging message. ``reason`` is a short category."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True, slots=True)
class Envelope:
    schema_version: int
    type_name: str
    source: str
    seq: int
    stamp_ns: int
    body: object


# --- encoding ---------------------------------------------------------------------------

def _to_wire(value):
    if dataclasses.is_dataclass(value):
        return {f.name: _to_wire(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        if arr.dtype.str not in ALLOWED_DTYPES:
            raise TypeError(f"array dtype {arr.dtype} cannot travel on the bus")
        return msgpack.ExtType(
            ARRAY_EXT, msgpack.packb([arr.dtype.str, list(arr.shape), arr.data], use_bin_type=True)
        )
    if isinstance(value, (tuple, list)):
        return [_to_wire(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def encode(message, source: str = "", seq: int = 0, stamp_ns: int | None = None) -> bytes:
    type_name = type(message).__name__
    if MESSAGE_TYPES.get(type_name) is not type(message):
        raise TypeError(f"{type_name} is not a registered wire type (hanging.schema)")
    stamp = time.time_ns() if stamp_ns is None else stamp_ns
    return msgpack.packb(
        [SCHEMA_VERSION, type_name, source, seq, stamp, _to_wire(message)], use_bin_type=True
    )


# --- decoding ---------------------------------------------------------------------------

def _ext_hook(code: int, data: bytes):
    if code != ARRAY_EXT:
        raise DecodeError("bad_array", f"unknown msgpack ext type {code}")
    try:
        dtype, shape, raw = msgpack.unpackb(data, raw=False)
    except Exception as exc:  # noqa: BLE001 - any unpack failure is a bad array
        raise DecodeError("bad_array", f"array header unreadable ({exc})") from None
    if not isinstance(dtype, str) or dtype not in ALLOWED_DTYPES:
        raise DecodeError("bad_array", f"dtype {dtype!r} not allowed")
    if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise DecodeError("bad_array", f"shape {shape!r} invalid")
    if not isinstance(raw, bytes):
        raise DecodeError("bad_array", "array data is not bytes")
    dt = np.dtype(dtype)
    expected = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
    if expected != len(raw):
        raise DecodeError("bad_array", f"shape {shape} {dtype} needs {expected} bytes, got {len(raw)}")
    return np.frombuffer(raw, dtype=dt).reshape(shape)


def _fail(path: str, expected: str, value) -> typing.NoReturn:
    raise DecodeError("bad_field", f"{path}: expected {expected}, got {type(value).__name__}")


@lru_cache(maxsize=None)
def _hints(cls: type) -> tuple[tuple[str, object, bool], ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        out.append((f.name, hints[f.name], has_default))
    return tuple(out)


def _from_wire(tp, value, path: str):
    origin = typing.get_origin(tp)
    if tp is typing.Any:
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(path, "a number", value)
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(path, "an integer", value)
        return value
    if tp in (str, bool):
        if type(value) is not tp:
            _fail(path, tp.__name__, value)
        return value
    if tp is np.ndarray:
        if not isinstance(value, np.ndarray):
            _fail(path, "an array", value)
        return value
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _from_wire(inner[0], value, path)
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list):
            _fail(path, "a list", value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_from_wire(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise DecodeError("bad_field", f"{path}: expected {len(args)} items, got {len(value)}")
        return tuple(_from_wire(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            _fail(path, f"a {tp.__name__} map", value)
        kwargs = {}
        known = set()
        for name, hint, has_default in _hints(tp):
            known.add(name)
            if name in value:
                kwargs[name] = _from_wire(hint, value[name], f"{path}.{name}")
            elif not has_default:
                raise DecodeError("bad_field", f"{path}.{name}: missing")
        extra = set(value) - known
        if extra:
            raise DecodeError("bad_field", f"{path}: unknown fields {sorted(map(str, extra))}")
        return tp(**kwargs)
    raise DecodeError("bad_field", f"{path}: unsupported type {tp!r}")


def decode_envelope(payload: bytes, expected: type | None = None,
                    max_bytes: int = MAX_PAYLOAD_BYTES) -> Envelope:
    if len(payload) > max_bytes:
        raise DecodeError("too_large", f"{len(payload)} bytes > limit {max_bytes}")
    try:
        raw = msgpack.unpackb(payload, raw=False, ext_hook=_ext_hook, strict_map_key=True)
    except DecodeError:
        raise
    except Exception as exc:  # noqa: BLE001 - every unpack failure is "not msgpack"
        raise DecodeError("not_msgpack", str(exc) or type(exc).__name__) from None
    if not isinstance(raw, list) or len(raw) != 6:
        raise DecodeError("not_envelope", "payload is not a 6-item envelope")
    version, type_name, source, seq, stamp_ns, body = raw
    if version != SCHEMA_VERSION:
        raise DecodeError("schema_version", f"got {version!r}, this build speaks {SCHEMA_VERSION}")
    if not isinstance(type_name, str) or type_name not in MESSAGE_TYPES:
        raise DecodeError("wrong_type", f"unknown message type {type_name!r}")
    cls = MESSAGE_TYPES[type_name]
    if expected is not None and cls is not expected:
        raise DecodeError("wrong_type", f"expected {expected.__name__}, got {type_name}")
    if not isinstance(source, str) or not isinstance(seq, int) or not isinstance(stamp_ns, int):
        raise DecodeError("not_envelope", "envelope header fields have wrong types")
    try:
        message = _from_wire(cls, body, type_name)
    except DecodeError:
        raise
    except (TypeError, ValueError) as exc:
        raise DecodeError("bad_field", f"{type_name}: {exc}") from None
    return Envelope(version, type_name, source, seq, stamp_ns, message)


def decode(payload: bytes, expected: type | None = None):
    """Decode a payload to its message; raise DecodeError on any kind of bad input."""
    return decode_envelope(payload, expected).body
