"""Grasp detection: a request's scene -> the pipeline -> affordance scores (network or
baseline, weighted towards the top of the pile, never on the support) -> tool poses, dropped
where they would hit the walls or could not hold (a cup whose patch or lip departs from a
plane; fingers that cannot reach the least grip depth beside the part, or that press on faces
outside the friction cone), spread out, ranked.

`Detector` holds the loaded networks and the settings; `detect` is safe to call from several
threads at once (onnxruntime sessions are).
"""

from __future__ import annotations

import io
import logging
import time
import uuid
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from service.api.schemas import (
    DEFAULT_AVOID_RADIUS_M,
    DEFAULT_MIN_DISTANCE_M,
    DEFAULT_TOP_K,
    END_EFFECTORS,
    FRAMES,
    AvoidRegion,
    BinInfo,
    DetectRequest,
    DetectResponse,
    Grasp,
    PickRate,
    Pose,
    Poses,
    Quaternion,
    ScorerInfo,
    Vector3,
)
from service.core.cell import Cell, Workspace
from service.core.config import (
    GRIP_OFFSET_REACH_M,
    GRIP_OFFSET_SCALE_M,
    RANDOM_CONTROL_SEED,
    SUPPORT_CLEARANCE_M,
    EndEffectorConfig,
    ScorerPolicy,
    SuctionCup,
    TwoFingerGripper,
)
from service.core.deadline import Checkpoint, until
from service.core.errors import RequestError, SceneError
from service.core.geometry import (
    invert,
    make_transform,
    outside_balls,
    quaternion_xyzw,
    rotation_from_quaternion,
    transform_points,
)
from service.core.scene import (
    SCENE_FILE,
    Scene,
    SceneSpec,
    build_scene,
    declared_pixels,
    parse_scene_spec,
)
from service.grasping.baseline import (
    gripper_scores_on,
    hybrid_scores,
    overshadow_weight,
    pile_top_weight,
    suction_scores,
)
from service.grasping.drawing import draw_grasps
from service.grasping.grasp_geometry import (
    GraspPose,
    cup_patches,
    cup_shifts,
    grip_offset_m,
    gripper_clear_of_walls,
    gripper_opening,
    gripper_rotation,
    spread_out,
    suction_clear_of_walls,
    suction_rotations,
)
from service.grasping.gripper_angles import GRIPPER_ANGLES, gripper_angle_rad
from service.grasping.inference import CUDA_PROVIDER, AffordanceModel
from service.grasping.model_card import ModelCard, find_cards, pipeline_for
from service.grasping.pick_calibration import PickCalibration
from service.perception.heightmap import occupancy_heightmap
from service.perception.pipeline import PreprocessResult, preprocess

log = logging.getLogger("graspd.detect")

CANDIDATES = 2000
"""Best-scored points turned into poses per end effector before walls and spreading."""
BESIDE_THREADS = 1
"""onnxruntime threads of each network's second session, used when a request scores two
networks side by side (`--threads 0`, on the CPU): one core each rather than both sessions
contending for both cores; whole detections with the suction network and the gripper hybrid
were 14-15 % sooner (docs/benchmarks.md, Latency). A request with one network keeps all cores."""
CANDIDATE_BATCH = 64
"""Candidates whose cup patches or gripper openings are measured at a time, best first, until
top_k grasps are kept: most answers need only the first batches (a cup patch costs about
0.02 ms, a gripper opening 0.15-0.2 ms, measured on 2000 candidates with the machine loaded)."""


@dataclass(frozen=True)
class DetectionTrace:
    """What a detection saw, scored and dropped: for the pick records and the console, never
    sent to the robot."""

    T_world_bin: np.ndarray
    """(4, 4) bin -> world."""
    bin_size_m: tuple[float, float, float]
    points_bin: np.ndarray
    """(M, 3) metres, bin frame: the sampled points the scorers scored."""
    colors: np.ndarray
    """(M, 3) RGB in 0..1 of those points."""
    scores: dict[str, np.ndarray]
    """End effector -> (M,) score of each point (gripper: its best angle); 0 on the support."""
    dropped: dict[str, dict[str, int]]
    """End effector -> why candidates examined were not returned (DropCounts.summary)."""
    grasps: list[GraspPose]
    """The grasps returned, best first (in the bin frame, whatever frames were asked for)."""


class DropCounts:
    """Why candidates were dropped, each by the first test it failed (tests in the order
    given)."""

    def __init__(self) -> None:
        self.examined = 0
        self.by_test: dict[str, int] = {}

    def keep(self, **tests: np.ndarray | None) -> np.ndarray:
        """(B,) bool: the candidates passing every test (a None test is not made)."""
        ok = None
        for name, passed in tests.items():
            if passed is None:
                continue
            passed = np.asarray(passed, dtype=bool)
            ok = np.ones_like(passed) if ok is None else ok
            self.by_test[name] = self.by_test.get(name, 0) + int((ok & ~passed).sum())
            ok = ok & passed
        self.examined += len(ok)
        return ok

    def summary(self, clear: int, kept: int) -> dict[str, int]:
        """Candidates examined, dropped per test, and `spacing`: clear of every test but too
        near a better grasp (min_distance_m), or past top_k."""
        return {"examined": self.examined, **self.by_test, "spacing": clear - kept}


@dataclass(frozen=True)
class Avoided:
    """A request's avoid regions for one end effector, in the bin frame."""

    centres_bin: np.ndarray
    """(A, 3) metres."""
    radii_m: np.ndarray
    """(A,) metres."""

    def outside(self, positions_bin: np.ndarray) -> np.ndarray | None:
        """(B,) bool: grasp positions clear of every region; None (no test) without regions."""
        if len(self.radii_m) == 0:
            return None
        return outside_balls(positions_bin, self.centres_bin, self.radii_m)


def avoided_in_bin(regions: list[AvoidRegion], effector: str, T_world_bin: np.ndarray) -> Avoided:
    """The regions that apply to `effector` (those naming it, or naming none), in the bin
    frame."""
    mine = [r for r in regions if not r.end_effectors or effector in r.end_effectors]
    centres_world = np.array(
        [[r.position_world.x, r.position_world.y, r.position_world.z] for r in mine]
    ).reshape(-1, 3)
    radii = np.array([DEFAULT_AVOID_RADIUS_M if r.radius_m is None else r.radius_m for r in mine])
    return Avoided(transform_points(invert(T_world_bin), centres_world), radii)


Scored = tuple[list[GraspPose], np.ndarray, dict[str, int]]
"""One end effector's grasps, its (M,) point scores and why candidates were dropped."""


@dataclass(frozen=True)
class SideBySide:
    """Another network scores the same cloud beside this one: each runs its one-thread
    session, and the neighbour lists they both read are ranked once, before either starts."""

    neighbours: np.ndarray | None
    """(1, M, the larger graph size) sorted neighbours of the sampled points, each network
    reading its first; None where fewer than two of the networks take them."""


@dataclass(frozen=True)
class LoadedModel:
    card: ModelCard
    network: AffordanceModel
    beside: AffordanceModel
    """The same network for requests that score another network beside it (BESIDE_THREADS);
    `network` itself where it is the only network loaded, the thread count was given or it runs
    on a GPU."""

    def calibration(self, hybrid: bool) -> PickCalibration | None:
        """The card's pick calibration of the scorer served: the network, or the hybrid."""
        return self.card.pick_calibration.get("hybrid" if hybrid else "model")

    def info(self, hybrid: bool = False) -> ScorerInfo:
        calibration = self.calibration(hybrid)
        return ScorerInfo(
            scorer="hybrid" if hybrid else "model",
            model=self.card.name,
            version=self.card.onnx.sha256[:12],
            calibration="" if calibration is None else calibration.describe(),
        )


def shared_neighbours(
    networks: list[AffordanceModel], result: PreprocessResult
) -> np.ndarray | None:
    """The sampled points' neighbour lists for every network of `networks` that takes them,
    ranked once at the largest graph size (each reads its first: the same lists it ranks
    alone) by that network's own session; None where fewer than two take them."""
    takers = [n for n in networks if n.graph_size is not None]
    if len(takers) < 2:
        return None
    largest = max(takers, key=lambda n: n.graph_size)
    return largest.rank_neighbours(result.points_bin[result.sample])


class Detector:
    """The loaded networks, the policy choosing network or baseline, and the pipeline.

    The pipeline is the one the loaded networks' cards pin (their preprocessing and point
    count); with no network, the defaults and `num_points` (DEFAULT_NUM_POINTS unless given)."""

    def __init__(
        self,
        models_dir: Path | None,
        policy: dict[str, ScorerPolicy],
        num_points: int | None = None,
        effectors: EndEffectorConfig | None = None,
        threads: int = 0,
        device: Literal["auto", "cpu", "cuda"] = "auto",
    ) -> None:
        self.effectors = effectors or EndEffectorConfig()
        cards = find_cards(models_dir) if models_dir is not None and models_dir.is_dir() else {}
        chosen: dict[str, ModelCard] = {}
        for effector in END_EFFECTORS:
            choice = policy.get(effector, "auto")
            card = cards.get(effector)
            if choice == "model" and card is None:
                raise ValueError(
                    f"{effector} scorer 'model' asked for, but {models_dir} has no {effector} "
                    "model card"
                )
            if card is not None and choice in ("auto", "model", "hybrid"):
                chosen[effector] = card
            else:
                kind = "random control scorer" if choice == "random" else "baseline scorer"
                log.info(kind, extra={"effector": effector, "policy": choice})
        self.random = {e for e in END_EFFECTORS if policy.get(e) == "random"}
        self.hybrid = {e for e in chosen if policy.get(e) == "hybrid"}
        self._beside = ThreadPoolExecutor(thread_name_prefix="effector")
        """Scores the second end effector beside the first (onnxruntime and most of numpy's
        work leave the GIL, so the two share the cores)."""
        self.pipeline = pipeline_for(chosen, num_points)
        self.models: dict[str, LoadedModel] = {}
        for effector, card in chosen.items():
            network = AffordanceModel.from_card(card, models_dir, threads, device)
            beside = network
            if threads == 0 and len(chosen) > 1 and CUDA_PROVIDER not in network.providers:
                beside = AffordanceModel.from_card(card, models_dir, BESIDE_THREADS, device)
            self.models[effector] = LoadedModel(card, network, beside)
            log.info(
                "loaded model",
                extra={"effector": effector, "model": card.name, "providers": network.providers},
            )
            if network.cuda_fell_back:
                log.warning(
                    "CUDA provider could not start: this network runs on the CPU",
                    extra={"effector": effector, "providers": network.providers},
                )

    def calibration(self, effector: str) -> PickCalibration | None:
        """The pick calibration of the scorer serving `effector`; None for the baselines."""
        loaded = self.models.get(effector)
        return None if loaded is None else loaded.calibration(effector in self.hybrid)

    def scorers(self) -> dict[str, ScorerInfo]:
        """Which scorer runs for each end effector."""
        return {
            e: self.models[e].info(hybrid=e in self.hybrid)
            if e in self.models
            else ScorerInfo(scorer="random" if e in self.random else "baseline")
            for e in END_EFFECTORS
        }

    def detect(
        self, request: DetectRequest, cell: Cell | None = None, deadline: float | None = None
    ) -> DetectResponse:
        """Ranked grasps for one request, in its cell if it names one (the profile completes
        the scene, sets the end effectors and bounds the grasps to its workspace); `deadline` is
        a time.monotonic() value."""
        return self.detect_traced(request, cell, deadline)[0]

    def detect_traced(
        self, request: DetectRequest, cell: Cell | None = None, deadline: float | None = None
    ) -> tuple[DetectResponse, DetectionTrace]:
        """detect(), and what it saw and dropped (for the pick records and the console)."""
        start = time.perf_counter()
        options = request.options
        wanted = options.end_effectors or list(END_EFFECTORS)
        frames = options.frames or list(FRAMES)
        top_k = options.top_k or DEFAULT_TOP_K
        spacing = (
            DEFAULT_MIN_DISTANCE_M if options.min_distance_m is None else options.min_distance_m
        )
        timings: dict[str, float] = {}

        t = time.perf_counter()
        scene = scene_from_request(request, cell)
        effectors = self.effectors if cell is None else cell.profile.end_effectors
        workspace = None if cell is None else cell.profile.workspace
        view_index = options.camera_view or 0
        if view_index >= len(scene.views):
            raise RequestError(
                f"options.camera_view: {view_index}, but the scene has {len(scene.views)} view(s)"
            )
        timings["decode"] = _ms(t)
        checkpoint = until(deadline)
        result = preprocess(scene, self.pipeline, checkpoint)
        timings.update({k: v for k, v in result.timings_ms.items() if k != "total"})

        networks = [self.models[e].network for e in dict.fromkeys(wanted) if e in self.models]
        side_by_side = None
        if len(networks) > 1:
            t = time.perf_counter()
            side_by_side = SideBySide(shared_neighbours(networks, result))
            if side_by_side.neighbours is not None:
                timings["neighbours"] = _ms(t)

        def score(effector: str) -> tuple[Scored, float]:
            checkpoint(f"{effector} scoring")
            t = time.perf_counter()
            tool = effectors.suction if effector == "suction" else effectors.gripper
            measure = self._suction if effector == "suction" else self._gripper
            avoid = avoided_in_bin(options.avoid, effector, result.T_world_bin)
            scored = measure(
                result, tool, workspace, avoid, top_k, spacing, checkpoint, side_by_side
            )
            return scored, _ms(t)

        first, *others = dict.fromkeys(wanted)
        beside = {effector: self._beside.submit(score, effector) for effector in others}
        try:
            scored = {first: score(first)}
        finally:  # the other end effectors' stages end before this call does, even if it fails
            wait(beside.values())
        scored |= {effector: future.result() for effector, future in beside.items()}
        candidates: list[GraspPose] = []
        rates: list[PickRate | None] = []
        point_scores: dict[str, np.ndarray] = {}
        dropped: dict[str, dict[str, int]] = {}
        for effector, ((poses, point_scores[effector], dropped[effector]), ms) in scored.items():
            candidates += poses
            rates += pick_rates(self.calibration(effector), [g.score for g in poses])
            timings[effector] = ms
        order = ranking(candidates, rates)
        candidates, rates = [candidates[i] for i in order], [rates[i] for i in order]

        view = scene.views[view_index]
        T_camera_bin = invert(view.T_world_camera) @ result.T_world_bin
        grasps = [
            _grasp(rank, g, rate, result.T_world_bin, T_camera_bin, frames)
            for rank, (g, rate) in enumerate(zip(candidates, rates, strict=True), start=1)
        ]
        picture = None
        if options.picture:
            t = time.perf_counter()
            image = draw_grasps(view, result.T_world_bin, result.bin_size_m, candidates)
            buffer = io.BytesIO()
            image.save(buffer, format="PNG")
            picture = buffer.getvalue()
            timings["picture"] = _ms(t)
        timings["total"] = _ms(start)
        warnings = list(result.warnings)
        for effector in dict.fromkeys(wanted):
            if not any(g.end_effector == effector for g in candidates):
                avoided = dropped.get(effector, {}).get("avoid", 0)
                beyond = f" ({avoided} candidates lay in options.avoid)" if avoided else ""
                warnings.append(
                    f"no {effector} grasp found that clears the walls and would hold{beyond}"
                )
            if effector in self.random:
                warnings.append(
                    f"{effector} scorer random: an evaluation control, not grasp detection"
                )
        in_answer = dict.fromkeys(g.end_effector for g in candidates)
        uncalibrated = [e for e in in_answer if self.calibration(e) is None]
        if len(in_answer) > 1 and uncalibrated:
            which = " and ".join(uncalibrated)
            has = "scorer has" if len(uncalibrated) == 1 else "scorers have"
            warnings.append(
                f"grasps ranked by raw score across end effectors, but the {which} {has} no pick "
                "calibration, so the scores are not on one scale: ask for one end effector, or "
                "serve models calibrated with graspd-eval calibrate"
            )
        scorers = self.scorers()
        response = DetectResponse(
            request_id=request.request_id or uuid.uuid4().hex[:16],
            grasps=grasps,
            bin=_bin_info(result),
            timings_ms={k: round(v, 2) for k, v in timings.items()},
            scorers={e: scorers[e] for e in dict.fromkeys(wanted)},
            warnings=warnings,
            picture_png=picture,
        )
        i = result.sample
        trace = DetectionTrace(
            T_world_bin=result.T_world_bin,
            bin_size_m=tuple(result.bin_size_m),
            points_bin=result.points_bin[i],
            colors=result.colors[i],
            scores=point_scores,
            dropped=dropped,
            grasps=candidates,
        )
        return response, trace

    def _network_scores(
        self,
        effector: str,
        result: PreprocessResult,
        baseline: Callable[[], np.ndarray],
        side_by_side: SideBySide | None,
    ) -> np.ndarray:
        """The network's (M,) or (16, M) scores on the sampled points, weighted towards the
        top of the pile as the baselines are; for a hybrid scorer, times the `baseline`'s
        scores (which carry that weight)."""
        i = result.sample
        points = result.points_bin[i]
        loaded = self.models[effector]
        if side_by_side is None:
            scores = loaded.network.scores(points, result.colors[i], result.normals_bin[i])
        else:
            scores = loaded.beside.scores(
                points, result.colors[i], result.normals_bin[i], side_by_side.neighbours
            )
        if effector in self.hybrid:
            return hybrid_scores(scores, baseline())
        return scores * pile_top_weight(points[:, 2], float(points[:, 2].max()))

    def _suction(
        self,
        result: PreprocessResult,
        cup: SuctionCup,
        workspace: Workspace | None,
        avoid: Avoided,
        top_k: int,
        spacing: float,
        checkpoint: Checkpoint,
        side_by_side: SideBySide | None,
    ) -> Scored:
        i = result.sample
        points, normals = result.points_bin[i], result.normals_bin[i]

        def baseline() -> np.ndarray:
            return suction_scores(result.points_bin, result.normals_bin, i, cup)

        if "suction" in self.models:
            scores = self._network_scores("suction", result, baseline, side_by_side)
        elif "suction" in self.random:
            scores = np.random.default_rng(RANDOM_CONTROL_SEED).random(len(points))
        else:
            scores = baseline()
        scores = np.where(points[:, 2] > SUPPORT_CLEARANCE_M, scores, 0.0)  # never the support
        order = np.argsort(-scores, kind="stable")[:CANDIDATES]
        order = order[scores[order] > 0]
        contact = points[order].astype(np.float64)
        tree = cKDTree(result.points_bin[:, :2])
        rotations, clear, kept = [], np.zeros(0, dtype=bool), []
        dropped = DropCounts()
        for batch in _batches(len(order)):  # best first, until top_k are kept
            checkpoint("suction candidates")
            patch = cup_patches(result.points_bin, contact[batch], cup.diameter_m / 2, tree=tree)
            leaks = np.flatnonzero(np.maximum(patch.rms_m, patch.lip_m) > cup.seal_tolerance_m)
            if len(leaks):  # tried again a few millimetres over, on the same face
                centres, moved = cup_shifts(
                    result.points_bin, contact[batch][leaks], cup.diameter_m / 2, tree
                )
                contact[batch.start + leaks] = centres
                patch = patch.replaced(leaks, moved)
            fitted = np.isfinite(patch.rms_m)[:, None]
            R = suction_rotations(np.where(fitted, patch.normal, normals[order[batch]]))
            ok = dropped.keep(
                support=contact[batch][:, 2] > SUPPORT_CLEARANCE_M,  # a shift may step down
                walls=suction_clear_of_walls(contact[batch], R, result.bin_size_m, cup),
                # flat enough under the cup to seal, and all round its lip, not over an edge
                seal=(patch.rms_m <= cup.seal_tolerance_m) & (patch.lip_m <= cup.seal_tolerance_m),
                reach=-R[:, 2, 2] >= np.cos(cup.max_tilt_rad),  # within the arm's reach
                workspace=None if workspace is None else workspace.contains(contact[batch]),
                avoid=avoid.outside(contact[batch]),
            )
            rotations.append(R)
            clear = np.concatenate([clear, ok])
            kept = spread_out(contact, np.flatnonzero(clear), spacing, top_k)
            if len(kept) == top_k:
                break
        R = np.concatenate(rotations) if rotations else np.zeros((0, 3, 3))
        poses = [
            GraspPose(
                "suction", float(scores[order[j]]), make_transform(R[j], contact[j]), contact[j]
            )
            for j in kept
        ]
        return poses, scores, dropped.summary(int(clear.sum()), len(kept))

    def _gripper(
        self,
        result: PreprocessResult,
        gripper: TwoFingerGripper,
        workspace: Workspace | None,
        avoid: Avoided,
        top_k: int,
        spacing: float,
        checkpoint: Checkpoint,
        side_by_side: SideBySide | None,
    ) -> Scored:
        i = result.sample
        points = result.points_bin[i]
        surface = result.geometry_points_bin  # what the fingers meet, edges included
        grid, height = occupancy_heightmap(surface, result.bin_size_m)

        def baseline() -> np.ndarray:
            return gripper_scores_on(grid, height, points, gripper)

        if "gripper" in self.models:
            scores = self._network_scores("gripper", result, baseline, side_by_side)
        elif "gripper" in self.random:
            rng = np.random.default_rng(RANDOM_CONTROL_SEED)
            scores = rng.random((GRIPPER_ANGLES, len(points)))
        else:
            scores = baseline()
        if "gripper" not in self.random:  # the control stays uniform
            scores = scores * overshadow_weight(surface, points, result.bin_size_m)
        scores = np.where(points[:, 2] > SUPPORT_CLEARANCE_M, scores, 0.0)  # never the support
        flat = np.argsort(-scores.ravel(), kind="stable")[:CANDIDATES]
        flat = flat[scores.ravel()[flat] > 0]
        k, m = np.divmod(flat, scores.shape[1])
        contact = points[m].astype(np.float64)
        theta = gripper_angle_rad(k, GRIPPER_ANGLES).astype(np.float64)
        # each candidate's score, then times its friction margin and offset weight
        ranked = scores.ravel()[flat]
        centre, width = np.zeros((0, 3)), np.zeros(0)
        clear, kept = np.zeros(0, dtype=bool), []
        dropped = DropCounts()
        for batch in _batches(len(flat)):  # best first, until top_k are kept
            checkpoint("gripper candidates")
            opening = gripper_opening(height, grid, contact[batch], theta[batch], gripper)
            ok = dropped.keep(
                walls=gripper_clear_of_walls(
                    opening.centre_bin, theta[batch], opening.width_m, result.bin_size_m, gripper
                ),
                depth=opening.depth_m >= gripper.min_depth_m,
                friction=opening.holds(gripper.friction),  # no finger slides off its face
                workspace=None if workspace is None else workspace.contains(contact[batch]),
                avoid=avoid.outside(opening.centre_bin),
            )
            if "gripper" not in self.random:  # the control stays uniform
                offset = grip_offset_m(
                    height,
                    grid,
                    opening.centre_bin,
                    theta[batch],
                    opening.width_m,
                    contact[batch][:, 2],
                    gripper,
                    GRIP_OFFSET_REACH_M,
                )  # held far from a long part's middle, it turns out of the fingers
                ranked[batch] *= opening.friction_margin(gripper.friction) * np.exp(
                    -offset / GRIP_OFFSET_SCALE_M
                )
            centre = np.concatenate([centre, opening.centre_bin])
            width = np.concatenate([width, opening.width_m])
            clear = np.concatenate([clear, ok])
            measured = np.flatnonzero(clear)  # re-ranked among the candidates measured so far
            order = measured[np.argsort(-ranked[measured], kind="stable")]
            kept = spread_out(centre, order, spacing, top_k)
            if len(kept) == top_k:
                break
        poses = [
            GraspPose(
                "gripper",
                float(ranked[j]),
                make_transform(gripper_rotation(theta[j]), centre[j]),
                contact[j],
                angle_index=int(k[j]),
                width_m=float(width[j]),
            )
            for j in kept
        ]
        return poses, scores.max(axis=0), dropped.summary(int(clear.sum()), len(kept))


def _batches(count: int):
    """Slices of range(count), CANDIDATE_BATCH long."""
    for start in range(0, count, CANDIDATE_BATCH):
        yield slice(start, start + CANDIDATE_BATCH)


def scene_spec(request: DetectRequest, cell: Cell | None = None) -> SceneSpec:
    """The request's scene.json validated, completed from its cell's profile, with the options'
    bin size and pose in place of scene.json's; SceneError when an image it names is missing."""
    raw = dict(request.scene or {}) if cell is None else cell.profile.scene_json(request.scene)
    options = request.options
    if options.bin_size is not None:
        given = {k: v for k, v in options.bin_size.model_dump().items() if v is not None}
        in_scene = raw.get("bin") or {}
        if not isinstance(in_scene, dict):
            raise SceneError(
                f"scene ({SCENE_FILE}): bin: expected an object (length_m, width_m, height_m, "
                f"kind), got {type(in_scene).__name__}"
            )
        raw["bin"] = {**in_scene, **given}
    if options.bin_pose is not None:
        raw["bin_pose"] = pose_matrix(options.bin_pose).tolist()
    spec = parse_scene_spec(raw, f"scene ({SCENE_FILE})")
    missing = [
        name for v in spec.views for name in (v.color, v.depth) if name not in request.images
    ]
    if missing:
        raise SceneError(
            f"images: {', '.join(sorted(set(missing)))} named in the scene but not uploaded "
            f"(uploaded: {', '.join(sorted(request.images)) or 'none'})"
        )
    return spec


def request_pixels(request: DetectRequest, cell: Cell | None = None) -> int:
    """Pixels of all the request's views together, read from the image headers (nothing is
    decoded): what its detection's memory grows with."""
    return declared_pixels(scene_spec(request, cell), lambda name: request.images[name], "images")


def scene_from_request(request: DetectRequest, cell: Cell | None = None) -> Scene:
    """The request's scene (scene_spec), its images decoded; without a pose, the cell
    profile's prior (and its mesh)."""
    spec = scene_spec(request, cell)
    scene = build_scene(spec, lambda name: request.images[name], "images")
    if cell is not None and scene.T_world_bin is None:
        scene = replace(scene, pose_prior=cell.profile.prior(), bin_mesh=cell.mesh)
    return scene


def pick_rates(calibration: PickCalibration | None, scores: list[float]) -> list[PickRate | None]:
    """Each raw score's measured pick rate under `calibration` (all None without one)."""
    if calibration is None:
        return [None] * len(scores)
    blocks = [calibration.blocks[i] for i in calibration.block_of(np.asarray(scores))]
    return [
        PickRate(
            rate=round(b.rate, 4),
            low=round(b.spread95[0], 4),
            high=round(b.spread95[1], 4),
            grasps=b.grasps,
        )
        for b in blocks
    ]


def ranking(candidates: list[GraspPose], rates: list[PickRate | None]) -> list[int]:
    """The order of the candidates, best first: by pick rate then score where every one has a
    pick rate (a rate's blocks are monotone in score, so each end effector keeps its own
    order), else by score alone."""
    if all(r is not None for r in rates):
        return sorted(range(len(candidates)), key=lambda i: (-rates[i].rate, -candidates[i].score))
    return sorted(range(len(candidates)), key=lambda i: -candidates[i].score)


def pose_matrix(pose: Pose) -> np.ndarray:
    """(4, 4) of a Pose."""
    q = pose.orientation
    p = pose.position
    return make_transform(rotation_from_quaternion([q.x, q.y, q.z, q.w]), [p.x, p.y, p.z])


def pose_message(T: np.ndarray) -> Pose:
    """The Pose of a (4, 4) rigid transform, rounded to 0.01 mm and 1e-6."""
    x, y, z, w = quaternion_xyzw(T[:3, :3])
    px, py, pz = (round(float(v), 5) for v in T[:3, 3])
    return Pose(
        position=Vector3(x=px, y=py, z=pz),
        orientation=Quaternion(
            x=round(float(x), 6), y=round(float(y), 6), z=round(float(z), 6), w=round(float(w), 6)
        ),
    )


def _grasp(
    rank: int,
    g: GraspPose,
    pick_rate: PickRate | None,
    T_world_bin: np.ndarray,
    T_camera_bin: np.ndarray,
    frames: list[str],
) -> Grasp:
    in_frame = {"bin": np.eye(4), "world": T_world_bin, "camera": T_camera_bin}
    poses = Poses(**{f: pose_message(in_frame[f] @ g.T_bin_tool) for f in frames})
    c = [round(float(v), 5) for v in g.contact_bin]
    gripper = g.end_effector == "gripper"
    return Grasp(
        rank=rank,
        score=round(min(max(g.score, 0.0), 1.0), 5),
        end_effector=g.end_effector,
        poses=poses,
        angle_index=g.angle_index,
        angle_rad=round(float(gripper_angle_rad(g.angle_index)), 6) if gripper else None,
        width_m=round(g.width_m, 5) if gripper else None,
        contact_bin=Vector3(x=c[0], y=c[1], z=c[2]),
        pick_rate=pick_rate,
    )


def _bin_info(result: PreprocessResult) -> BinInfo:
    fit = result.bin_fit
    return BinInfo(
        pose_world=pose_message(result.T_world_bin),
        size_m=[round(v, 4) for v in result.bin_size_m],
        localized=fit is not None,
        fit_quality=None if fit is None else round(fit.fit_quality, 4),
        part_quality={} if fit is None else {k: round(v, 4) for k, v in fit.part_quality.items()},
        confidence=None if fit is None else round(fit.confidence, 4),
        suspect=fit is not None and fit.suspect,
    )


def _ms(since: float) -> float:
    return (time.perf_counter() - since) * 1000.0
