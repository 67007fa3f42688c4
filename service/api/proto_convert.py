"""The gRPC messages <-> the pydantic schemas. Both sides go through the schemas' JSON form,
so a gRPC request is validated by exactly the code that validates an HTTP one."""

from __future__ import annotations

from typing import TypeVar

from google.protobuf import json_format
from google.protobuf.message import Message
from pydantic import BaseModel, ValidationError

from service.core.errors import RequestError, describe_validation_error

M = TypeVar("M", bound=BaseModel)
P = TypeVar("P", bound=Message)


def from_proto(message: Message, model: type[M]) -> M:
    """Validate a protobuf message as the pydantic model of the same name; RequestError names
    the fields that are wrong."""
    raw = json_format.MessageToJson(
        message, preserving_proto_field_name=True, always_print_fields_with_no_presence=True
    )
    try:
        return model.model_validate_json(raw)
    except ValidationError as exc:
        raise RequestError(describe_validation_error(exc)) from exc


def to_proto(value: BaseModel, message: type[P]) -> P:
    """The protobuf message of a pydantic value (fields left None are left unset)."""
    return json_format.ParseDict(value.model_dump(mode="json", exclude_none=True), message())
