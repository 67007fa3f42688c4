"""The gRPC messages <-> the pydantic schemas. Both sides go through the schemas' JSON form,
so a gRPC request is validated by exactly the code that validates an HTTP one."""

from __future__ import annotations

import math
from typing import TypeVar

from google.protobuf import json_format, struct_pb2
from google.protobuf.message import DecodeError, Message
from pydantic import BaseModel, ValidationError

from service.core.errors import RequestError, SceneError, describe_validation_error

M = TypeVar("M", bound=BaseModel)
P = TypeVar("P", bound=Message)


def parse_proto(raw: bytes, message: type[P]) -> P:
    """A protobuf message from its wire bytes; RequestError when they are not one (corrupt, or
    a Struct nested deeper than the parser allows)."""
    try:
        return message.FromString(raw)
    except DecodeError as exc:
        raise RequestError(
            f"{len(raw)} bytes that are not a {message.DESCRIPTOR.full_name} ({exc}); a scene "
            "nested over about 30 levels is refused too"
        ) from None


def from_proto(message: Message, model: type[M]) -> M:
    """Validate a protobuf message as the pydantic model of the same name; RequestError names
    the fields that are wrong (SceneError where it is a number of the scene that is NaN or
    infinite, as the same scene over HTTP is refused)."""
    try:
        raw = json_format.MessageToJson(
            message, preserving_proto_field_name=True, always_print_fields_with_no_presence=True
        )
    except json_format.SerializeToJsonError:
        where = next(
            (
                found
                for field, value in message.ListFields()
                if isinstance(value, struct_pb2.Struct)
                and (found := _non_finite_number(value, field.name)) is not None
            ),
            "a number",
        )
        error = SceneError if where.startswith("scene") else RequestError
        raise error(f"{where}: NaN or Infinity, expected a finite number") from None
    try:
        return model.model_validate_json(raw)
    except ValidationError as exc:
        raise RequestError(describe_validation_error(exc)) from exc


def _non_finite_number(value: Message, path: str) -> str | None:
    """Where the first NaN or infinite number inside a Struct lies (`scene.views[0].fx`)."""
    if isinstance(value, struct_pb2.Struct):
        items = ((f"{path}.{k}", v) for k, v in value.fields.items())
    elif isinstance(value, struct_pb2.ListValue):
        items = ((f"{path}[{i}]", v) for i, v in enumerate(value.values))
    else:
        kind = value.WhichOneof("kind")
        if kind == "number_value":
            return None if math.isfinite(value.number_value) else path
        inner = kind in ("struct_value", "list_value")
        return _non_finite_number(getattr(value, kind), path) if inner else None
    for where, inner in items:
        found = _non_finite_number(inner, where)
        if found is not None:
            return found
    return None


def to_proto(value: BaseModel, message: type[P]) -> P:
    """The protobuf message of a pydantic value (fields left None are left unset)."""
    return json_format.ParseDict(value.model_dump(mode="json", exclude_none=True), message())
