"""Message decoders for the generic read path, behind mcap's ``DecoderFactory`` seam.

:func:`fresh_factories` returns a *new* set of factories for each file: the official ROS 2 and
protobuf factories cache generated types by schema id only, so one set shared across files
decodes the wrong type when ids collide (measured: nav2's ``/amcl_pose``, schema id 3, read after a
talker's ``String``, also id 3, raised ``UnicodeDecodeError``). mcap ships no JSON factory; ours,
:class:`JsonDecoderFactory`, decodes ``json`` messages (with a ``jsonschema`` schema or none).

:func:`flatten` turns a decoded message (ROS 2 object, protobuf message, JSON dict) into one flat
row: nested fields joined with dots (``pose.position.x``), arrays kept as lists (list columns),
arrays of messages as lists of dicts (list of struct columns), bytes kept as bytes.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from mcap.decoder import DecoderFactory
from mcap.records import Schema

__all__ = ["JsonDecoderFactory", "fresh_factories", "find_decoder", "flatten", "to_plain"]


class JsonDecoderFactory(DecoderFactory):
    """Decodes ``json`` messages; the schema (``jsonschema`` or none) is not needed to decode."""

    def decoder_for(self, message_encoding: str, schema: Schema | None) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        if schema is not None and schema.encoding not in ("jsonschema", ""):
            return None
        return _decode_json


def _decode_json(data: bytes) -> Any:
    return json.loads(data)


def fresh_factories() -> list[DecoderFactory]:
    """A new set of decoder factories (ROS 2 cdr, protobuf, JSON) — one set per file."""
    from mcap_protobuf.decoder import DecoderFactory as ProtobufFactory
    from mcap_ros2.decoder import DecoderFactory as Ros2Factory

    return [Ros2Factory(), ProtobufFactory(), JsonDecoderFactory()]


def find_decoder(factories: list[DecoderFactory], message_encoding: str,
                 schema: Schema | None) -> Callable[[bytes], Any]:
    """The first factory's decoder for this channel; raises ``LookupError`` saying why not."""
    errors = []
    for factory in factories:
        try:
            decoder = factory.decoder_for(message_encoding, schema)
        except Exception as exc:  # a schema the factory claims but cannot parse
            errors.append(f"{type(exc).__name__}: {exc}")
            continue
        if decoder is not None:
            return decoder
    sch = f"schema {schema.name!r} ({schema.encoding or 'no encoding'})" if schema is not None else "no schema"
    if errors:
        raise LookupError(f"cannot parse {sch} for message encoding {message_encoding!r}: {errors[0]}")
    raise LookupError(f"no decoder for message encoding {message_encoding!r} with {sch}")


def _is_protobuf(obj: Any) -> bool:
    return hasattr(obj, "DESCRIPTOR") and hasattr(obj, "ListFields")


def to_plain(obj: Any) -> Any:
    """A decoded value as plain Python: dicts for messages, lists for arrays."""
    if _is_protobuf(obj):  # before __slots__: protobuf classes have an empty one
        return {fd.name: to_plain(getattr(obj, fd.name)) for fd in obj.DESCRIPTOR.fields}
    if hasattr(obj, "__slots__") and not isinstance(obj, (bytes, str)) and type(obj).__module__ != "builtins":
        return {k: to_plain(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, dict):
        return {str(k): to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)) or (hasattr(obj, "__iter__") and hasattr(obj, "__len__")
                                          and not isinstance(obj, (str, bytes, bytearray, memoryview))):
        return [to_plain(v) for v in obj]
    if isinstance(obj, (bytearray, memoryview)):
        return bytes(obj)
    return obj


def flatten(obj: Any, prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """One flat row from a decoded message (see the module docstring)."""
    if out is None:
        out = {}
    plain = to_plain(obj)
    if not isinstance(plain, dict):
        out[prefix or "value"] = plain
        return out
    for key, value in plain.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and value:
            flatten(value, name + ".", out)
        else:
            out[name] = value
    return out
