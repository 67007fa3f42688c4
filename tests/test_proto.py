"""The proto and the pydantic schemas describe the same messages; the generated code is fresh."""

from __future__ import annotations

import enum
import subprocess
import sys
import types
import typing
from pathlib import Path

import pytest
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from pydantic import BaseModel

from service.api.pb.graspd.v1 import graspd_pb2
from service.api.schemas import (
    DetectRequest,
    DetectResponse,
    FeedbackRequest,
    FeedbackResponse,
    StreamResult,
)

ROOT = Path(__file__).resolve().parent.parent
GENERATED = ["graspd_pb2.py", "graspd_pb2.pyi", "graspd_pb2_grpc.py"]
SCALARS = {
    str: {FieldDescriptor.TYPE_STRING},
    float: {FieldDescriptor.TYPE_DOUBLE},
    int: {FieldDescriptor.TYPE_INT32, FieldDescriptor.TYPE_INT64},
    bool: {FieldDescriptor.TYPE_BOOL},
    bytes: {FieldDescriptor.TYPE_BYTES},
}


def _strip(annotation):
    """The type inside Optional[...] and Annotated[...]; whether None was allowed."""
    optional = False
    while True:
        origin = typing.get_origin(annotation)
        if origin is typing.Annotated:
            annotation = typing.get_args(annotation)[0]
        elif origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
            optional = optional or len(args) < len(typing.get_args(annotation))
            (annotation,) = args
        else:
            return annotation, optional


def _scalar_kind(annotation) -> type:
    if typing.get_origin(annotation) is typing.Literal:
        return type(typing.get_args(annotation)[0])
    if isinstance(annotation, type) and issubclass(annotation, enum.Enum):
        return type(next(iter(annotation)).value)
    return annotation


def _compare(model: type[BaseModel], descriptor: Descriptor, seen: set, problems: list) -> None:
    if model.__name__ in seen:
        return
    seen.add(model.__name__)
    where = f"{model.__name__} / {descriptor.full_name}"
    if model.__name__ != descriptor.name:
        problems.append(f"{where}: names differ")
    proto_fields = {f.name: f for f in descriptor.fields}
    if set(model.model_fields) != set(proto_fields):
        problems.append(
            f"{where}: fields only in pydantic "
            f"{sorted(set(model.model_fields) - set(proto_fields))}, "
            f"only in proto {sorted(set(proto_fields) - set(model.model_fields))}"
        )
    for name, info in model.model_fields.items():
        if name not in proto_fields:
            continue
        field = proto_fields[name]
        annotation, optional = _strip(info.annotation)
        origin = typing.get_origin(annotation)
        is_map = field.message_type is not None and field.message_type.GetOptions().map_entry
        if optional and not field.has_presence:
            problems.append(f"{where}.{name}: optional in pydantic, no presence in proto")
        if origin is list:
            if not field.is_repeated or is_map:
                problems.append(f"{where}.{name}: list in pydantic, not repeated in proto")
                continue
            (item,) = typing.get_args(annotation)
            _compare_value(_strip(item)[0], field, f"{where}.{name}[]", seen, problems)
        elif origin is dict:
            key, value = typing.get_args(annotation)
            value = _strip(value)[0]
            if value is typing.Any:
                if field.message_type is None or field.message_type.full_name != (
                    "google.protobuf.Struct"
                ):
                    problems.append(
                        f"{where}.{name}: a JSON object, expected google.protobuf.Struct"
                    )
                continue
            if not is_map:
                problems.append(f"{where}.{name}: dict in pydantic, not a map in proto")
                continue
            entry = field.message_type.fields_by_name
            if entry["key"].type != FieldDescriptor.TYPE_STRING or key is not str:
                problems.append(f"{where}.{name}: map keys must be strings on both sides")
            _compare_value(value, entry["value"], f"{where}.{name}{{}}", seen, problems)
        else:
            if field.is_repeated:
                problems.append(f"{where}.{name}: repeated in proto, single in pydantic")
            _compare_value(annotation, field, f"{where}.{name}", seen, problems)
    oneofs = [o for o in descriptor.oneofs if not o.name.startswith("_")]
    for oneof in oneofs:
        for f in oneof.fields:
            if not _strip(model.model_fields[f.name].annotation)[1]:
                problems.append(f"{where}.{f.name}: in a oneof, so must be optional in pydantic")


def _compare_value(annotation, field: FieldDescriptor, where: str, seen, problems) -> None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        if field.message_type is None:
            problems.append(f"{where}: a message in pydantic, a scalar in proto")
        else:
            _compare(annotation, field.message_type, seen, problems)
        return
    kind = _scalar_kind(annotation)
    if field.type not in SCALARS.get(kind, set()):
        problems.append(f"{where}: {kind} in pydantic, proto type {field.type}")


@pytest.mark.parametrize(
    "model", [DetectRequest, DetectResponse, StreamResult, FeedbackRequest, FeedbackResponse]
)
def test_proto_and_schemas_agree(model):
    problems: list[str] = []
    _compare(model, graspd_pb2.DESCRIPTOR.message_types_by_name[model.__name__], set(), problems)
    assert not problems, "\n".join(problems)


def test_the_comparison_catches_a_difference():
    from pydantic import create_model

    Wrong = create_model("Vector3", x=(float, ...), y=(str, ...), w=(float, ...))
    problems: list[str] = []
    _compare(Wrong, graspd_pb2.Vector3.DESCRIPTOR, set(), problems)
    assert len(problems) == 2 and "only in pydantic ['w']" in problems[0]


def test_generated_code_is_fresh(tmp_path):
    pytest.importorskip("grpc_tools")
    command = [
        sys.executable, "-m", "grpc_tools.protoc", "-Iservice/api/pb=proto",
        f"--python_out={tmp_path}", f"--pyi_out={tmp_path}", f"--grpc_python_out={tmp_path}",
        "proto/graspd/v1/graspd.proto",
    ]  # fmt: skip
    subprocess.run(command, cwd=ROOT, check=True)
    for name in GENERATED:
        fresh = (tmp_path / "service/api/pb/graspd/v1" / name).read_text()
        assert fresh == (ROOT / "service/api/pb/graspd/v1" / name).read_text(), (
            f"service/api/pb/graspd/v1/{name} is stale: regenerate with `{' '.join(command[1:])}` "
            "and --*_out=."
        )


def test_the_http_json_is_the_protos_json(sample_scene):
    """An HTTP request body is also a valid proto3 JSON DetectRequest (what grpcurl sends), and
    an HTTP response parses as a DetectResponse; both come back unchanged."""
    from google.protobuf import json_format

    from service.api.proto_convert import from_proto
    from service.api.schemas import DetectOptions, Grasp, Pose
    from service.client import load_request

    request = load_request(sample_scene, DetectOptions(top_k=3, frames=["bin"]))
    message = json_format.Parse(request.model_dump_json(), graspd_pb2.DetectRequest())
    assert message.images["view.depth.png"] == request.images["view.depth.png"]
    assert from_proto(message, DetectRequest) == request
    pose = {
        "position": {"x": 0.1, "y": 0, "z": 0.2},
        "orientation": {"x": 0, "y": 1, "z": 0, "w": 0},
    }
    response = DetectResponse(
        request_id="r",
        grasps=[
            Grasp(
                rank=1,
                score=0.5,
                end_effector="gripper",
                poses={"bin": pose},
                angle_index=3,
                angle_rad=1.178,
                width_m=0.03,
                contact_bin=pose["position"],
            )
        ],
        bin={"pose_world": Pose.model_validate(pose), "size_m": [0.6, 0.4, 0.2], "localized": True},
        timings_ms={"total": 1.0},
        scorers={"gripper": {"scorer": "baseline"}},
        warnings=["w"],
        picture_png=b"\x89PNG",
    )
    parsed = json_format.Parse(
        response.model_dump_json(exclude_none=True), graspd_pb2.DetectResponse()
    )
    assert from_proto(parsed, DetectResponse) == response
