from google.protobuf import struct_pb2 as _struct_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class DetectRequest(_message.Message):
    __slots__ = ("request_id", "scene", "images", "options", "cell")
    class ImagesEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: bytes
        def __init__(self, key: _Optional[str] = ..., value: _Optional[bytes] = ...) -> None: ...
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    SCENE_FIELD_NUMBER: _ClassVar[int]
    IMAGES_FIELD_NUMBER: _ClassVar[int]
    OPTIONS_FIELD_NUMBER: _ClassVar[int]
    CELL_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    scene: _struct_pb2.Struct
    images: _containers.ScalarMap[str, bytes]
    options: DetectOptions
    cell: str
    def __init__(self, request_id: _Optional[str] = ..., scene: _Optional[_Union[_struct_pb2.Struct, _Mapping]] = ..., images: _Optional[_Mapping[str, bytes]] = ..., options: _Optional[_Union[DetectOptions, _Mapping]] = ..., cell: _Optional[str] = ...) -> None: ...

class DetectOptions(_message.Message):
    __slots__ = ("end_effectors", "top_k", "min_distance_m", "frames", "bin_size", "bin_pose", "picture", "camera_view", "avoid")
    END_EFFECTORS_FIELD_NUMBER: _ClassVar[int]
    TOP_K_FIELD_NUMBER: _ClassVar[int]
    MIN_DISTANCE_M_FIELD_NUMBER: _ClassVar[int]
    FRAMES_FIELD_NUMBER: _ClassVar[int]
    BIN_SIZE_FIELD_NUMBER: _ClassVar[int]
    BIN_POSE_FIELD_NUMBER: _ClassVar[int]
    PICTURE_FIELD_NUMBER: _ClassVar[int]
    CAMERA_VIEW_FIELD_NUMBER: _ClassVar[int]
    AVOID_FIELD_NUMBER: _ClassVar[int]
    end_effectors: _containers.RepeatedScalarFieldContainer[str]
    top_k: int
    min_distance_m: float
    frames: _containers.RepeatedScalarFieldContainer[str]
    bin_size: BinSize
    bin_pose: Pose
    picture: bool
    camera_view: int
    avoid: _containers.RepeatedCompositeFieldContainer[AvoidRegion]
    def __init__(self, end_effectors: _Optional[_Iterable[str]] = ..., top_k: _Optional[int] = ..., min_distance_m: _Optional[float] = ..., frames: _Optional[_Iterable[str]] = ..., bin_size: _Optional[_Union[BinSize, _Mapping]] = ..., bin_pose: _Optional[_Union[Pose, _Mapping]] = ..., picture: _Optional[bool] = ..., camera_view: _Optional[int] = ..., avoid: _Optional[_Iterable[_Union[AvoidRegion, _Mapping]]] = ...) -> None: ...

class AvoidRegion(_message.Message):
    __slots__ = ("position_world", "radius_m", "end_effectors")
    POSITION_WORLD_FIELD_NUMBER: _ClassVar[int]
    RADIUS_M_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTORS_FIELD_NUMBER: _ClassVar[int]
    position_world: Vector3
    radius_m: float
    end_effectors: _containers.RepeatedScalarFieldContainer[str]
    def __init__(self, position_world: _Optional[_Union[Vector3, _Mapping]] = ..., radius_m: _Optional[float] = ..., end_effectors: _Optional[_Iterable[str]] = ...) -> None: ...

class BinSize(_message.Message):
    __slots__ = ("length_m", "width_m", "height_m")
    LENGTH_M_FIELD_NUMBER: _ClassVar[int]
    WIDTH_M_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_M_FIELD_NUMBER: _ClassVar[int]
    length_m: float
    width_m: float
    height_m: float
    def __init__(self, length_m: _Optional[float] = ..., width_m: _Optional[float] = ..., height_m: _Optional[float] = ...) -> None: ...

class Vector3(_message.Message):
    __slots__ = ("x", "y", "z")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ...) -> None: ...

class Quaternion(_message.Message):
    __slots__ = ("x", "y", "z", "w")
    X_FIELD_NUMBER: _ClassVar[int]
    Y_FIELD_NUMBER: _ClassVar[int]
    Z_FIELD_NUMBER: _ClassVar[int]
    W_FIELD_NUMBER: _ClassVar[int]
    x: float
    y: float
    z: float
    w: float
    def __init__(self, x: _Optional[float] = ..., y: _Optional[float] = ..., z: _Optional[float] = ..., w: _Optional[float] = ...) -> None: ...

class Pose(_message.Message):
    __slots__ = ("position", "orientation")
    POSITION_FIELD_NUMBER: _ClassVar[int]
    ORIENTATION_FIELD_NUMBER: _ClassVar[int]
    position: Vector3
    orientation: Quaternion
    def __init__(self, position: _Optional[_Union[Vector3, _Mapping]] = ..., orientation: _Optional[_Union[Quaternion, _Mapping]] = ...) -> None: ...

class Poses(_message.Message):
    __slots__ = ("bin", "camera", "world")
    BIN_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    WORLD_FIELD_NUMBER: _ClassVar[int]
    bin: Pose
    camera: Pose
    world: Pose
    def __init__(self, bin: _Optional[_Union[Pose, _Mapping]] = ..., camera: _Optional[_Union[Pose, _Mapping]] = ..., world: _Optional[_Union[Pose, _Mapping]] = ...) -> None: ...

class Grasp(_message.Message):
    __slots__ = ("rank", "score", "end_effector", "poses", "angle_index", "angle_rad", "width_m", "contact_bin", "pick_rate")
    RANK_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_FIELD_NUMBER: _ClassVar[int]
    POSES_FIELD_NUMBER: _ClassVar[int]
    ANGLE_INDEX_FIELD_NUMBER: _ClassVar[int]
    ANGLE_RAD_FIELD_NUMBER: _ClassVar[int]
    WIDTH_M_FIELD_NUMBER: _ClassVar[int]
    CONTACT_BIN_FIELD_NUMBER: _ClassVar[int]
    PICK_RATE_FIELD_NUMBER: _ClassVar[int]
    rank: int
    score: float
    end_effector: str
    poses: Poses
    angle_index: int
    angle_rad: float
    width_m: float
    contact_bin: Vector3
    pick_rate: PickRate
    def __init__(self, rank: _Optional[int] = ..., score: _Optional[float] = ..., end_effector: _Optional[str] = ..., poses: _Optional[_Union[Poses, _Mapping]] = ..., angle_index: _Optional[int] = ..., angle_rad: _Optional[float] = ..., width_m: _Optional[float] = ..., contact_bin: _Optional[_Union[Vector3, _Mapping]] = ..., pick_rate: _Optional[_Union[PickRate, _Mapping]] = ...) -> None: ...

class PickRate(_message.Message):
    __slots__ = ("rate", "low", "high", "grasps")
    RATE_FIELD_NUMBER: _ClassVar[int]
    LOW_FIELD_NUMBER: _ClassVar[int]
    HIGH_FIELD_NUMBER: _ClassVar[int]
    GRASPS_FIELD_NUMBER: _ClassVar[int]
    rate: float
    low: float
    high: float
    grasps: int
    def __init__(self, rate: _Optional[float] = ..., low: _Optional[float] = ..., high: _Optional[float] = ..., grasps: _Optional[int] = ...) -> None: ...

class BinInfo(_message.Message):
    __slots__ = ("pose_world", "size_m", "localized", "fit_quality", "part_quality", "confidence", "suspect")
    class PartQualityEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    POSE_WORLD_FIELD_NUMBER: _ClassVar[int]
    SIZE_M_FIELD_NUMBER: _ClassVar[int]
    LOCALIZED_FIELD_NUMBER: _ClassVar[int]
    FIT_QUALITY_FIELD_NUMBER: _ClassVar[int]
    PART_QUALITY_FIELD_NUMBER: _ClassVar[int]
    CONFIDENCE_FIELD_NUMBER: _ClassVar[int]
    SUSPECT_FIELD_NUMBER: _ClassVar[int]
    pose_world: Pose
    size_m: _containers.RepeatedScalarFieldContainer[float]
    localized: bool
    fit_quality: float
    part_quality: _containers.ScalarMap[str, float]
    confidence: float
    suspect: bool
    def __init__(self, pose_world: _Optional[_Union[Pose, _Mapping]] = ..., size_m: _Optional[_Iterable[float]] = ..., localized: _Optional[bool] = ..., fit_quality: _Optional[float] = ..., part_quality: _Optional[_Mapping[str, float]] = ..., confidence: _Optional[float] = ..., suspect: _Optional[bool] = ...) -> None: ...

class ScorerInfo(_message.Message):
    __slots__ = ("scorer", "model", "version", "calibration")
    SCORER_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    VERSION_FIELD_NUMBER: _ClassVar[int]
    CALIBRATION_FIELD_NUMBER: _ClassVar[int]
    scorer: str
    model: str
    version: str
    calibration: str
    def __init__(self, scorer: _Optional[str] = ..., model: _Optional[str] = ..., version: _Optional[str] = ..., calibration: _Optional[str] = ...) -> None: ...

class DetectResponse(_message.Message):
    __slots__ = ("request_id", "grasps", "bin", "timings_ms", "scorers", "warnings", "picture_png")
    class TimingsMsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    class ScorersEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: ScorerInfo
        def __init__(self, key: _Optional[str] = ..., value: _Optional[_Union[ScorerInfo, _Mapping]] = ...) -> None: ...
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    GRASPS_FIELD_NUMBER: _ClassVar[int]
    BIN_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_MS_FIELD_NUMBER: _ClassVar[int]
    SCORERS_FIELD_NUMBER: _ClassVar[int]
    WARNINGS_FIELD_NUMBER: _ClassVar[int]
    PICTURE_PNG_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    grasps: _containers.RepeatedCompositeFieldContainer[Grasp]
    bin: BinInfo
    timings_ms: _containers.ScalarMap[str, float]
    scorers: _containers.MessageMap[str, ScorerInfo]
    warnings: _containers.RepeatedScalarFieldContainer[str]
    picture_png: bytes
    def __init__(self, request_id: _Optional[str] = ..., grasps: _Optional[_Iterable[_Union[Grasp, _Mapping]]] = ..., bin: _Optional[_Union[BinInfo, _Mapping]] = ..., timings_ms: _Optional[_Mapping[str, float]] = ..., scorers: _Optional[_Mapping[str, ScorerInfo]] = ..., warnings: _Optional[_Iterable[str]] = ..., picture_png: _Optional[bytes] = ...) -> None: ...

class Error(_message.Message):
    __slots__ = ("kind", "message")
    KIND_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    kind: str
    message: str
    def __init__(self, kind: _Optional[str] = ..., message: _Optional[str] = ...) -> None: ...

class StreamResult(_message.Message):
    __slots__ = ("request_id", "result", "error")
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    RESULT_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    result: DetectResponse
    error: Error
    def __init__(self, request_id: _Optional[str] = ..., result: _Optional[_Union[DetectResponse, _Mapping]] = ..., error: _Optional[_Union[Error, _Mapping]] = ...) -> None: ...

class FeedbackRequest(_message.Message):
    __slots__ = ("request_id", "rank", "outcome", "note")
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    RANK_FIELD_NUMBER: _ClassVar[int]
    OUTCOME_FIELD_NUMBER: _ClassVar[int]
    NOTE_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    rank: int
    outcome: str
    note: str
    def __init__(self, request_id: _Optional[str] = ..., rank: _Optional[int] = ..., outcome: _Optional[str] = ..., note: _Optional[str] = ...) -> None: ...

class FeedbackResponse(_message.Message):
    __slots__ = ("request_id", "rank", "outcome", "end_effector", "cell", "replaced", "scorer")
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    RANK_FIELD_NUMBER: _ClassVar[int]
    OUTCOME_FIELD_NUMBER: _ClassVar[int]
    END_EFFECTOR_FIELD_NUMBER: _ClassVar[int]
    CELL_FIELD_NUMBER: _ClassVar[int]
    REPLACED_FIELD_NUMBER: _ClassVar[int]
    SCORER_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    rank: int
    outcome: str
    end_effector: str
    cell: str
    replaced: bool
    scorer: ScorerInfo
    def __init__(self, request_id: _Optional[str] = ..., rank: _Optional[int] = ..., outcome: _Optional[str] = ..., end_effector: _Optional[str] = ..., cell: _Optional[str] = ..., replaced: _Optional[bool] = ..., scorer: _Optional[_Union[ScorerInfo, _Mapping]] = ...) -> None: ...
