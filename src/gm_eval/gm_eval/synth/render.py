"""Real renders of PFST-style scenes with numpy + OpenCV (no GPU, no downloads).

The world is a closed "room": a textured ground plane, four tall textured far walls (so the
upper part of a portrait image has features too) and a sky ceiling, plus textured box
obstacles and the subject drawn as Lambert-shaded capsules between the 24 joints.

How a frame is made (one core, ~tens of ms at 540x960):
* Planes (ground, walls, sky, box faces) are warped from their texture with one
  homography each (cv2.warpPerspective), restricted to the bounding box of the pixels
  where they are visible. For a plane, the inverse depth 1/z is linear in the pixel
  coordinates, so visibility and the z-buffer are a few broadcast operations.
* The camera is inside the convex room, so each pixel ray leaves it through exactly one
  of ground/walls/sky: the one with the largest positive inverse depth.
* Box faces and body capsules are z-tested against an inverse-depth buffer (larger =
  closer); capsules are intersected analytically per pixel of their projected bounding box.

Pixel convention (docs/CONVENTIONS.md): u right, v down, origin at the top-left pixel
corner, so pixel (row i, col j) has its centre at (u, v) = (j + 0.5, i + 0.5). Images are
RGB uint8 (ROS encoding "rgb8").
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from gm_eval.synth.terrain import TerrainScene
from gm_estimator.body.topology import PARENTS, JOINT_INDEX, NUM_JOINTS

DEFAULT_WIDTH = 540
DEFAULT_HEIGHT = 960
"""Portrait 540x960 (the PFST GoPro videos are 1080x1920 portrait; we render at half size)."""
DEFAULT_FPS = 30.0
PFST_VFOVS_DEG = (115.0, 103.0, 90.0, 71.0)
"""The four vertical fields of view of PFST-Handheld (GoPro lens modes)."""

GROUND_RES_M = 0.02
"""Ground texel size. At 2-3 m a pixel covers ~0.4-0.6 cm, so nearby ground is magnified;
farther away texels shrink below a pixel, which is where most of the ground is seen."""
GROUND_MAX_SHAPE_PX = 20
"""Ground shapes up to 0.4 m: larger plain discs right in front of the camera would be featureless."""
WALL_RES_M = 0.04
BOX_RES_M = 0.005
ROOM_MARGIN_M = 12.0
"""Walls stand this far outside the region used by subject and camera."""
WALL_HEIGHT_M = 25.0
"""Tall enough that even the 115 deg FoV looking level rarely sees the sky."""
MAX_TEXTURE_PX = 8192
PLAIN_WALL_SECTION_M = 5.0
"""Length of a texture-free wall section (a low-texture stretch for odometry)."""
NEAR_M = 0.05
"""Near clipping distance for box faces (camera z)."""

SKY_RGB_TOP = np.array([120, 160, 220], np.float32)
SKY_RGB_HORIZON = np.array([200, 215, 235], np.float32)
LIGHT_DIR = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])
"""Direction towards the sun (world), for Lambert shading."""
AMBIENT = 0.35
DIFFUSE = 0.65

LABEL_SKY, LABEL_GROUND, LABEL_WALL, LABEL_BOX, LABEL_BODY = 0, 1, 2, 3, 4
"""Values of RenderResult.labels: what each pixel shows."""

SHIRT_RGB = (205, 75, 40)
TROUSERS_RGB = (45, 65, 150)
SKIN_RGB = (230, 180, 150)
SHOES_RGB = (35, 35, 40)

_J = JOINT_INDEX
# Capsule radius (m) and albedo of the bone from PARENTS[j] to j, by child joint name.
_BONE_STYLE = {
    "left_hip": (0.09, TROUSERS_RGB), "right_hip": (0.09, TROUSERS_RGB),
    "spine1": (0.12, SHIRT_RGB), "spine2": (0.125, SHIRT_RGB), "spine3": (0.13, SHIRT_RGB),
    "left_knee": (0.075, TROUSERS_RGB), "right_knee": (0.075, TROUSERS_RGB),
    "left_ankle": (0.055, TROUSERS_RGB), "right_ankle": (0.055, TROUSERS_RGB),
    "left_foot": (0.045, SHOES_RGB), "right_foot": (0.045, SHOES_RGB),
    "neck": (0.06, SKIN_RGB), "left_collar": (0.07, SHIRT_RGB), "right_collar": (0.07, SHIRT_RGB),
    "head": (0.05, SKIN_RGB), "left_shoulder": (0.065, SHIRT_RGB), "right_shoulder": (0.065, SHIRT_RGB),
    "left_elbow": (0.048, SHIRT_RGB), "right_elbow": (0.048, SHIRT_RGB),
    "left_wrist": (0.04, SKIN_RGB), "right_wrist": (0.04, SKIN_RGB),
    "left_hand": (0.035, SKIN_RGB), "right_hand": (0.035, SKIN_RGB),
}
HEAD_RADIUS_M = 0.10
HEAD_CENTRE_ABOVE_JOINT_M = 0.08
"""The SMPL head joint sits at the skull base; the head sphere's centre is this far up the neck->head line."""
HIP_BAR_RADIUS_M = 0.10


def intrinsics_from_vfov(vfov_deg: float, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT) -> np.ndarray:
    """(3, 3) K: square pixels, principal point at the image centre, vertical FoV in degrees."""
    f = 0.5 * height / np.tan(np.radians(vfov_deg) / 2)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


# ----------------------------------------------------------------------------- textures

def procedural_texture(h: int, w: int, rng: np.random.Generator, base_rgb, contrast: float = 1.0,
                       shape_density: float = 1.0, tiles_px: int = 0, max_shape_px: int = 60) -> np.ndarray:
    """(h, w, 3) uint8 texture rich in SIFT features at many scales, deterministic for rng.

    Multi-scale colour noise (blobs of 2-128 px) plus random filled circles, rectangles,
    polygons and lines of 2-max_shape_px px; optional paving tiles of tiles_px with grout lines.
    shape_density: shapes per 40x40 px.
    """
    img = np.empty((h, w, 3), np.float32)
    img[:] = np.asarray(base_rgb, np.float32)
    for scale, amp in ((128, 40.0), (32, 30.0), (8, 22.0), (2, 12.0)):
        sh, sw = max(2, h // scale + 2), max(2, w // scale + 2)
        noise = rng.standard_normal((sh, sw, 3)).astype(np.float32)
        noise = noise * 0.4 + noise.mean(axis=2, keepdims=True) * 0.6  # mostly luminance
        img += amp * contrast * cv2.resize(noise, (w, h), interpolation=cv2.INTER_LINEAR)
    if tiles_px > 0:
        th, tw = h // tiles_px + 1, w // tiles_px + 1
        tint = rng.uniform(-25, 25, (th, tw, 1)).astype(np.float32) * contrast
        img += cv2.resize(np.repeat(tint, 3, axis=2), (tw * tiles_px, th * tiles_px),
                          interpolation=cv2.INTER_NEAREST)[:h, :w]
        grout = np.zeros((h, w), np.uint8)
        for x in range(0, w, tiles_px):
            cv2.line(grout, (x, 0), (x, h - 1), 255, 2)
        for y in range(0, h, tiles_px):
            cv2.line(grout, (0, y), (w - 1, y), 255, 2)
        img[grout > 0] *= 0.55
    img = np.clip(img, 0, 255).astype(np.uint8)
    n_shapes = int(shape_density * h * w / 1600)
    kinds = rng.integers(0, 4, n_shapes)
    xs, ys = rng.integers(0, w, n_shapes), rng.integers(0, h, n_shapes)
    sizes = np.exp(rng.uniform(np.log(2), np.log(max_shape_px), n_shapes)).astype(int) + 1
    cols = rng.integers(0, 256, (n_shapes, 3))
    base = np.asarray(base_rgb, float)
    for k, x, y, s, col in zip(kinds, xs, ys, sizes, cols):
        col = tuple(int(v) for v in np.clip(base + contrast * (col - 128.0), 0, 255))
        if k == 0:
            cv2.circle(img, (int(x), int(y)), int(s), col, -1, cv2.LINE_AA)
        elif k == 1:
            cv2.rectangle(img, (int(x), int(y)), (int(x + s), int(y + s * rng.uniform(0.3, 2))), col, -1)
        elif k == 2:
            pts = (np.array([x, y]) + rng.integers(-s, s + 1, (3, 2))).astype(np.int32)
            cv2.fillConvexPoly(img, pts, col, cv2.LINE_AA)
        else:
            d = rng.integers(-3 * s, 3 * s + 1, 2)
            cv2.line(img, (int(x), int(y)), (int(x + d[0]), int(y + d[1])), col, max(1, int(s) // 6), cv2.LINE_AA)
    return img


@dataclass
class _Plane:
    """A textured planar patch. Texel (col j, row i) centre = origin + (j+.5) res U + (i+.5) res V."""

    origin: np.ndarray
    U: np.ndarray
    V: np.ndarray
    res: float
    texture: np.ndarray | None  # None: sky (gradient)
    label: int
    border: int = cv2.BORDER_REPLICATE

    @property
    def normal(self) -> np.ndarray:
        n = np.cross(self.U, self.V)
        return n / np.linalg.norm(n)


@dataclass
class SceneTextures:
    """Static scene content: terrain plus every texture, built once per scene (deterministic)."""

    terrain: TerrainScene
    bounds: tuple[float, float, float, float]  # room floor (xmin, ymin, xmax, ymax), metres
    background: list  # _Plane: ground, 4 walls, sky (inward-facing)
    box_faces: list  # per box, list of (_Plane, (4, 3) world corners, ccw seen from outside)


def _shade(tex: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Bake Lambert shading of a flat face into its texture (the sun does not move)."""
    k = AMBIENT + DIFFUSE * max(0.0, float(normal @ LIGHT_DIR))
    return np.clip(tex.astype(np.float32) * k, 0, 255).astype(np.uint8)


def build_textures(terrain: TerrainScene, extent_xy, *, seed: int = 0, margin: float = ROOM_MARGIN_M,
                   markers=(), plain_wall_section: bool = True) -> SceneTextures:
    """Build the room around everything in `extent_xy` and all textures, deterministic for `seed`.

    terrain: ground height and boxes. extent_xy: (N, 2+) world points (subject root, camera
    centres) the room must contain with `margin` metres to spare.
    markers: iterable of (x, y, radius_m, (r, g, b)) discs painted on the ground texture, e.g.
    for reprojection tests. plain_wall_section: paint one wall section without texture.
    """
    rng = np.random.default_rng(seed)
    pts = np.asarray(extent_xy, dtype=float)[:, :2]
    for b in terrain.boxes:
        pts = np.vstack([pts, b.corners()[:, :2]])
    lo = pts.min(axis=0) - margin
    hi = pts.max(axis=0) + margin
    g = float(terrain.ground_height)
    res_g = max(GROUND_RES_M, float((hi - lo).max()) / MAX_TEXTURE_PX)
    gw, gh = int(np.ceil((hi[0] - lo[0]) / res_g)), int(np.ceil((hi[1] - lo[1]) / res_g))
    ground_tex = procedural_texture(gh, gw, rng, (120, 115, 100), tiles_px=int(round(0.6 / res_g)),
                                    shape_density=0.6, max_shape_px=GROUND_MAX_SHAPE_PX)
    for (mx, my, mr, mcol) in markers:
        cx, cy = (mx - lo[0]) / res_g - 0.5, (my - lo[1]) / res_g - 0.5
        # shift=4: coordinates in 1/16 texel, so the marker centre is placed sub-texel exactly.
        cv2.circle(ground_tex, (int(round(cx * 16)), int(round(cy * 16))), int(round(mr / res_g * 16)),
                   tuple(int(c) for c in mcol), -1, cv2.LINE_AA, 4)
    ez, ex, ey = np.array([0.0, 0, 1]), np.array([1.0, 0, 0]), np.array([0.0, 1, 0])
    ground = _Plane(np.array([lo[0], lo[1], g]), ex, ey, res_g, _shade(ground_tex, ez), LABEL_GROUND)

    # Walls, counter-clockwise seen from above; U along the wall, V = -z so texture rows go
    # down the wall and U x V points into the room.
    corners = [np.array([lo[0], lo[1]]), np.array([hi[0], lo[1]]), np.array([hi[0], hi[1]]), np.array([lo[0], hi[1]])]
    walls = []
    wall_rgbs = [(150, 130, 110), (110, 125, 140), (140, 140, 120), (125, 110, 130)]
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        length = float(np.linalg.norm(b - a))
        U = np.r_[(b - a) / length, 0.0]
        V = -ez
        ww = int(np.ceil(length / WALL_RES_M))
        wh = int(np.ceil(WALL_HEIGHT_M / WALL_RES_M))
        tex = procedural_texture(wh, ww, rng, wall_rgbs[k], shape_density=0.8, tiles_px=int(round(2.0 / WALL_RES_M)))
        if plain_wall_section and k == 1:
            # A texture-free section (plain plaster) so some views have little to track.
            n = int(PLAIN_WALL_SECTION_M / WALL_RES_M)
            s0 = int(rng.integers(0, max(1, ww - n)))
            plain = np.full((wh, min(n, ww - s0), 3), 185, np.float32)
            plain += rng.standard_normal(plain.shape[:2] + (1,)).astype(np.float32)
            tex[:, s0:s0 + n] = np.clip(plain, 0, 255).astype(np.uint8)
        origin = np.r_[a, g + WALL_HEIGHT_M]
        inward = np.cross(U, V)
        walls.append(_Plane(origin, U, V, WALL_RES_M, _shade(tex, inward), LABEL_WALL))
    sky = _Plane(np.array([lo[0], lo[1], g + WALL_HEIGHT_M]), ey, ex, 1.0, None, LABEL_SKY)

    box_faces = []
    for b in terrain.boxes:
        c8 = b.corners()
        faces = []
        # Top: corners 4..7 ccw from above. Sides: bottom k, bottom k+1, top k+1, top k.
        quads = [c8[[4, 5, 6, 7]]] + [c8[[k, (k + 1) % 4, 4 + (k + 1) % 4, 4 + k]] for k in range(4)]
        for q in quads:
            U = q[1] - q[0]
            lu = float(np.linalg.norm(U))
            V = q[3] - q[0]
            lv = float(np.linalg.norm(V))
            U, V = U / lu, V / lv
            n = np.cross(U, V)
            # Make (U, V) right-handed with the outward normal.
            if n @ (q.mean(axis=0) - b.centre) < 0:
                V = -V
                origin = q[3]
            else:
                origin = q[0]
            tw, th = max(2, int(np.ceil(lu / BOX_RES_M))), max(2, int(np.ceil(lv / BOX_RES_M)))
            tex = procedural_texture(th, tw, rng, (170, 140, 95), shape_density=1.5)
            edge = max(2, int(0.01 / BOX_RES_M))  # dark edges make the box outline crisp
            tex[:edge], tex[-edge:], tex[:, :edge], tex[:, -edge:] = 60, 60, 60, 60
            plane = _Plane(origin, U, V, BOX_RES_M, _shade(tex, np.cross(U, V)), LABEL_BOX)
            faces.append((plane, q))
        box_faces.append(faces)
    return SceneTextures(terrain, (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])),
                         [ground] + walls + [sky], box_faces)


# ----------------------------------------------------------------------------- renderer

@dataclass
class RenderResult:
    """image (H, W, 3) uint8 RGB; depth (H, W) float32 metres along the optical axis;
    labels (H, W) uint8 (LABEL_*)."""

    image: np.ndarray
    depth: np.ndarray
    labels: np.ndarray


_IDX_SHIFT = np.array([[1.0, 0, -0.5], [0, 1.0, -0.5], [0, 0, 1.0]])
"""Corner-origin pixel coordinates -> array indices (OpenCV warps sample at integer indices)."""


def _body_primitives(joints: np.ndarray):
    """(24, 3) joints -> list of (A (3,), B (3,), radius, rgb) capsules; a sphere has A == B."""
    prims = []
    for j in range(1, NUM_JOINTS):
        name = [n for n, i in _J.items() if i == j][0]
        r, col = _BONE_STYLE[name]
        prims.append((joints[PARENTS[j]], joints[j], r, col))
    prims.append((joints[_J["left_hip"]], joints[_J["right_hip"]], HIP_BAR_RADIUS_M, TROUSERS_RGB))
    up = joints[_J["head"]] - joints[_J["neck"]]
    n = np.linalg.norm(up)
    up = up / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])
    hc = joints[_J["head"]] + HEAD_CENTRE_ABOVE_JOINT_M * up
    prims.append((hc, hc, HEAD_RADIUS_M, SKIN_RGB))
    return prims


def _intersect_capsule(ro, rd, A, B, r):
    """Ray parameters t (N,) of rays ro + t rd (rd (N, 3) unit) with a capsule; inf for a miss.

    Closed form (cylinder body, then the end spheres), after I. Quilez's capsule intersection.
    """
    ba = B - A
    oa = ro - A
    baba = float(ba @ ba)
    if baba < 1e-12:  # a sphere
        b = rd @ oa
        c = float(oa @ oa) - r * r
        h = b * b - c
        t = -b - np.sqrt(np.maximum(h, 0))
        return np.where((h > 0) & (t > 0), t, np.inf)
    bard = rd @ ba
    baoa = float(ba @ oa)
    rdoa = rd @ oa
    oaoa = float(oa @ oa)
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    hit = h >= 0
    sq = np.sqrt(np.maximum(h, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cyl = (-b - sq) / a
    y = baoa + t_cyl * bard
    body = hit & (a > 1e-9) & (y > 0) & (y < baba)
    oc = np.where((y <= 0)[:, None] | ~np.isfinite(y)[:, None], oa, ro - B)
    bb = np.einsum("ij,ij->i", rd, oc)
    cc = np.einsum("ij,ij->i", oc, oc) - r * r
    hh = bb * bb - cc
    t_cap = -bb - np.sqrt(np.maximum(hh, 0))
    t = np.where(body, t_cyl, np.where(hit & (hh > 0), t_cap, np.inf))
    return np.where(t > 0, t, np.inf)


class Renderer:
    """Renders SceneTextures with a subject; one instance per scene and image size."""

    def __init__(self, scene: SceneTextures, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT):
        self.scene = scene
        self.W, self.H = int(width), int(height)
        self._u = (np.arange(self.W, dtype=np.float32) + 0.5)[None, :]
        self._v = (np.arange(self.H, dtype=np.float32) + 0.5)[:, None]
        t = np.linspace(0, 1, self.H, dtype=np.float32)[:, None]
        self._sky_rows = SKY_RGB_TOP * (1 - t) + SKY_RGB_HORIZON * t  # (H, 3), by image row

    # -- planes
    def _inv_depth(self, plane: _Plane, M: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, float]:
        """Coefficients (3,) of 1/z = a0 u + a1 v + a2 for a plane, and n.(O - c)."""
        n = plane.normal
        dist = float(n @ (plane.origin - c))
        return (M.T @ n) / dist if abs(dist) > 1e-9 else np.zeros(3), dist

    def _homography(self, plane: _Plane, K, R, c, x0=0, y0=0) -> np.ndarray:
        """Texture indices (col, row, 1) -> image array indices, offset by (x0, y0)."""
        r = plane.res
        Mw = np.stack([r * plane.U, r * plane.V, plane.origin + 0.5 * r * (plane.U + plane.V) - c], axis=1)
        off = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]])
        return off @ _IDX_SHIFT @ K @ R.T @ Mw

    def _warp(self, plane: _Plane, K, R, c, x0, y0, x1, y1) -> np.ndarray:
        H = self._homography(plane, K, R, c, x0, y0)
        return cv2.warpPerspective(plane.texture, H, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                   borderMode=plane.border)

    def render(self, T_world_camera, K, joints=None) -> RenderResult:
        """Render one frame.

        T_world_camera: (4, 4) camera-to-world pose (OpenCV optical frame).
        K: (3, 3) intrinsics for this image size. joints: (24, 3) subject joints in world
        metres, or None for an empty scene.
        """
        T = np.asarray(T_world_camera, dtype=float)
        K = np.asarray(K, dtype=float)
        R, c = T[:3, :3], T[:3, 3]
        M = R @ np.linalg.inv(K)  # pixel (u, v, 1) -> world ray with camera-z component 1
        H, W = self.H, self.W
        img = np.empty((H, W, 3), np.uint8)
        labels = np.empty((H, W), np.uint8)

        # Background: the room surface each ray leaves through = largest positive 1/z.
        planes = self.scene.background
        inv = np.empty((len(planes), H, W), np.float32)
        for k, p in enumerate(planes):
            a, _ = self._inv_depth(p, M, c)
            inv[k] = (a[1] * self._v + a[2]).astype(np.float32) + np.float32(a[0]) * self._u
        which = np.argmax(inv, axis=0)
        invbuf = np.take_along_axis(inv, which[None], axis=0)[0]
        for k, p in enumerate(planes):
            mask = which == k
            rows = np.flatnonzero(mask.any(axis=1))
            if rows.size == 0:
                continue
            cols = np.flatnonzero(mask.any(axis=0))
            y0, y1, x0, x1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
            sub = mask[y0:y1, x0:x1]
            if p.texture is None:
                patch = np.broadcast_to(self._sky_rows[y0:y1, None, :], (y1 - y0, x1 - x0, 3)).astype(np.uint8)
            else:
                patch = self._warp(p, K, R, c, x0, y0, x1, y1)
            np.copyto(img[y0:y1, x0:x1], patch, where=sub[..., None])
            labels[y0:y1, x0:x1][sub] = p.label

        self._render_boxes(img, labels, invbuf, K, R, c, M)
        if joints is not None:
            self._render_body(img, labels, invbuf, np.asarray(joints, dtype=float), K, R, c, M)
        depth = 1.0 / np.maximum(invbuf, 1e-6)
        return RenderResult(img, depth.astype(np.float32), labels)

    def _render_boxes(self, img, labels, invbuf, K, R, c, M):
        for faces in self.scene.box_faces:
            for plane, quad in faces:
                if plane.normal @ (c - quad[0]) <= 0:  # back face
                    continue
                pc = (quad - c) @ R  # camera coordinates
                poly = _clip_near(pc, NEAR_M)
                if len(poly) < 3:
                    continue
                uv = (poly[:, :2] / poly[:, 2:3]) @ K[:2, :2].T + K[:2, 2] - 0.5  # array indices
                x0 = max(0, int(np.floor(uv[:, 0].min())))
                x1 = min(self.W, int(np.ceil(uv[:, 0].max())) + 1)
                y0 = max(0, int(np.floor(uv[:, 1].min())))
                y1 = min(self.H, int(np.ceil(uv[:, 1].max())) + 1)
                if x1 <= x0 or y1 <= y0:
                    continue
                mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
                pts = np.round((uv - [x0, y0]) * 16).astype(np.int32)
                cv2.fillConvexPoly(mask, pts, 1, cv2.LINE_8, 4)
                a, _ = self._inv_depth(plane, M, c)
                inv = (a[0] * self._u[:, x0:x1] + a[1] * self._v[y0:y1] + a[2]).astype(np.float32)
                sub = (mask > 0) & (inv > invbuf[y0:y1, x0:x1])
                if not sub.any():
                    continue
                patch = self._warp(plane, K, R, c, x0, y0, x1, y1)
                np.copyto(img[y0:y1, x0:x1], patch, where=sub[..., None])
                labels[y0:y1, x0:x1][sub] = LABEL_BOX
                invbuf[y0:y1, x0:x1][sub] = inv[sub]

    def _render_body(self, img, labels, invbuf, joints, K, R, c, M):
        if joints.shape != (NUM_JOINTS, 3):
            raise ValueError(f"joints must be ({NUM_JOINTS}, 3), got {joints.shape}")
        if not np.isfinite(joints).all():
            return
        f = K[0, 0]
        for A, B, r, col in _body_primitives(joints):
            ends = (np.stack([A, B]) - c) @ R
            if ends[:, 2].min() < r + NEAR_M:
                continue  # touching the lens: not drawn rather than drawn wrong
            uv = ends[:, :2] / ends[:, 2:3] * f + K[:2, 2]
            rpx = r * f / ends[:, 2].min() + 2
            x0 = max(0, int(np.floor(uv[:, 0].min() - rpx)))
            x1 = min(self.W, int(np.ceil(uv[:, 0].max() + rpx)))
            y0 = max(0, int(np.floor(uv[:, 1].min() - rpx)))
            y1 = min(self.H, int(np.ceil(uv[:, 1].max() + rpx)))
            if x1 <= x0 or y1 <= y0:
                continue
            uu, vv = np.meshgrid(self._u[0, x0:x1], self._v[y0:y1, 0])
            pix = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size, np.float32)], axis=1).astype(float)
            d = pix @ M.T
            dn = np.linalg.norm(d, axis=1)
            rd = d / dn[:, None]
            t = _intersect_capsule(c, rd, A, B, r)
            hit = np.isfinite(t)
            if not hit.any():
                continue
            inv = np.zeros_like(t)
            inv[hit] = dn[hit] / t[hit]  # 1/z: z = t (rd . forward) = t / |d| as d has camera-z 1
            cur = invbuf[y0:y1, x0:x1].ravel()
            win = hit & (inv > cur)
            if not win.any():
                continue
            p = c + t[win, None] * rd[win]
            ba = B - A
            baba = float(ba @ ba)
            hpar = np.clip(((p - A) @ ba) / baba, 0, 1) if baba > 1e-12 else np.zeros(len(p))
            nrm = (p - A - hpar[:, None] * ba) / r
            shade = AMBIENT + DIFFUSE * np.clip(nrm @ LIGHT_DIR, 0, None)
            rgb = np.clip(np.asarray(col, float)[None] * shade[:, None], 0, 255).astype(np.uint8)
            idx = np.flatnonzero(win)
            rr, cc_ = idx // (x1 - x0) + y0, idx % (x1 - x0) + x0
            img[rr, cc_] = rgb
            labels[rr, cc_] = LABEL_BODY
            invbuf[rr, cc_] = inv[win]


def _clip_near(pc: np.ndarray, near: float) -> np.ndarray:
    """Clip a convex polygon (N, 3) in camera coordinates to z >= near (Sutherland-Hodgman)."""
    out = []
    n = len(pc)
    for i in range(n):
        p, q = pc[i], pc[(i + 1) % n]
        pin, qin = p[2] >= near, q[2] >= near
        if pin:
            out.append(p)
        if pin != qin:
            s = (near - p[2]) / (q[2] - p[2])
            out.append(p + s * (q - p))
    return np.array(out) if out else np.zeros((0, 3))
