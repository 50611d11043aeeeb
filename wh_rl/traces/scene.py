"""Foxglove's own messages for a warehouse map, built with foxglove-sdk's typed messages.

Geometry: one cell is 1 m, in one frame ``map`` placed in a display frame ``map_center`` whose
origin is the map's centre (the shipped Foxglove layouts' display frame: the camera is centred on
any map size). Grid data row 0 is drawn at y = 0, the bottom seen from above, so grid data rows are
map rows flipped (data row ``j`` is map row ``H-1-j``) and map cell (row ``r``, column ``c``) has its
centre at x = c + 0.5, y = H - 1 - r + 0.5: the map appears as its ASCII text reads.
"""

from __future__ import annotations

import numpy as np
from foxglove.messages import (
    Color,
    CubePrimitive,
    Duration,
    FrameTransform,
    Grid,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
    Timestamp,
    Vector2,
    Vector3,
)

from wh_rl.warehouse.layout import Layout

FRAME_ID = "map"
DISPLAY_FRAME_ID = "map_center"
"""The parent of ``map`` with its origin at the map's centre: the 3D panel's display frame."""
LOGGER_NAME = "wh_rl"

WALL_RGBA, RACK_RGBA = (64, 64, 64, 255), (150, 100, 50, 255)
PATHWAY_RGBA, CANDIDATE_RGBA = (235, 235, 235, 255), (195, 220, 245, 255)
TEXT_COLOR = Color(r=0.0, g=0.0, b=0.0, a=1.0)
_RGBA_FIELDS = [PackedElementField(name=name, offset=i, type=PackedElementFieldNumericType.Uint8)
                for i, name in enumerate(("red", "green", "blue", "alpha"))]


def timestamp(ns: int) -> Timestamp:
    sec, nsec = divmod(ns, 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def pose(x: float, y: float, z: float) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def cube(centre: tuple[float, float], z: float, side: float, height: float, color: Color) -> CubePrimitive:
    return CubePrimitive(pose=pose(centre[0], centre[1], z), size=Vector3(x=side, y=side, z=height), color=color)


def label(centre: tuple[float, float], z: float, text: str) -> TextPrimitive:
    return TextPrimitive(pose=pose(centre[0], centre[1], z), billboard=True, font_size=0.5, scale_invariant=False,
                         color=TEXT_COLOR, text=text)


def path_lines(points: list[Point3], color: Color) -> LinePrimitive:
    """A line list (pairs of points: one segment each; ``MapGeometry.floor_point``)."""
    return LinePrimitive(type=LinePrimitiveLineType.LineList, pose=pose(0.0, 0.0, 0.0), thickness=0.15,
                         scale_invariant=False, points=points, color=color)


def entity(entity_id: str, ns: int, **primitives) -> SceneEntity:
    """A scene entity in ``map`` with a stable id (a seek shows the newest message of a topic: each is whole)."""
    return SceneEntity(timestamp=timestamp(ns), frame_id=FRAME_ID, id=entity_id, lifetime=Duration(sec=0, nsec=0),
                       frame_locked=False, **primitives)


def scene(*entities: SceneEntity) -> SceneUpdate:
    return SceneUpdate(entities=list(entities))


def log(ns: int, warning: bool, text: str) -> Log:
    return Log(timestamp=timestamp(ns), level=LogLevel.Warning if warning else LogLevel.Info, message=text,
               name=LOGGER_NAME)


class MapGeometry:
    """Cell centres, the layout grid and the centring transform of one map."""

    def __init__(self, layout: Layout):
        self.layout = layout
        self.height, self.width = layout.height, layout.width
        self.centres = [(c + 0.5, self.height - 1 - r + 0.5) for r in range(self.height) for c in range(self.width)]
        self.layout_rgba = _layout_rgba(layout)
        self._points: dict[int, Point3] = {}

    def centre(self, cell: int) -> tuple[float, float]:
        """The centre of flat cell ``row * width + col``."""
        return self.centres[cell]

    def floor_point(self, cell: int) -> Point3:
        """A cell's centre just above the floor, made once per cell (a path's points, every step)."""
        point = self._points.get(cell)
        if point is None:
            x, y = self.centres[cell]
            point = self._points[cell] = Point3(x=x, y=y, z=0.05)
        return point

    def grid_offset(self, cell: int) -> int:
        """Where flat cell ``cell``'s RGBA bytes are in a grid's data (rows flipped)."""
        r, c = divmod(cell, self.width)
        return ((self.height - 1 - r) * self.width + c) * 4

    def grid(self, ns: int, rgba: bytes, z: float = 0.0) -> Grid:
        """A ``foxglove.Grid`` of RGBA cells over the map, at height ``z``."""
        return Grid(timestamp=timestamp(ns), frame_id=FRAME_ID, pose=pose(0.0, 0.0, z), column_count=self.width,
                    cell_size=Vector2(x=1.0, y=1.0), row_stride=4 * self.width, cell_stride=4, fields=_RGBA_FIELDS,
                    data=rgba)

    def centring_transform(self, ns: int) -> FrameTransform:
        """``map`` placed in ``DISPLAY_FRAME_ID`` so that the map's centre (W/2, H/2) is that frame's origin."""
        return FrameTransform(timestamp=timestamp(ns), parent_frame_id=DISPLAY_FRAME_ID, child_frame_id=FRAME_ID,
                              translation=Vector3(x=-self.width / 2, y=-self.height / 2, z=0.0),
                              rotation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))


def _layout_rgba(layout: Layout) -> bytes:
    """RGBA bytes of the layout grid, data rows bottom-up (map rows flipped)."""
    rgba = np.empty((layout.height, layout.width, 4), dtype=np.uint8)
    rgba[:] = PATHWAY_RGBA
    rgba[layout.task_candidate.numpy()] = CANDIDATE_RGBA
    rgba[(layout.obstacle & ~layout.storage).numpy()] = WALL_RGBA
    rgba[layout.storage.numpy()] = RACK_RGBA
    return rgba[::-1].tobytes()
