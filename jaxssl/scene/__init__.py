"""Scenes and geometry: floor plans (TOML polygon plans and ROS maps), occupancy grids,
room segmentation, the geometry feature, travel distances, random homes and plots.

Acoustic rendering lives in ``jaxssl.acoustics`` (not imported here)."""

from jaxssl.scene.export import dumps_toml, plan_to_spec, scene_to_spec
from jaxssl.scene.grid import (
    Occupancy,
    geodesic_distance,
    geometry_feature,
    shortest_path,
    travel_distances,
)
from jaxssl.scene.plan import FloorPlan, rasterize
from jaxssl.scene.plot import plot_scene
from jaxssl.scene.random_homes import (
    GeneratorSpec,
    RandomHomeSettings,
    load_random_homes,
    random_home,
    random_home_spec,
)
from jaxssl.scene.rosmap import load_ros_map, read_pgm
from jaxssl.scene.scene import Scene, load_scene, scene_from_spec
from jaxssl.scene.segmentation import label_iou, segment_rooms
from jaxssl.scene.spec import (
    AcousticsSpec,
    ArraySpec,
    DecayModel,
    Door,
    Furniture,
    JaxOptions,
    Material,
    NoiseSpec,
    Room,
    RoomMaterials,
    SceneError,
    SegmentationSpec,
    SpeechSpec,
    TailCoherence,
)

__all__ = [
    "AcousticsSpec",
    "ArraySpec",
    "DecayModel",
    "Door",
    "FloorPlan",
    "GeneratorSpec",
    "RandomHomeSettings",
    "Furniture",
    "JaxOptions",
    "Material",
    "NoiseSpec",
    "Occupancy",
    "Room",
    "RoomMaterials",
    "Scene",
    "SceneError",
    "SegmentationSpec",
    "SpeechSpec",
    "TailCoherence",
    "dumps_toml",
    "geodesic_distance",
    "geometry_feature",
    "label_iou",
    "load_random_homes",
    "load_ros_map",
    "load_scene",
    "plan_to_spec",
    "plot_scene",
    "random_home",
    "random_home_spec",
    "rasterize",
    "read_pgm",
    "scene_from_spec",
    "scene_to_spec",
    "segment_rooms",
    "shortest_path",
    "travel_distances",
]
