"""Messages at the service's boundaries, as validated pydantic models."""

from __future__ import annotations

import base64
import math
import typing
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainSerializer,
    WithJsonSchema,
    field_validator,
    model_validator,
)

from service.core.errors import ErrorKind

Base64 = Annotated[
    bytes,
    PlainSerializer(lambda b: base64.b64encode(b).decode("ascii"), when_used="json"),
    WithJsonSchema({"type": "string", "format": "byte"}),
]
"""Raw bytes in Python; standard base64 in JSON (URL-safe accepted on input)."""

DEFAULT_TOP_K = 5
"""Grasps returned per end effector when a request does not say."""
DEFAULT_MIN_DISTANCE_M = 0.02
"""Least distance between two returned grasps of one end effector when a request does not say:
a cup's diameter, so the robot gets distinct picks rather than one spot five times."""
DEFAULT_AVOID_RADIUS_M = 0.03
"""Radius of an avoid region when a request does not say: about the size of a small part, since
a pick that failed at a point (a pinned part, a face that does not seal) mostly fails beside it
too."""
MAX_AVOID_REGIONS = 64
"""Avoid regions one request may carry: a bin's worth of failed attempts, and a bound on the
work they add."""

EndEffector = Literal["suction", "gripper"]
Frame = Literal["bin", "camera", "world"]
ScorerName = Literal["model", "hybrid", "baseline", "random"]
"""The scorer that ran for an end effector (service.core.config.ScorerPolicy says each)."""
END_EFFECTORS: tuple[EndEffector, ...] = ("suction", "gripper")
FRAMES: tuple[Frame, ...] = ("bin", "camera", "world")


class _Message(BaseModel):
    """A message of the API: unknown fields are refused (a typo should not pass silently);
    bytes are raw in Python and base64 in JSON."""

    model_config = ConfigDict(extra="forbid", val_json_bytes="base64")


class Vector3(_Message):
    """A point or direction in metres (a bin cell is metres across, never kilometres)."""

    x: float = Field(ge=-1e4, le=1e4, allow_inf_nan=False)
    y: float = Field(ge=-1e4, le=1e4, allow_inf_nan=False)
    z: float = Field(ge=-1e4, le=1e4, allow_inf_nan=False)


class Quaternion(_Message):
    """Unit quaternion (x, y, z, w)."""

    x: float = Field(allow_inf_nan=False)
    y: float = Field(allow_inf_nan=False)
    z: float = Field(allow_inf_nan=False)
    w: float = Field(allow_inf_nan=False)


class Pose(_Message):
    """A rigid pose: position in metres, orientation as a unit quaternion."""

    position: Vector3
    orientation: Quaternion

    @field_validator("orientation")
    @classmethod
    def _unit(cls, q: Quaternion) -> Quaternion:
        norm = math.hypot(q.x, q.y, q.z, q.w)
        if abs(norm - 1.0) > 1e-3:
            raise ValueError(f"expected a unit quaternion, got norm {norm:.4g}")
        return q


class BinSize(_Message):
    """Inner bin size; a side left out is measured from the data."""

    length_m: float | None = Field(default=None, gt=0, le=5, allow_inf_nan=False)
    width_m: float | None = Field(default=None, gt=0, le=5, allow_inf_nan=False)
    height_m: float | None = Field(default=None, gt=0, le=5, allow_inf_nan=False)


class AvoidRegion(_Message):
    """A ball in the world frame where no grasp is returned: typically around the world
    position of a grasp that just failed, sent back with the next request so that a stateless
    service does not propose the same spot again."""

    position_world: Vector3 = Field(description="centre, world frame (a grasp's poses.world)")
    radius_m: float | None = Field(
        default=None,
        gt=0,
        le=0.5,
        allow_inf_nan=False,
        description="grasps whose position lies this close are dropped "
        f"({DEFAULT_AVOID_RADIUS_M} m)",
    )
    end_effectors: list[EndEffector] = Field(
        default_factory=list, max_length=2, description="whose grasps it drops; empty: both"
    )


class DetectOptions(_Message):
    """What to detect and what to return."""

    end_effectors: list[EndEffector] = Field(
        default_factory=list, max_length=2, description="suction, gripper; empty: both"
    )
    top_k: int | None = Field(
        default=None, ge=1, le=100, description=f"grasps per end effector ({DEFAULT_TOP_K})"
    )
    min_distance_m: float | None = Field(
        default=None,
        ge=0,
        le=1,
        allow_inf_nan=False,
        description="least distance between two returned grasps of one end effector "
        f"({DEFAULT_MIN_DISTANCE_M} m)",
    )
    frames: list[Frame] = Field(
        default_factory=list, max_length=3, description="bin, camera, world; empty: all three"
    )
    bin_size: BinSize | None = Field(default=None, description="overrides scene.json's bin")
    bin_pose: Pose | None = Field(
        default=None, description="bin pose in the world frame: skips localization"
    )
    picture: bool | None = Field(
        default=None, description="return the colour image with the top grasps drawn (PNG)"
    )
    camera_view: int | None = Field(
        default=None, ge=0, le=15, description="view whose camera frame the camera poses use (0)"
    )
    avoid: list[AvoidRegion] = Field(
        default_factory=list,
        max_length=MAX_AVOID_REGIONS,
        description="places not to grasp, e.g. where the last attempts failed",
    )


class DetectRequest(_Message):
    """A scene (scene.json as an object, images by file name, base64) and options; or a cell
    and its images."""

    request_id: str = Field(default="", max_length=128, description="echoed; made up when empty")
    scene: dict[str, Any] | None = Field(
        default=None,
        description="the content of scene.json (scene format v1); with a cell it may be left "
        "out, or give only what differs from the cell's profile",
    )
    images: dict[str, Base64] = Field(
        default_factory=dict, description="the image files scene.json names, base64"
    )
    options: DetectOptions = Field(default_factory=DetectOptions)
    cell: str = Field(
        default="",
        max_length=64,
        description="a commissioned cell (GET /v1/cells): its profile gives the cameras, the "
        "container, the bin's expected pose and the end effectors",
    )

    @model_validator(mode="after")
    def _scene_or_cell(self) -> DetectRequest:
        if self.scene is None and not self.cell:
            raise ValueError("a request needs a scene (scene.json) or a cell")
        return self


class Poses(_Message):
    """One tool pose in each frame asked for."""

    bin: Pose | None = None
    camera: Pose | None = None
    world: Pose | None = None


class PickRate(_Message):
    """How often grasps scored like this one picked when measured (the scorer's pick
    calibration): the rate, where it may lie (`low`-`high`: the lowest and highest bound of the
    95 % Wilson intervals of those grasps and of grasps scored alike on other part sets, so
    parts unlike the training set's widen it) and the judged grasps it rests on."""

    rate: float = Field(ge=0, le=1)
    low: float = Field(ge=0, le=1)
    high: float = Field(ge=0, le=1)
    grasps: int = Field(ge=1)


class Grasp(_Message):
    """A grasp. Tool frame: z along the approach (into the part), y along the closing line."""

    rank: int = Field(
        ge=1,
        description="1 is best, over all end effectors: by pick rate where every end effector "
        "in the answer has a pick calibration, else by score",
    )
    score: float = Field(ge=0, le=1, description="network probability or baseline score")
    end_effector: EndEffector
    poses: Poses
    angle_index: int | None = Field(default=None, description="gripper: 0..15")
    angle_rad: float | None = Field(default=None, description="gripper: angle about bin z")
    width_m: float | None = Field(default=None, description="gripper: opening width")
    contact_bin: Vector3 = Field(description="the scored surface point, bin frame")
    pick_rate: PickRate | None = Field(
        default=None, description="None where the scorer has no pick calibration"
    )


class BinInfo(_Message):
    """Where the bin is and how well it fitted."""

    pose_world: Pose
    size_m: list[float] = Field(description="inner length, width, height")
    localized: bool = Field(description="False when the caller gave the pose")
    fit_quality: float | None = None
    part_quality: dict[str, float] = Field(default_factory=dict)
    confidence: float | None = Field(
        default=None, description="0..1 how sure the localization is; None when the pose was given"
    )
    suspect: bool = Field(
        default=False,
        description="the bin fit may be wrong: a warning starting bin_fit_suspect says why",
    )


class ScorerInfo(_Message):
    """Which scorer ran for an end effector."""

    scorer: ScorerName
    model: str = Field(default="", description="model name; empty for baseline and random")
    version: str = Field(default="", description="first 12 hex digits of the ONNX sha256")
    calibration: str = Field(
        default="", description="what its pick rates were measured on; empty: not calibrated"
    )


class DetectResponse(_Message):
    """Ranked grasps, best first, and how the scene went."""

    request_id: str
    grasps: list[Grasp]
    bin: BinInfo
    timings_ms: dict[str, float] = Field(description="milliseconds per stage, and total")
    scorers: dict[str, ScorerInfo]
    warnings: list[str]
    picture_png: Base64 | None = Field(default=None, description="PNG, base64 in JSON")


class Error(_Message):
    """What went wrong: its kind (service.core.errors.ErrorKind) and a message naming the file,
    the field and the value."""

    kind: ErrorKind
    message: str


class ErrorResponse(_Message):
    """Body of every HTTP error."""

    error: Error


class StreamResult(_Message):
    """One result of DetectStream: the response or the error, tagged with the request id."""

    request_id: str
    result: DetectResponse | None = None
    error: Error | None = None


PickOutcome = Literal["picked", "dropped", "missed", "collision", "not_attempted"]
"""What the robot did with a grasp: picked (held to the place pose), dropped (lifted, then
lost), missed (closed or sucked on nothing), collision (stopped by contact before the grasp),
not_attempted (the cell chose not to try it)."""
PICK_OUTCOMES: tuple[PickOutcome, ...] = typing.get_args(PickOutcome)
ATTEMPTED: tuple[PickOutcome, ...] = tuple(o for o in PICK_OUTCOMES if o != "not_attempted")
"""Outcomes that count as a pick attempt in a success rate."""


class FeedbackRequest(_Message):
    """What the robot did with one grasp of an answered request."""

    request_id: str = Field(min_length=1, max_length=128, description="as the response gave it")
    rank: int = Field(ge=1, le=200, description="the grasp's rank in that response")
    outcome: PickOutcome
    note: str = Field(default="", max_length=500, description="free text, e.g. the PLC's code")


class FeedbackResponse(_Message):
    """The report as stored, with what it refers to."""

    request_id: str
    rank: int
    outcome: PickOutcome
    end_effector: EndEffector
    cell: str = Field(description="the request's cell; empty when it named none")
    replaced: bool = Field(description="an earlier report of this grasp was replaced")
    scorer: ScorerInfo = Field(description="what scored the grasp")


class Percentiles(_Message):
    """Milliseconds at the 50th, 95th and 99th percentile."""

    p50: float
    p95: float
    p99: float


class PickRateCheck(_Message):
    """The cell's attempts at grasps that carried a pick rate, against what those rates
    expected: `below` when the measured rate's 95 % interval lies wholly under the expected
    rate (this cell's parts pick less often than the calibration scenes'), `above` wholly
    over it, else `consistent` (the calibration's own spread is not part of the test)."""

    attempts: int = Field(ge=1)
    picked: int = Field(ge=0)
    expected_rate: float = Field(description="the mean pick rate of those grasps")
    success_rate: float
    interval95: tuple[float, float]
    verdict: Literal["below", "consistent", "above"]


class StatsRow(_Message):
    """One cell and one scorer (model and version) of one end effector."""

    cell: str = Field(description="empty: requests that named no cell")
    end_effector: EndEffector
    scorer: ScorerName
    model: str
    version: str
    requests: int = Field(description="answered requests this scorer ran in")
    reports: int = Field(description="pick feedback received, not_attempted included")
    attempts: int = Field(description="reports that were a pick attempt")
    picked: int
    success_rate: float | None = Field(description="picked / attempts; None without attempts")
    interval95: tuple[float, float] | None = Field(
        description="95 % Wilson interval of the success rate"
    )
    outcomes: dict[str, int] = Field(description="reports by outcome")
    latency_ms: Percentiles | None = Field(description="server-side latency of those requests")
    pick_rate_check: PickRateCheck | None = Field(
        default=None, description="None without attempts at grasps that carried a pick rate"
    )


class Stats(_Message):
    """Pick statistics over the requests recorded since `since`."""

    since: float = Field(description="unix seconds; requests before it are not counted")
    rows: list[StatsRow]
