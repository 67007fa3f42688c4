"""Every setting of the pipeline and of the end effectors, as validated pydantic models: one
definition each, with its unit and the reason for its value. Defaults follow the paper where it
gives one. Metres and radians throughout; cosines are named `_cos` and say their angle."""

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_NUM_POINTS = 2048
"""Points sampled per scene for the networks wherever nothing else says how many: what the
shipped networks were trained on, the service's default, and training's and evaluation's."""
SUPPORT_CLEARANCE_M = 0.004
"""A grasp whose contact lies within this of the support (the bin floor, a tray bottom, a
surface: z = 0 in the bin frame once localized) is on the support, not on a part, and is never
returned, whatever the scorer: above depth noise plus the fit's height error (about 1-2 mm
each), so parts lying flat that stand at least this high stay pickable."""
GEOMETRY_OUTLIER_FLOOR_M = 0.006
"""The gripper's geometry (its heightmap: opening, depth and faces; the overshadow weight) also
reads the points the outlier filter removes whose neighbours lie on average within this: on a
clean cloud the filter's cut falls to about 4.5 mm and takes some 13 % of the parts' points, at
edges, steep sides and thin parts, which the fingers then meet unseen. Three voxels: a stray
reading's neighbours lie farther off. Gripper top-1 on a seed no network learned from, 240
scenes: 187 -> 202 (docs/picks.md). The networks read only the filtered cloud their cards pin."""
GRIPPER_TIP_CLEARANCE_M = 0.002
"""The fingertips stop this far above the highest surface measured under them: the heightmap's
2 mm cells and depth noise put a neighbour's true top up to about this much higher, and a
fingertip that lands on it is a collision (measured by graspd-eval picks)."""
GRIPPER_SUPPORT_TIP_HEIGHT_M = 0.002
"""Where nothing under either finger stands SUPPORT_CLEARANCE_M above the support, the
fingertips stop this far above the support's known height (z = 0) rather than
GRIPPER_TIP_CLEARANCE_M above the highest cell measured there: that cell is the floor's depth
noise at its highest, so the two margins stacked kept fingers some 4-5 mm up, and a part lying
on the floor needed to stand about 10-11 mm (the margins' sum) to be gripped. This covers the
fit's height error (about 1-2 mm). In-process clearing of another seed's 20 bins, both tools:
119 -> 125 of 167 parts; 1 mm gave 126 (docs/picks.md)."""
GRIPPER_CONTACT_LEVELS = (0.2, 0.5)
"""Heights between which a finger's contact face is measured, as fractions of the grip depth
above the fingertips: the lower half of the grip, where a closing finger presses first on a
face that widens downward."""
CUP_LIP_SEARCH_M = 0.0025
"""A sample of the cup's lip with no cloud point within this (seen from above) hangs over an
edge or a shadow, so the cup cannot seal there: a little over the 2 mm voxel spacing."""
CUP_LIP_MARGIN_M = 0.001
"""The cup's lip is tested this far beyond its radius: the outermost 2 mm voxel of a face
averages its points about this far inside the face's true edge, so a lip sampled at the radius
found support up to that much past an edge (cups 1 mm over a 25 mm bar's side). Suction top-1
on a seed no network learned from, 240 scenes: 181 -> 188; 2 mm gave 181 (docs/picks.md)."""
CUP_SHIFTS_M = (0.004, 0.008)
"""A suction candidate whose cup does not seal is tried again at the cloud's points this far
from it, seen from above: the networks score 2048 sampled points, and the one scored best on a
narrow face often sits at its edge while the face a few millimetres over seals (on generated
scenes of a seed no network learned from, 321 -> 354 of 450 top-1 picks, docs/picks.md)."""
CUP_SHIFT_DIRECTIONS = 8
"""Directions, evenly round, of each of CUP_SHIFTS_M."""
CUP_SHIFT_MAX_STEP_M = 0.003
"""A shifted cup stays on its candidate's face: the point under it within this of the
candidate's height (depth noise and a face's tilt over 8 mm, not the step to another part)."""
GRIP_OFFSET_SCALE_M = 0.10
"""A gripper grasp is weighted by exp(-offset / this), the offset being how far its centre lies
from the middle of the part's extent along the fingers' width (grip_offset_m): held far from
its middle, a long heavy part turns out of the fingers in the lift (a 160 mm steel beam slipped
out 45-75 mm off its middle). Gripper top-1 on the choice scenes (another seed's
240 and the val split): 248 -> 262; 3 and 5 cm gave 261 and 262 (docs/picks.md)."""
GRIP_OFFSET_REACH_M = 0.15
"""How far each way grip_offset_m follows a part: past the longest parts the renderer makes
(20 cm), short of the width of a bin."""
PILE_TOP_WEIGHT_ON_FLOOR = 0.5
"""Every learned or baseline score is weighted from this at the floor to 1 at the cloud's
highest point: a part under others is often pinned (the suction baseline's weight from the
start; rising from 0 instead picked no more on the validation split, docs/picks.md)."""
OVERSHADOW_RADIUS_M = 0.05
"""A gripper grasp is weighted down by how far the cloud within this of it (seen from above)
stands above it: a part another lies over is often pinned, and fingers beside a taller
neighbour hit it (5 and 8 cm, scales of 1 and 2 cm picked alike on generated scenes of another
seed; for the cup the weight picked less: it traded pinned parts for small tops that do not
seal, docs/picks.md)."""
OVERSHADOW_SCALE_M = 0.02
"""The overshadow weight is exp(-(height of the cloud above the grasp) / this)."""
OVERSHADOW_CELL_M = 0.01
"""Cells of the top view the overshadowing is read on: a part's scale, not the 2 mm
heightmap's, so it costs a few milliseconds."""
SQUARE_BIN_M = 0.02
"""A bin whose length and width differ by less than this is square to the robot: its pose is
the same modulo a quarter turn (the rival distance cannot tell the two apart)."""
PAPER_NUM_POINTS = 8192
"""The paper's point count (its Fig. 10), against which runs state their deviation."""


ScorerPolicy = Literal["auto", "model", "hybrid", "baseline", "random"]
"""Which scorer an end effector gets: its network when a card is there, else the non-learned
baseline (auto); the network or refuse to start (model); the network's score times the
baseline's when a card is there, else the baseline (hybrid: the learned ranking where the
geometry says the tool fits); the baseline (baseline); uniform random scores on the sampled
points (random: the control that pick-success figures are read against, never for a cell;
every answer warns)."""
RANDOM_CONTROL_SEED = 0
"""Seed of the random control's scores: the same request gets the same grasps."""


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PreprocessConfig(_Config):
    """Fused views -> the bin-frame cloud the networks read. Pinned in every model card: a
    network is fed what it was trained on, whatever the defaults here become."""

    max_range_m: float = Field(4.0, gt=0, description="depth readings beyond this are dropped")
    crop_margin_m: float = Field(
        0.005,
        ge=0,
        description="kept points stay this far inside the walls; the floor is kept to this far "
        "below",
    )
    crop_above_rim_m: float = Field(
        0.05, ge=0, description="kept points may stand this far above the rim"
    )
    voxel_m: float = Field(0.002, gt=0, description="voxel downsampling (paper: 2 mm)")
    outlier_neighbors: int = Field(20, ge=1, description="statistical outlier removal: neighbours")
    outlier_std_ratio: float = Field(
        2.0, gt=0, description="statistical outlier removal: std ratio"
    )
    normal_radius_m: float = Field(0.05, gt=0, description="normal neighbourhood (paper: 5 cm)")
    normal_cell_m: float = Field(
        0.01,
        gt=0,
        description="grid cell whose moments the normal estimation sums over the neighbourhood "
        "(the neighbourhood is the cells whose centres lie within the radius)",
    )


class RimSearchConfig(_Config):
    """Up direction, wall yaw and the rim's opening in a coarse top view (localization.search),
    and the first poses made from the opening (localization.localize)."""

    coarse_stride: int = Field(
        2, ge=1, description="every n-th reading feeds the search: plenty for its 1 cm voxels"
    )
    min_coarse_points: int = Field(
        500, ge=1, description="fewer coarse voxels: the depth images show almost nothing"
    )
    normal_radius_m: float = Field(0.03, gt=0, description="coarse normals: neighbourhood")
    normal_neighbors: int = Field(16, ge=3, description="coarse normals: most neighbours")
    up_facing_min_cos: float = Field(
        0.5,
        description="normals within 60 degrees of the cameras' reversed mean viewing direction "
        "may be the floor's (floor, ground and rim share the up direction)",
    )
    min_up_normals: int = Field(
        100, ge=1, description="fewer of them: no floor-like surface faces the cameras"
    )
    up_histogram_extent: float = Field(
        0.87, gt=0, le=1, description="their 2D histogram spans +-sin(60 degrees)"
    )
    up_histogram_edges: int = Field(36, ge=3, description="bin edges along each histogram axis")
    up_refine_window_rad: float = Field(
        math.radians(25), gt=0, description="mean shift of the up direction: window half-angle"
    )
    up_refine_iterations: int = Field(10, ge=1, description="mean shift: most iterations")
    up_converged_rad: float = Field(
        math.radians(0.05), gt=0, description="mean shift: stop once a step turns less"
    )
    wall_max_up_cos: float = Field(
        0.3, description="normals within 17 degrees of horizontal are wall normals"
    )
    min_wall_normals: int = Field(
        50, ge=1, description="fewer of them: no wall-like vertical surfaces in view"
    )
    wall_histogram_bins: int = Field(
        180, ge=8, description="bins of the wall normals' angle times 4 (the yaw mod 90 degrees)"
    )
    wall_refine_window_rad: float = Field(
        math.radians(20), gt=0, description="the yaw's refinement: window half-angle in 4x space"
    )
    yaw_candidates: int = Field(
        3, ge=1, description="modes of the wall normals' yaw tried as the bin's axes"
    )
    yaw_min_share: float = Field(
        0.2,
        ge=0,
        le=1,
        description="a mode weaker than this share of the strongest is not tried (for a bin of "
        "known size; the opening search uses the strongest)",
    )
    max_extent_m: float = Field(
        5.0, gt=0, description="readings farther than this from the median are strays"
    )
    grid_m: float = Field(0.01, gt=0, description="cell of the top-view grids")
    data_closing_cells: int = Field(
        2, ge=0, description="gaps in the top view up to about twice this many cells count as seen"
    )
    rim_tolerance_m: float = Field(
        0.015,
        gt=0,
        description="structure this far below a candidate rim height still encloses the opening",
    )
    opening_cut_cells: int = Field(
        4,
        ge=0,
        description="free regions joined by necks under twice this many cells (8 cm) are cut "
        "apart, so a gap where the rim leaves the view does not join the bin to the floor outside",
    )
    min_opening_m2: float = Field(
        0.01, gt=0, description="smallest bin opening the search accepts (10 x 10 cm)"
    )
    min_top_cells: int = Field(50, ge=1, description="fewer top-view cells: no rim heights")
    rim_histogram_bin_m: float = Field(0.005, gt=0, description="bins of the cells' top heights")
    rim_min_cells: int = Field(
        15, ge=1, description="a rim height is shared by at least this many top-view cells"
    )
    rim_min_share: float = Field(
        0.005, ge=0, description="... and at least this share of them, whichever is more"
    )
    rim_above_floor_m: float = Field(
        0.03, ge=0, description="rim heights stand at least this far above the commonest height"
    )
    max_rim_candidates: int = Field(8, ge=1, description="rim heights tried, highest first")
    rim_match_hypotheses: int = Field(
        4, ge=1, description="placements of a bin of known size fitted and judged, best first"
    )
    rim_match_step_m: float = Field(
        0.01,
        gt=0,
        description="rim heights scanned for a bin of known size, this far apart (less than "
        "twice the tolerance, so no height falls between)",
    )
    rim_match_tolerance_m: float = Field(
        0.006,
        gt=0,
        description="a top-view cell within this of a scanned height is at it (a rim is flat "
        "to a few millimetres once the up direction is known)",
    )
    rim_match_distinct_m: float = Field(
        0.03,
        gt=0,
        description="placements closer than this in height and centre count as one hypothesis",
    )
    rim_match_inside_m: tuple[float, float] = Field(
        (-0.05, -0.02),
        description="the band inside the opening's edge (from, to; negative: inward) that must "
        "be seen below the rim: the opening drops into the bin there, where a level among parts "
        "or the ground does not",
    )
    rim_match_drop_m: float = Field(0.02, gt=0, description="... at least this far below it")
    rim_match_min_share: float = Field(
        0.05,
        ge=0,
        le=1,
        description="least product of the shares of a placement's rim line (the opening's edge "
        "+- one cell) found at the rim height and of its inside band seen below it: less is not "
        "worth fitting",
    )
    ring_cells: int = Field(
        6, ge=1, description="width of the border around a free region checked for structure"
    )
    max_hole_share: float = Field(
        0.35, ge=0, le=1, description="a free region whose holes exceed this share is no opening"
    )
    min_enclosed: float = Field(
        0.45,
        ge=0,
        le=1,
        description="least share of a free region's border that must be structure rather than "
        "the edge of the data (a bin partly out of view still qualifies; the floor around a bin "
        "does not)",
    )
    rim_end_m: float = Field(
        0.03,
        ge=0,
        description="structure around the opening rising more than this above the rim height: "
        "a level inside the bin, its walls going on above",
    )
    min_rectangularity: float = Field(
        0.6, ge=0, le=1, description="least share of its bounding box an opening fills"
    )
    open_side_max_enclosed: float = Field(
        0.5, ge=0, le=1, description="a side whose border is less structure than this is open"
    )
    size_tolerance_m: float = Field(
        0.04, ge=0, description="an opening may differ from the given length or width by this"
    )
    size_tolerance_share: float = Field(
        0.1, ge=0, description="... or by this share of it, whichever is more"
    )
    min_shift_m: float = Field(
        0.01,
        ge=0,
        description="a bin longer than its opening by more than this, with one side at the edge "
        "of the data, is also tried pushed out of view",
    )
    world_axis_min: float = Field(
        0.1,
        ge=0,
        description="the bin's x points along world +x, or along +y when its x component is "
        "below this (x nearly perpendicular to world x)",
    )
    floor_inset_m: float = Field(
        0.03, ge=0, description="the floor height is measured this far inside the opening"
    )
    floor_percentile: float = Field(
        2.0, ge=0, le=100, description="the floor is this percentile of the heights there"
    )
    min_floor_points: int = Field(20, ge=1, description="fewer points there: the floor is not seen")
    unseen_floor_depth_m: float = Field(
        0.1, gt=0, description="with the floor unseen, it is taken this far below the rim"
    )
    min_height_m: float = Field(0.02, gt=0, description="a measured bin height is at least this")


class BinModelConfig(_Config):
    """The points sampled on the bin's surfaces that ICP fits and the quality check judges
    (localization.bin_model)."""

    spacing_m: float = Field(0.01, gt=0, description="distance between model points")
    rim_rings: int = Field(
        4,
        ge=1,
        description="rings sampling the rim's band: the rim is found at a station when any ring "
        "is, so thin and wide rims both count",
    )
    wall_band_m: float = Field(
        0.06,
        gt=0,
        description="height of inner wall below the rim in the model: lower down, real totes' "
        "walls slope and parts hide them",
    )
    wall_band_max_share: float = Field(
        0.75, gt=0, le=1, description="... at most this share of a shallow bin's height"
    )
    floor_inset_m: float = Field(
        0.02, ge=0, description="the floor model stays this far inside the walls"
    )


class RefineConfig(_Config):
    """ICP of the bin model and the measured sides (localization.refine)."""

    near_margin_m: float = Field(
        0.04, gt=0, description="data this close to the first pose's rim and walls is fitted"
    )
    near_margin_measured_m: float = Field(
        0.07, gt=0, description="... this close when a side is measured (the first pose is rougher)"
    )
    normal_radius_m: float = Field(0.02, gt=0, description="fine normals: neighbourhood")
    normal_neighbors: int = Field(12, ge=3, description="fine normals: most neighbours")
    target_max_distance_m: float = Field(
        0.04, gt=0, description="data farther than this from every model point is not fitted ..."
    )
    target_max_height_share: float = Field(
        0.5,
        gt=0,
        description="... nor farther than this share of the bin's height (nor is the data "
        "taken that far from the model): around a shallow tray the ground, and inside it the "
        "floor, lie within 4 cm of its rim, and face up as the rim does",
    )
    target_min_normal_cos: float = Field(
        0.5,
        description="data is fitted where its normal is within 60 degrees of the nearest model "
        "point's, so the outer face of a wall is not taken for its inner face",
    )
    icp_distances_m: tuple[float, ...] = Field(
        (0.03, 0.01, 0.005), min_length=1, description="ICP correspondence distances, in turn"
    )
    icp_iterations: int = Field(20, ge=1, description="ICP iterations per distance")
    level_below_height_m: float = Field(
        0.12,
        gt=0,
        description="a bin this shallow (two wall bands) is levelled on its floor after ICP: "
        "its short walls hold the tilt loosely (trays came out tilted by up to 2.8 degrees)",
    )
    level_inset_m: float = Field(
        0.02, ge=0, description="the floor is levelled on data this far inside the walls ..."
    )
    level_band_m: float = Field(0.01, gt=0, description="... within this of the fitted floor ...")
    level_inlier_m: float = Field(
        0.003, gt=0, description="... refitted on the data within this of the plane ..."
    )
    level_min_points: int = Field(
        300, ge=3, description="... when at least this many points of the floor are seen ..."
    )
    level_stride: int = Field(
        4, ge=1, description="... taking every this many points of the cloud (for speed) ..."
    )
    level_max_rad: float = Field(
        math.radians(4),
        gt=0,
        description="... and by at most this tilt (more: the data is not the floor)",
    )
    axis_facing_cos: float = Field(
        0.7,
        ge=0,
        le=1,
        description="data (and, in the judge, visible wall points) facing within 45 degrees "
        "of a bin axis hold the bin's position along it ...",
    )
    min_axis_points: int = Field(
        2,
        ge=0,
        description="... fewer than this many, and ICP's move along that axis is judged "
        "against keeping the first pose's position there (nothing may hold it: the rim's flat "
        "top lets it slide; or the rim's edges pull it right, as in a dark bin)",
    )
    icp_min_correspondences: int = Field(
        30, ge=3, description="fewer matches at a distance: stop refining"
    )
    wall_span_inset_m: float = Field(
        0.02, ge=0, description="a wall is measured from data this far inside its ends"
    )
    wall_face_band_m: float = Field(
        0.03, gt=0, description="inner-face data lies within this of the fitted wall"
    )
    wall_face_below_rim_m: float = Field(
        0.01, ge=0, description="... and at least this far below the rim"
    )
    wall_face_min_normal_cos: float = Field(
        0.8, description="... facing into the bin within 37 degrees"
    )
    min_wall_face_points: int = Field(
        30, ge=1, description="at least this much face data: the wall is where its median is"
    )
    rim_edge_inside_m: float = Field(
        0.03, ge=0, description="else rim data from this far inside the fitted wall ..."
    )
    rim_edge_outside_m: float = Field(0.07, ge=0, description="... to this far outside it ...")
    rim_edge_height_m: float = Field(
        0.006, gt=0, description="... within this of the rim's height ..."
    )
    min_rim_edge_points: int = Field(15, ge=1, description="... at least this many of them ...")
    rim_edge_percentile: float = Field(
        3.0, ge=0, le=100, description="... whose inner edge is this percentile of their offsets"
    )
    slope_search_m: float = Field(
        0.025,
        gt=0,
        description="a tapered wall's lean is measured from inner-face data this close to the "
        "first pose's wall (its shift and the lean over the wall band)",
    )
    slope_band_m: float = Field(
        0.01, gt=0, description="... in depth bands of this below the rim ..."
    )
    min_slope_band_points: int = Field(
        8, ge=1, description="... each with at least this many points ..."
    )
    max_wall_slope: float = Field(
        0.25,
        ge=0,
        description="... and at most this lean (m per m of height, 14 degrees): totes' draft "
        "is 2-10 degrees",
    )


class FitQualityConfig(_Config):
    """The fit judged against every camera's depth image (localization.quality)."""

    hidden_m: float = Field(
        0.02, gt=0, description="a reading this much nearer than a model point hides it"
    )
    min_facing_cos: float = Field(
        0.3, description="model points seen more obliquely than 73 degrees are not judged ..."
    )
    see_through_m: float = Field(
        0.05,
        gt=0,
        description="... unless the reading there lies this far beyond them along the ray: the "
        "camera sees past where the model puts a surface (a 5 mm misfit seen at 84 degrees "
        "is under 5 cm)",
    )
    min_camera_distance_m: float = Field(
        0.05, gt=0, description="model points nearer the camera than this are not judged"
    )
    min_visible: int = Field(
        20, ge=1, description="a part is scored when this many of its points (rim: stations) show"
    )
    min_visible_model_points: int = Field(
        50, ge=1, description="fewer visible model points: the fitted bin is out of view"
    )
    min_side_stations: int = Field(
        10, ge=1, description="a side of the rim seen at this many stations is judged alone ..."
    )
    min_side_share: float = Field(
        0.5,
        ge=0,
        le=1,
        description="... and a side less often on the data than this makes the fit suspect: "
        "the cameras see past the rim there",
    )


class SurfaceConfig(_Config):
    """A flat surface as the container: the support plane (localization.surface)."""

    stride: int = Field(
        4,
        ge=1,
        description="every this many points of the cloud are voxelized for the plane: camera "
        "points lie 1-2 mm apart, so a quarter of them still fills every voxel",
    )
    voxel_m: float = Field(0.005, gt=0, description="voxel of the cloud the plane is fitted to")
    min_points: int = Field(200, ge=3, description="fewer voxels: the images show almost nothing")
    ransac_distance_m: float = Field(
        0.004, gt=0, description="RANSAC inlier distance: the plane's thickness under noise"
    )
    ransac_iterations: int = Field(500, ge=1, description="RANSAC iterations")
    min_plane_share: float = Field(
        0.2, gt=0, le=1, description="least share of the data the support plane carries"
    )
    below_plane_m: float = Field(
        0.01,
        gt=0,
        description="data this far below the plane over the workspace contradicts it",
    )
    min_support_share: float = Field(
        0.2,
        gt=0,
        le=1,
        description="share of the workspace's data on the plane that counts as fully confirmed "
        "(parts cover the rest)",
    )
    height_margin_m: float = Field(
        0.02, ge=0, description="a measured workspace height is the tallest part plus this"
    )
    min_height_m: float = Field(0.05, gt=0, description="... and at least this")


class MeshConfig(_Config):
    """A container given as a mesh: sampled, then registered by FPFH features and RANSAC, and
    refined by ICP (localization.mesh_fit)."""

    spacing_m: float = Field(
        0.01, gt=0, description="distance between points sampled on it (as the box model's)"
    )
    max_points: int = Field(
        200_000, ge=100, description="most points sampled: a huge mesh must not take the memory"
    )
    floor_band_m: float = Field(
        0.01,
        gt=0,
        description="samples this close to the mesh's lowest point are its floor, which must "
        "face up (else every normal is turned)",
    )
    voxel_m: float = Field(
        0.02,
        gt=0,
        description="voxel of both clouds the features are computed on (1.5 and 1 cm found "
        "the divided bin of the tests less often)",
    )
    normal_radius_m: float = Field(0.04, gt=0, description="normals for the features: 2 voxels")
    feature_radius_m: float = Field(
        0.1, gt=0, description="FPFH neighbourhood: 5 voxels, enough to see a corner"
    )
    feature_max_nn: int = Field(100, ge=10, description="FPFH most neighbours")
    ransac_distance_m: float = Field(0.03, gt=0, description="RANSAC inlier distance: 1.5 voxels")
    ransac_iterations: int = Field(100_000, ge=1, description="RANSAC most iterations")
    ransac_runs: int = Field(
        3,
        ge=1,
        description="RANSAC runs, each seeded differently; the best judged fit wins (one run "
        "misses the container in about a third of cluttered scenes)",
    )
    ransac_confidence: float = Field(0.999, gt=0, lt=1, description="RANSAC stopping confidence")
    edge_length_ratio: float = Field(
        0.9, gt=0, lt=1, description="RANSAC: matched triangles' edges agree within this ratio"
    )
    near_margin_m: float = Field(
        0.03, gt=0, description="data this close to the mesh's box at the first pose is fitted"
    )
    fit_stride: int = Field(
        4,
        ge=1,
        description="every this many points of the cloud are fitted (a mesh spans the whole "
        "container, and camera points lie 1-2 mm apart: a quarter still fills the 6 mm "
        "voxels ICP fits) ...",
    )
    icp_max_points: int = Field(
        4000,
        ge=100,
        description="... and of those, at most this many (a seeded sample), with their "
        "normals: a mesh spans the whole container, floor and parts included, not just a rim "
        "and wall band",
    )
    floor_min_normal_cos: float = Field(
        0.8,
        ge=0,
        le=1,
        description="mesh samples facing up within 37 degrees are judged as floor (support), "
        "the rest as walls",
    )
    suspect_confidence: float = Field(
        0.8,
        ge=0,
        le=1,
        description="a mesh fit less sure than this is suspect: a mesh has no rim to judge it "
        "by, so its walls and floor must fit better than a box's to be sure (right fits of "
        "the divided bins scored 0.92-1.0, a wrong one 0.67)",
    )
    seed: int = Field(0, description="seed of the sampling and of RANSAC")


class LocalizationConfig(_Config):
    """Bin localization: coarse rim search, then ICP of a rim-and-walls model, then the fit
    judged against the depth images. The first five are the settings a cell may need."""

    coarse_voxel_m: float = Field(0.01, gt=0, description="voxel of the coarse search cloud")
    fine_voxel_m: float = Field(0.006, gt=0, description="voxel of the cloud ICP fits to")
    rim_width_m: float = Field(
        0.02,
        gt=0,
        description="band (m) just outside the opening where the rim's top is looked for",
    )
    inlier_m: float = Field(0.01, gt=0, description="a model point this close to data matches")
    min_confidence: float = Field(
        0.3,
        ge=0,
        le=1,
        description="a fit less sure than this is refused: bin not found (the confidence is the "
        "worst seen part's share of model points on the data, lowered for missing cues and "
        "rivals)",
    )
    suspect_confidence: float = Field(
        0.6,
        ge=0,
        le=1,
        description="a fit less sure than this is answered with a bin_fit_suspect warning",
    )
    missing_cue_factor: float = Field(
        0.5,
        ge=0,
        le=1,
        description="the confidence is multiplied by this when only one part of the bin is "
        "seen, again when its floor is nowhere on the data, and again when the cameras see "
        "past a side of its rim while its size was given",
    )
    min_floor_seen: float = Field(
        0.05,
        ge=0,
        le=1,
        description="least share of the floor in view (seen or covered by parts) on the data "
        "for the bin's depth to count as confirmed",
    )
    rival_margin: float = Field(
        0.1,
        ge=0,
        le=1,
        description="another placement within this confidence of the best is a rival: the "
        "answer is suspect",
    )
    rival_distance_m: float = Field(
        0.02, gt=0, description="placements farther apart than this are different ones ..."
    )
    rival_angle_rad: float = Field(
        math.radians(2), gt=0, description="... or turned by more than this"
    )
    prior_passes: int = Field(
        2,
        ge=1,
        description="ICP runs from a cell's commissioned pose, each from the last one's fit: "
        "the second starts close enough to settle the yaw",
    )
    search: RimSearchConfig = RimSearchConfig()
    model: BinModelConfig = BinModelConfig()
    refine: RefineConfig = RefineConfig()
    quality: FitQualityConfig = FitQualityConfig()
    surface: SurfaceConfig = SurfaceConfig()
    mesh: MeshConfig = MeshConfig()


class PipelineConfig(_Config):
    """Scene -> localized bin -> bin-frame cloud -> sampled network input."""

    preprocess: PreprocessConfig = PreprocessConfig()
    localization: LocalizationConfig = LocalizationConfig()
    num_points: int = Field(DEFAULT_NUM_POINTS, ge=1, description="points sampled for the networks")
    seed: int = Field(0, description="seed of the point sampling")


class SuctionCup(_Config):
    """The suction end effector."""

    diameter_m: float = Field(0.02, gt=0, description="cup diameter: the flat patch it seals on")
    max_tilt_rad: float = Field(
        0.785,
        gt=0,
        le=1.571,
        description="largest angle between the surface normal and the "
        "bin's vertical the arm reaches (45 degrees)",
    )
    max_payload_kg: float = Field(0.3, gt=0, description="heaviest part the cup lifts")
    seal_tolerance_m: float = Field(
        0.0015,
        gt=0,
        description="how far the surface under the cup may depart from a plane "
        "and still seal (a 20 mm cup seals on cylinders of over ~80 mm diameter)",
    )


class TwoFingerGripper(_Config):
    """The parallel two-finger end effector, grasping vertically."""

    max_opening_m: float = Field(0.07, gt=0, description="largest distance between the fingers")
    finger_thickness_m: float = Field(0.008, gt=0, description="finger size along the closing")
    finger_width_m: float = Field(0.016, gt=0, description="finger size across the closing")
    finger_depth_m: float = Field(
        0.02, gt=0, description="deepest the fingertips go below the grasped top"
    )
    min_depth_m: float = Field(0.006, gt=0, description="shallowest grip that holds")
    clearance_m: float = Field(0.003, ge=0, description="gap each finger needs beside the part")
    max_payload_kg: float = Field(1.0, gt=0, description="heaviest part the gripper lifts")
    friction: float = Field(
        0.5,
        gt=0,
        description="finger-part friction: contacts whose surface turns more than "
        "atan(friction) from the closing direction slip",
    )


class EndEffectorConfig(_Config):
    """Both end effectors; recorded with every dataset annotated for them."""

    suction: SuctionCup = SuctionCup()
    gripper: TwoFingerGripper = TwoFingerGripper()
