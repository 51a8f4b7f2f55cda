"""The scene: workspace, pedestal grid, table/ground, the cuboid and its stable resting poses.

Layout (top view, world frame W = robot base frame, z up, ground/table top at z = 0)::

            y_min                  y_max
    x_min  +-----------------------+   <- "top" edge of the workspace (behind the robot)
           |  [ ][ ][ base ][ ][ ] |      the base stands at (0, 0) on the centre line,
           |  [ ][ ][ ][ ][ ][ ]   |      the robot faces +X (down the page)
           |  ...  pedestal grid   |
    x_max  +-----------------------+

The pedestals form the largest zero-gap grid of `pedestal_size` cells that fits in the workspace
span (centred in it); every cell whose footprint overlaps the robot base footprint (positive area)
is dropped. With the defaults (1.0 × 1.2 m span, 0.2 m cells) the grid is 5 × 6 = 30 cells; the
base sits on the corner shared by four of them, so 26 pedestals remain. The paper's layout puts the
base on the top edge; the `paper` preset's span is the reachable one of `wgp.reach` (x ∈ [0, 0.6],
y ∈ [-0.6, 0.6]): 3 × 6 cells, the two at the base dropped, 16 pedestals, none behind the base.

Cuboid: frame O at its geometric centre, edges along its axes, `size = (sx, sy, sz)`. Faces are
indexed 0..5 = +X, -X, +Y, -Y, +Z, -Z everywhere (`FACES`). Corners follow the paper's figure
("by face then clockwise"): the -X face [e, a, d, h], then the +X face [f, b, c, g], with the
classic box letters a, b, c, d around the bottom (-Z) face and e, f, g, h above them::

    a = (-,-,-)  b = (+,-,-)  c = (+,+,-)  d = (-,+,-)
    e = (-,-,+)  f = (+,-,+)  g = (+,+,+)  h = (-,+,+)      (signs of x, y, z)

Both faces are walked through the same (y, z) signs (-,+), (-,-), (+,-), (+,+), i.e. top-right ->
bottom-right -> bottom-left -> top-left: clockwise when seen along +X (from the -X side, z up, so
+Y points left).

Stable poses: support face s points down (world -Z) in a fixed base rotation, then a spin about
world +Z; the cuboid rests on a pedestal top (its lowest corner at the pedestal height).
"""

import math
from dataclasses import dataclass, field

import numpy as np

from .fields import number, numbers
from .errors import ConfigError, InputError
from .transforms import quat_from_axis_angle, quat_mul, pose_apply

__all__ = [
    "FACES",
    "FACE_NORMALS",
    "SIDE_SUPPORTS",
    "MAX_GRID_CELLS",
    "CORNER_NAMES",
    "CORNER_SIGNS",
    "SceneConfig",
    "Scene",
    "build_scene",
    "cuboid_corners",
    "support_quat",
]

FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")
FACE_NORMALS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=np.float64
)  # (6, 3) outward normals in the object frame
FACE_NORMALS.flags.writeable = False
MAX_GRID_CELLS = 10_000
"""Most pedestal grid cells a scene may have (the paper preset has 18)."""
SIDE_SUPPORTS = (0, 1, 2, 3)
"""Support faces ±X, ±Y: resting on one leaves three grasp faces (paper L374, L380); what is executed uses them."""

CORNER_NAMES = ("e", "a", "d", "h", "f", "b", "c", "g")
CORNER_SIGNS = np.array(
    [[-1, -1, 1], [-1, -1, -1], [-1, 1, -1], [-1, 1, 1], [1, -1, 1], [1, -1, -1], [1, 1, -1], [1, 1, 1]],
    dtype=np.float64,
)  # (8, 3) corner = CORNER_SIGNS * size / 2, order e, a, d, h, f, b, c, g
CORNER_SIGNS.flags.writeable = False

# Base rotation per support face: rotates that face's outward normal onto world -Z.
_H = math.sqrt(0.5)
_SUPPORT_BASE_QUAT = np.array(
    [
        [0.0, _H, 0.0, _H],  # +X down: +90° about Y
        [0.0, -_H, 0.0, _H],  # -X down: -90° about Y
        [-_H, 0.0, 0.0, _H],  # +Y down: -90° about X
        [_H, 0.0, 0.0, _H],  # -Y down: +90° about X
        [1.0, 0.0, 0.0, 0.0],  # +Z down: 180° about X
        [0.0, 0.0, 0.0, 1.0],  # -Z down: identity
    ]
)
_SUPPORT_BASE_QUAT.flags.writeable = False
_EPS = 1e-9


@dataclass(kw_only=True, frozen=True)
class SceneConfig:
    """Geometry of the workspace, pedestals, table and cuboid. All lengths in m, world frame W.

    The robot base frame is W: base at (0, 0, 0) on the ground, robot facing +X. The workspace
    "top" edge is x = workspace_x[0], behind the base or, as in the paper, through it (x = 0: no
    pedestals behind the base); the base must lie inside the span or on that edge.
    """

    workspace_x: tuple[float, float] = (-0.2, 0.8)
    """Safe span along world X (m), (min, max); min <= 0 < max (min = 0: the base on the top edge)."""
    workspace_y: tuple[float, float] = (-0.6, 0.6)
    """Safe span along world Y (m), (min, max); min < 0 < max."""
    base_footprint: tuple[float, float, float, float] = (-0.16, 0.08, -0.10, 0.10)
    """Robot base footprint (x_min, x_max, y_min, y_max) in W (m); the default covers the Panda
    link0 collision mesh (x ∈ [-0.154, 0.072], y ∈ [-0.095, 0.095]) rounded out to 5 mm. Pedestal
    cells overlapping it are dropped."""
    pedestal_size: tuple[float, float] = (0.2, 0.2)
    """Pedestal footprint (x, y) (m), each in (0, 2]; also the grid cell size (zero gap)."""
    pedestal_height: float = 0.10
    """Pedestal height above the table top z = 0 (m), in (0, 1]."""
    table_thickness: float = 0.05
    """Thickness of the table slab below z = 0 under the workspace span (m), in (0, 1]."""
    cuboid_size: tuple[float, float, float] = (0.143, 0.0915, 0.051)
    """Cuboid edge lengths along its X, Y, Z axes (m), each in (0, 0.5]."""

    def __post_init__(self):
        wx = numbers("workspace_x", self.workspace_x, -5.0, 5.0, "m", size=2, order="increasing")
        wy = numbers("workspace_y", self.workspace_y, -5.0, 5.0, "m", size=2, order="increasing")
        if not (wx[0] <= 0.0 < wx[1] and wy[0] < 0.0 < wy[1]):
            raise ConfigError(
                f"workspace_x and workspace_y must contain the robot base at 0 (workspace_x min <= 0 < max: the base "
                f"may stand on the top edge; workspace_y min < 0 < max), got {list(wx)} and {list(wy)}"
            )
        fp = numbers("base_footprint", self.base_footprint, -5.0, 5.0, "m", size=4)
        if not (fp[0] <= 0.0 < fp[1] and fp[2] <= 0.0 < fp[3]):
            raise ConfigError(
                f"base_footprint must be (x_min, x_max, y_min, y_max) m with x_min <= 0 < x_max and "
                f"y_min <= 0 < y_max (the base origin inside), got {self.base_footprint!r}"
            )
        ps = numbers("pedestal_size", self.pedestal_size, 0.0, 2.0, "m", open_lo=True, size=2)
        ph = number("pedestal_height", self.pedestal_height, 0.0, 1.0, "m", open_lo=True)
        tt = number("table_thickness", self.table_thickness, 0.0, 1.0, "m", open_lo=True)
        cs = numbers("cuboid_size", self.cuboid_size, 0.0, 0.5, "m", open_lo=True, size=3)
        if ps[0] > wx[1] - wx[0] + _EPS or ps[1] > wy[1] - wy[0] + _EPS:
            raise ConfigError(f"pedestal_size must fit in the workspace span {wx[1] - wx[0]:g} × {wy[1] - wy[0]:g} m, got {list(ps)}")
        for name, v in (("workspace_x", wx), ("workspace_y", wy), ("base_footprint", fp), ("pedestal_size", ps),
                        ("pedestal_height", ph), ("table_thickness", tt), ("cuboid_size", cs)):
            object.__setattr__(self, name, v)


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.flags.writeable = False
    return a


def support_quat(support_face, spin) -> np.ndarray:
    """Orientation of a cuboid resting on `support_face` (int 0..5, (...)) spun by `spin` (rad, (...)) about world +Z.

    q = Rz(spin) ⊗ q_base(face), where q_base turns that face's outward normal onto world -Z.
    Returns (..., 4) xyzw quaternions.
    """
    face = np.asarray(support_face)
    if not np.issubdtype(face.dtype, np.integer) or face.size and (face.min() < 0 or face.max() > 5):
        raise InputError(f"support_face must be integers 0..5 (+X, -X, +Y, -Y, +Z, -Z), got {support_face!r}")
    spin = np.asarray(spin, dtype=np.float64)
    if not np.isfinite(spin).all():
        raise InputError(f"spin must be finite (rad), got {spin[~np.isfinite(spin)][0]:g}")
    face, spin = np.broadcast_arrays(face, spin)
    q_spin = quat_from_axis_angle(np.broadcast_to([0.0, 0.0, 1.0], spin.shape + (3,)), spin)
    return quat_mul(q_spin, _SUPPORT_BASE_QUAT[face])


def cuboid_corners(size, T_W_O) -> np.ndarray:
    """World corners of a cuboid of edge lengths `size` (3,) m at poses `T_W_O` (..., 7) -> (..., 8, 3), order e, a, d, h, f, b, c, g."""
    local = CORNER_SIGNS * (0.5 * np.asarray(size, dtype=np.float64))
    T = np.asarray(T_W_O, dtype=np.float64)[..., None, :]
    return pose_apply(T, local)


@dataclass(frozen=True, eq=False)
class Scene:
    """An immutable scene built by `build_scene`. Arrays are read-only, lengths in m, world frame W.

    Attributes:
        config: the SceneConfig it was built from.
        grid_shape: (nx, ny) cells of the full grid before dropping those under the base.
        grid_origin: (2,) (x, y) lower corner of cell (0, 0); cell (i, j) starts at origin + (i, j) * pedestal_size.
        pedestal_cells: (P, 2) int grid indices (ix along X, iy along Y) of the kept pedestals.
        pedestal_centers: (P, 3) top-centre of each pedestal (z = pedestal height): placement positions.
        pedestal_box_centers: (P, 3) box centres (z = height / 2).
        pedestal_half_extents: (P, 3) box half extents.
        table_center, table_half_extents: (3,) slab under the workspace span, top face at z = 0.
        ground_z: height of the ground plane (normal +Z); the table top, robot base and pedestal
            bottoms all stand on it.
        base_footprint: (4,) (x_min, x_max, y_min, y_max) of the robot base.
        workspace: (4,) (x_min, x_max, y_min, y_max) of the safe span.
        cuboid_size: (3,) edge lengths of the cuboid.
    """

    config: SceneConfig
    grid_shape: tuple[int, int]
    grid_origin: np.ndarray
    pedestal_cells: np.ndarray
    pedestal_centers: np.ndarray
    pedestal_box_centers: np.ndarray
    pedestal_half_extents: np.ndarray
    table_center: np.ndarray
    table_half_extents: np.ndarray
    base_footprint: np.ndarray
    workspace: np.ndarray
    cuboid_size: np.ndarray
    ground_z: float = field(default=0.0)

    @property
    def pedestal_count(self) -> int:
        return len(self.pedestal_centers)

    def environment_boxes(self, *, include_table: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Static boxes (centers (B, 3), half_extents (B, 3)): the P pedestals, then the table slab if asked."""
        c, h = self.pedestal_box_centers, self.pedestal_half_extents
        if include_table:
            c, h = np.vstack([c, self.table_center]), np.vstack([h, self.table_half_extents])
        return c, h

    def corners(self, T_W_O) -> np.ndarray:
        """World corners of the cuboid at poses `T_W_O` (..., 7) -> (..., 8, 3), order e, a, d, h, f, b, c, g."""
        return cuboid_corners(self.cuboid_size, T_W_O)

    def stable_orientations(self, spins) -> np.ndarray:
        """Quaternions (6, S, 4) of the cuboid resting on each face (index 0..5) at each spin (S,) rad about world +Z."""
        spins = np.atleast_1d(np.asarray(spins, dtype=np.float64))
        return support_quat(np.arange(6)[:, None], spins[None, :])

    def object_pose(self, pedestal_index, support_face, spin) -> np.ndarray:
        """T_W_O (..., 7) of the cuboid resting on pedestal `pedestal_index` ((...) int) on `support_face` ((...) int 0..5) at `spin` ((...) rad).

        The object's x, y equal the pedestal centre's; its centre is half the support-axis edge above the top.
        """
        idx = np.asarray(pedestal_index)
        if not np.issubdtype(idx.dtype, np.integer) or idx.size and (idx.min() < 0 or idx.max() >= self.pedestal_count):
            raise InputError(f"pedestal_index must be integers in [0, {self.pedestal_count}), got {pedestal_index!r}")
        idx, face, spin = np.broadcast_arrays(idx, np.asarray(support_face), np.asarray(spin, dtype=np.float64))
        q = support_quat(face, spin)
        p = self.pedestal_centers[idx].copy()
        p[..., 2] += 0.5 * self.cuboid_size[face // 2]
        return np.concatenate([p, q], axis=-1)


def _grid_axis(lo: float, hi: float, cell: float) -> np.ndarray:
    """Cell lower edges of the largest zero-gap row of `cell`-long cells centred in [lo, hi]."""
    n = int(math.floor((hi - lo) / cell + 1e-9))
    start = 0.5 * (lo + hi) - 0.5 * n * cell
    return start + cell * np.arange(n)


def build_scene(config: SceneConfig | None = None) -> Scene:
    """Build the pedestal grid, table and cuboid geometry from `config` (defaults if None)."""
    config = SceneConfig() if config is None else config
    (x0, x1), (y0, y1) = config.workspace_x, config.workspace_y
    sx, sy = config.pedestal_size
    fx0, fx1, fy0, fy1 = config.base_footprint
    ex, ey = _grid_axis(x0, x1, sx), _grid_axis(y0, y1, sy)
    if len(ex) * len(ey) > MAX_GRID_CELLS:
        raise ConfigError(f"scene must have at most {MAX_GRID_CELLS:,} pedestal cells (larger pedestals or a smaller workspace), "
                          f"got a {len(ex)} x {len(ey)} grid of {sx} x {sy} m pedestals")
    ix, iy = np.meshgrid(np.arange(len(ex)), np.arange(len(ey)), indexing="ij")
    ix, iy = ix.ravel(), iy.ravel()
    cx0, cy0 = ex[ix], ey[iy]
    # Positive-area overlap with the base footprint (shared edges do not count).
    under_base = (cx0 < fx1 - _EPS) & (fx0 < cx0 + sx - _EPS) & (cy0 < fy1 - _EPS) & (fy0 < cy0 + sy - _EPS)
    keep = ~under_base
    cells = np.stack([ix[keep], iy[keep]], axis=1)
    cx, cy = cx0[keep] + 0.5 * sx, cy0[keep] + 0.5 * sy
    h = config.pedestal_height
    P = len(cx)
    tops = np.stack([cx, cy, np.full(P, h)], axis=1)
    t = config.table_thickness
    cells_ro = np.array(cells, dtype=np.int64)
    cells_ro.flags.writeable = False
    return Scene(
        config=config,
        grid_shape=(len(ex), len(ey)),
        grid_origin=_frozen([ex[0] if len(ex) else x0, ey[0] if len(ey) else y0]),
        pedestal_cells=cells_ro,
        pedestal_centers=_frozen(tops),
        pedestal_box_centers=_frozen(np.stack([cx, cy, np.full(P, 0.5 * h)], axis=1)),
        pedestal_half_extents=_frozen(np.tile([0.5 * sx, 0.5 * sy, 0.5 * h], (P, 1))),
        table_center=_frozen([0.5 * (x0 + x1), 0.5 * (y0 + y1), -0.5 * t]),
        table_half_extents=_frozen([0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * t]),
        base_footprint=_frozen(config.base_footprint),
        workspace=_frozen([x0, x1, y0, y1]),
        cuboid_size=_frozen(config.cuboid_size),
    )
