"""Controller commands from dicts: the JSON API's shape (``docs/service.md``, the canonical
proto3 JSON mapping: ``{"characterId": 0, "play": {"clip": "Walk"}}``) or the proto field
names (``{"character_id": 0, "play": {"clip": "Walk"}}``), read by
``google.protobuf.json_format.ParseDict``. Enums are their names (``"EASING_SMOOTHSTEP"``) or
numbers; 64-bit ids may be numbers or strings.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from google.protobuf import json_format
from google.protobuf.descriptor import Descriptor, FieldDescriptor

from rigstream.v1 import control_pb2

#: What :func:`command` reads: a ``Command`` message or a dict of one.
CommandLike = control_pb2.Command | Mapping[str, Any]


def command(c: CommandLike) -> control_pb2.Command:
    """A ``Command`` message from a message (returned as is) or a dict of one.

    A key the message does not have raises ``ValueError`` naming the key, where it is and the
    valid keys; a bad value (an unknown enum name, two operations in one command) raises
    ``ValueError`` with the protobuf parser's reason.
    """
    return _parse(c, "command")


def commands(cs: CommandLike | Iterable[CommandLike]) -> list[control_pb2.Command]:
    """``Command`` messages from one command or a list of them (each as :func:`command`; an
    error names the command by its index, ``commands[2].play``)."""
    if isinstance(cs, control_pb2.Command | Mapping):
        cs = [cs]
    return [_parse(c, f"commands[{i}]") for i, c in enumerate(cs)]


def _parse(c: CommandLike, path: str) -> control_pb2.Command:
    """:func:`command`, with ``path`` naming the command in errors."""
    if isinstance(c, control_pb2.Command):
        return c
    if not isinstance(c, Mapping):
        raise TypeError(f"{path}: a dict or a rigstream.v1.Command, not {type(c).__name__}")
    _check_keys(c, control_pb2.Command.DESCRIPTOR, path)
    try:
        return json_format.ParseDict(c, control_pb2.Command())
    except json_format.ParseError as e:
        raise ValueError(f"{path}: {e}") from None


def _key_names(f: FieldDescriptor) -> str:
    """A field as its JSON name, with the proto name after it where the two differ."""
    return f.json_name if f.json_name == f.name else f"{f.json_name} ({f.name})"


def _check_keys(d: Mapping[str, Any], desc: Descriptor, path: str) -> None:
    """Raises ``ValueError`` for the first key, at any depth, that names no field of the
    message (``ParseDict`` would too, in its own words; this one names the valid keys in
    both spellings)."""
    by_key: dict[str, FieldDescriptor] = {}
    for f in desc.fields:
        by_key[f.json_name] = f
        by_key[f.name] = f
    for k, v in d.items():
        f = by_key.get(k)
        if f is None:
            valid = ", ".join(_key_names(f) for f in desc.fields)
            raise ValueError(f"{path}: unknown key {k!r} for a {desc.name}; valid keys: {valid}")
        sub = f.message_type
        if sub is None or sub.GetOptions().map_entry or sub.full_name.startswith("google."):
            continue
        if f.is_repeated and isinstance(v, list | tuple):
            for i, item in enumerate(v):
                if isinstance(item, Mapping):
                    _check_keys(item, sub, f"{path}.{k}[{i}]")
        elif isinstance(v, Mapping):
            _check_keys(v, sub, f"{path}.{k}")
