"""The pick judge: would a returned grasp pick a part? Given a generated scene's truth (the
parts' true surfaces, masses, poses and which are pinned) and a grasp as the service returns
it, apply the annotator's physical rules plus what a pose adds — the tool must reach the pose
along its approach without hitting anything — then lift the part 10 cm in MuJoCo
(training.sim.lift). Everything in the true bin frame; a grasp in the world frame is taken
into it with the true T_world_bin, so the service's localization is under test too."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from service.core.config import EndEffectorConfig, SuctionCup, TwoFingerGripper
from service.core.geometry import invert
from service.grasping.grasp_geometry import tangent_frames
from training.sim.lift import LiftConfig, lift
from training.sim.truth import SceneTruth

CAUSES = {
    "picked": "the part came up and nothing else did",
    "off_part": "the grasp is on the container, its floor or outside it: nothing to pick",
    "collision": "the tool hits a wall or another part on its way to the pose",
    "no_seal": "the cup does not seal: an edge, a hole, a curve or a tilted face under it",
    "reach": "the approach is beyond what the arm reaches (tilt) or not the tool's",
    "payload": "the part is heavier than the end effector carries",
    "pinned": "another part rests on it",
    "two_parts": "more than one part between the fingers",
    "slip": "a finger meets a face it slips on, or grips too shallow",
    "slipped_in_lift": "the part fell out during the 10 cm lift",
    "dragged": "another part came out with it",
    "refused": "the service refused the scene",
    "no_grasp": "the service answered with no grasp for this end effector",
}
"""Every verdict's cause, success first; reports count failures by these."""


@dataclass(frozen=True)
class JudgeRules:
    """What the judge allows beyond the end effector's own limits."""

    contact_tolerance_m: float = 0.006
    """The true surface may lie this far from the returned contact along the approach (the
    cup's bellows or the robot's touch search absorb it); farther, the tool grasps air or
    crashes."""
    cup_misalignment_rad: float = np.radians(20.0)
    """A bellows cup complies this far between its approach and the surface normal."""
    approach_from_m: float = 0.4
    """The tool comes straight along its approach from this far back (above the rim)."""
    vertical_tolerance_rad: float = np.radians(5.0)
    """The gripper grasps vertically; its approach may depart this far from straight down."""
    lift: LiftConfig = field(default_factory=LiftConfig)


@dataclass(frozen=True)
class Verdict:
    """One grasp judged."""

    success: bool
    cause: str
    """A key of CAUSES."""
    part: int | None = None
    """The part the grasp is on, when there is one."""
    detail: str = ""


def judge_suction(
    truth: SceneTruth, T_bin_tool: np.ndarray, cup: SuctionCup, rules: JudgeRules
) -> Verdict:
    """A suction grasp: contact at the tool's origin, approach along its z."""
    c, a = T_bin_tool[:3, 3], T_bin_tool[:3, 2] / np.linalg.norm(T_bin_tool[:3, 2])
    tilt = float(np.arccos(np.clip(-a[2], -1.0, 1.0)))
    if tilt > cup.max_tilt_rad + 1e-6:
        return Verdict(False, "reach", detail=f"approach {np.degrees(tilt):.0f} deg from vertical")
    back = rules.approach_from_m
    t, normals, ids = truth.probe.first_hit((c - back * a)[None], a[None])
    part = int(truth.part_of(ids)[0])
    if not np.isfinite(t[0]) or t[0] > back + rules.contact_tolerance_m:
        return Verdict(False, "off_part", detail="no surface at the contact")
    if t[0] < back - rules.contact_tolerance_m:
        return Verdict(False, "collision", part if part >= 0 else None, "something before it")
    if part < 0:
        return Verdict(False, "off_part", detail="the container under the cup")
    hit = c + (t[0] - back) * a
    n = normals[0] if normals[0] @ a < 0 else -normals[0]
    if np.arccos(np.clip(-(n @ a), -1.0, 1.0)) > rules.cup_misalignment_rad:
        return Verdict(False, "no_seal", part, "the face is tilted against the approach")
    (e1,), (e2,) = tangent_frames(a[None])
    r = cup.diameter_m / 2
    phi = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    ring = np.concatenate([r * np.exp(1j * phi), 0.5 * r * np.exp(1j * phi)])  # lip, middle
    origins = (hit - back * a) + ring.real[:, None] * e1 + ring.imag[:, None] * e2
    t_ring, _, ids_ring = truth.probe.first_hit(origins, np.tile(a, (len(origins), 1)))
    points = origins + np.where(np.isfinite(t_ring), t_ring, 1e3)[:, None] * a
    off_plane = (points - hit) @ n  # > 0: in front of the contact's tangent plane
    other = truth.part_of(ids_ring) != part
    if (other & (off_plane > cup.seal_tolerance_m)).any():
        return Verdict(False, "collision", part, "another surface inside the cup's rim")
    if other.any() or (np.abs(off_plane) > cup.seal_tolerance_m).any():
        return Verdict(False, "no_seal", part, "the surface departs from a plane under the cup")
    if truth.pinned[part]:
        return Verdict(False, "pinned", part)
    if truth.mass_kg[part] > cup.max_payload_kg:
        return Verdict(False, "payload", part, f"{truth.mass_kg[part]:.2f} kg")
    T_lift = T_bin_tool.copy()
    T_lift[:3, 3] = hit
    return _lifted(truth, part, T_lift, None, None, rules)


def judge_gripper(
    truth: SceneTruth,
    T_bin_tool: np.ndarray,
    width_m: float,
    gripper: TwoFingerGripper,
    rules: JudgeRules,
) -> Verdict:
    """A vertical two-finger grasp: fingertips' centre at the tool's origin, approach along
    its z, closing along its y, opened to `width_m`."""
    c, a = T_bin_tool[:3, 3], T_bin_tool[:3, 2] / np.linalg.norm(T_bin_tool[:3, 2])
    if np.arccos(np.clip(-a[2], -1.0, 1.0)) > rules.vertical_tolerance_rad:
        return Verdict(False, "reach", detail="the gripper grasps vertically")
    y = T_bin_tool[:3, 1] / np.linalg.norm(T_bin_tool[:3, 1])
    x = np.cross(y, a)
    t, w = gripper.finger_thickness_m, gripper.finger_width_m
    down = np.array([0.0, 0.0, -1.0])
    top_z = truth.bin_size_m[2] + rules.approach_from_m

    def column_tops(offsets_y: np.ndarray, offsets_x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Heights and parts of the first surface met straight down at tool (x, y) offsets."""
        grid = np.array([(ox, oy) for oy in offsets_y for ox in offsets_x])
        xy = c[:2] + grid[:, :1] * x[:2] + grid[:, 1:] * y[:2]
        origins = np.c_[xy, np.full(len(xy), top_z)]
        dist, _, ids = truth.probe.first_hit(origins, np.tile(down, (len(xy), 1)))
        return np.where(np.isfinite(dist), top_z - dist, -np.inf), truth.part_of(ids)

    across = np.linspace(-w / 2, w / 2, 3)
    for side in (1.0, -1.0):
        finger = side * (width_m / 2 + np.linspace(0.0, t, 3))
        heights, _ = column_tops(finger, across)
        if (heights > c[2] + 0.0005).any():
            return Verdict(False, "collision", detail="a finger lands on something")
    inner = np.linspace(-width_m / 2, width_m / 2, 11)[1:-1]
    heights, parts = column_tops(inner, across)
    above = heights > c[2] + 0.001
    held = set(parts[above & (parts >= 0)].tolist())
    if above.any() and (parts[above] < 0).any() and not held:
        return Verdict(False, "collision", detail="the container between the fingers")
    if not held:
        return Verdict(False, "off_part", detail="nothing between the fingers")
    if len(held) > 1:
        return Verdict(False, "two_parts", detail=f"parts {sorted(held)}")
    (part,) = held
    top = float(heights[above & (parts == part)].max())
    if top - c[2] < gripper.min_depth_m - 1e-4:
        return Verdict(False, "slip", part, f"grips {1000 * (top - c[2]):.1f} mm deep")
    cone = np.arctan(gripper.friction)
    for side in (1.0, -1.0):
        levels = c[2] + np.linspace(0.2, 0.8, 3) * (top - c[2])
        origins = np.array([[*(c[:2] + side * (width_m / 2) * y[:2]), z] for z in levels])
        dist, normals, ids = truth.probe.first_hit(origins, np.tile(-side * y, (len(levels), 1)))
        first = int(np.argmin(dist))
        if not np.isfinite(dist[first]) or truth.part_of(ids)[first] != part:
            return Verdict(False, "slip", part, "a finger closes on nothing of the part")
        if side * (normals[first] @ y) < np.cos(cone):
            return Verdict(False, "slip", part, "a finger meets a face it slips on")
    if truth.pinned[part]:
        return Verdict(False, "pinned", part)
    if truth.mass_kg[part] > gripper.max_payload_kg:
        return Verdict(False, "payload", part, f"{truth.mass_kg[part]:.2f} kg")
    return _lifted(truth, part, T_bin_tool, gripper, width_m, rules)


def _lifted(truth, part, T_bin_tool, gripper, width_m, rules) -> Verdict:
    result = lift(
        truth.parts,
        truth.T_bin_parts,
        truth.bin_size_m,
        part,
        T_bin_tool,
        gripper,
        width_m,
        rules.lift,
    )
    if not result.kept:
        return Verdict(False, "slipped_in_lift", part, f"rose {100 * result.rise_m:.1f} cm")
    if result.dragged:
        return Verdict(False, "dragged", part, f"parts {result.dragged} came with it")
    return Verdict(True, "picked", part)


def judge_grasp(
    truth: SceneTruth,
    end_effector: str,
    T_world_tool: np.ndarray,
    width_m: float | None,
    end_effectors: EndEffectorConfig,
    rules: JudgeRules | None = None,
) -> Verdict:
    """A grasp as the service returns it (world frame), judged in the true bin frame."""
    rules = rules or JudgeRules()
    T_bin_tool = invert(truth.T_world_bin) @ T_world_tool
    if end_effector == "suction":
        return judge_suction(truth, T_bin_tool, end_effectors.suction, rules)
    return judge_gripper(truth, T_bin_tool, float(width_m), end_effectors.gripper, rules)
