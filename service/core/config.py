"""Pipeline settings in one validated model; defaults follow the paper where it gives a value."""

from pydantic import BaseModel, ConfigDict, Field


class LocalizationConfig(BaseModel):
    """Bin localization: coarse rim search, then ICP of a rim-and-walls model."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    coarse_voxel_m: float = Field(0.01, gt=0, description="voxel of the coarse search cloud")
    fine_voxel_m: float = Field(0.006, gt=0, description="voxel of the cloud ICP fits to")
    rim_width_m: float = Field(
        0.02, gt=0, description="band just outside the opening where the rim's top is looked for"
    )
    inlier_m: float = Field(0.01, gt=0, description="a model point this close to data matches")
    min_fit_quality: float = Field(
        0.3,
        ge=0,
        le=1,
        description="least fraction of visible model points on the data, for each part of the "
        "bin seen (rim, walls, floor); below it: bin not found",
    )


class PipelineConfig(BaseModel):
    """Scene -> bin-frame cloud -> features."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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
    num_points: int = Field(8192, ge=1, description="points sampled for the networks (paper: 8192)")
    seed: int = Field(0, description="seed of the point sampling")
    localization: LocalizationConfig = LocalizationConfig()


class SuctionCup(BaseModel):
    """The suction end effector."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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


class TwoFingerGripper(BaseModel):
    """The parallel two-finger end effector, grasping vertically."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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


class EndEffectorConfig(BaseModel):
    """Both end effectors; recorded with every dataset annotated for them."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    suction: SuctionCup = SuctionCup()
    gripper: TwoFingerGripper = TwoFingerGripper()
