"""The meshcat scene of a skeleton, its goals, the camera and the video frame.

Frames and axes (the one place they are converted):

* **world**: the URDF's world frame (z up for humim's models; any ``Skeleton.up`` is turned to +z).
* **scene**: meshcat's ``/meshcat`` frame, z up. meshcat's JavaScript rotates the three.js scene by
  ``rotateX(-pi/2)``, so a scene point (x, y, z) is drawn at three.js (x, z, -y) (y up):
  :func:`scene_to_threejs`. meshcat 0.3.2's orbit camera always looks at the scene origin, so the
  content is moved there: ``T_scene_world`` (:attr:`SkeletonScene.T_scene_world`) rotates ``up``
  to +z and subtracts the centre of the skeleton and the video plane.
* **OpenCV camera** (x right, y down, z forward) vs **three.js object/plane** axes (x right,
  y up, normal +z towards the viewer): ``R_CV_GL = diag(1, -1, -1)`` maps one to the other
  (:data:`R_CV_GL`). A ``PlaneGeometry`` with texture coordinates (0, 0) bottom-left shows an
  OpenCV image upright when its frame is ``T_world_cam @ R_CV_GL``; pixel (u, v) sits at plane
  coordinates ``((u + 0.5) / W - 0.5) * w, (0.5 - (v + 0.5) / H) * h`` (:func:`pixel_to_plane`).

All numbers sent are Python floats (meshcat rejects float32). Commands are the dicts meshcat's
``lower()`` produces; :class:`SkeletonScene` returns them and the caller sends them.
"""

from __future__ import annotations

import base64
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

with warnings.catch_warnings():  # pyzmq's deprecation warning on meshcat import (meshcat #136)
    warnings.simplefilter("ignore", DeprecationWarning)
    import meshcat.geometry as mg

from ..camera import Camera
from ..exceptions import InvalidParameter
from ..skeleton import Skeleton

#: OpenCV camera axes (x right, y down, z forward) -> OpenGL/three.js camera axes (x right, y up, z back).
R_CV_GL = np.diag([1.0, -1.0, -1.0])
#: meshcat's scene -> three.js world rotation (the JS does ``scene.rotateX(-Math.PI / 2)``).
R_THREEJS_SCENE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])

ROOT = "/meshcat/humim"
#: Farthest the video plane is put when the scene is seen through the camera [m] (meshcat's camera sees to 100 m).
THROUGH_CAMERA_MAX_DEPTH = 50.0


def scene_to_threejs(p: np.ndarray) -> np.ndarray:
    """Scene point(s) (..., 3), z up -> three.js world coordinates (y up): (x, z, -y)."""
    return np.asarray(p, dtype=float) @ R_THREEJS_SCENE.T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3x3 rotation taking unit vector a onto unit vector b (Rodrigues; a half turn for a = -b)."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def pixel_to_plane(uv: np.ndarray, width_px: int, height_px: int, plane_w: float, plane_h: float) -> np.ndarray:
    """Plane-local coordinates (..., 3) [m] (z = 0) of pixel centres (..., 2) on a w x h plane."""
    uv = np.asarray(uv, dtype=float)
    x = ((uv[..., 0] + 0.5) / width_px - 0.5) * plane_w
    y = (0.5 - (uv[..., 1] + 0.5) / height_px) * plane_h
    return np.stack([x, y, np.zeros_like(x)], axis=-1)


def image_plane_pose(camera: Camera, depth: float) -> tuple[np.ndarray, float, float]:
    """(T_world_plane 4x4, w, h) of the camera's image plane at ``depth`` m (the frustum's base).

    Through this plane each pixel lies on its own viewing ray (principal point respected), so
    ``camera.project(T_world_plane @ pixel_to_plane(uv))`` gives back ``uv``.
    """
    K = camera.K
    w = depth * camera.width / K[0, 0]
    h = depth * camera.height / K[1, 1]
    # plane centre in camera coordinates: the image centre pixel ((W-1)/2, (H-1)/2) at this depth
    cx, cy = (camera.width - 1) / 2, (camera.height - 1) / 2
    c_cam = np.array([(cx - K[0, 2]) * depth / K[0, 0], (cy - K[1, 2]) * depth / K[1, 1], depth])
    T_cam_plane = np.eye(4)
    T_cam_plane[:3, :3] = R_CV_GL
    T_cam_plane[:3, 3] = c_cam
    return camera.T_world_cam @ T_cam_plane, w, h


# ---------------------------------------------------------------------- meshcat elements
class PlaneGeometry(mg.Geometry):
    """three.js ``PlaneGeometry`` (missing from meshcat-python 0.3.2): w x h in the xy plane, normal +z."""

    def __init__(self, width: float, height: float, width_segments: int = 1, height_segments: int = 1) -> None:
        super().__init__()
        self.width, self.height = float(width), float(height)
        self.width_segments, self.height_segments = int(width_segments), int(height_segments)

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {
            "uuid": self.uuid,
            "type": "PlaneGeometry",
            "width": self.width,
            "height": self.height,
            "widthSegments": self.width_segments,
            "heightSegments": self.height_segments,
        }


class SphereGeometry(mg.Geometry):
    """three.js ``SphereGeometry`` with a chosen tessellation (meshcat's ``Sphere`` is 20 x 20)."""

    def __init__(self, radius: float, width_segments: int = 12, height_segments: int = 8) -> None:
        super().__init__()
        self.radius = float(radius)
        self.width_segments, self.height_segments = int(width_segments), int(height_segments)

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {
            "uuid": self.uuid,
            "type": "SphereGeometry",
            "radius": self.radius,
            "widthSegments": self.width_segments,
            "heightSegments": self.height_segments,
        }


class CylinderGeometry(mg.Geometry):
    """three.js ``CylinderGeometry`` along y, open-ended, chosen tessellation (meshcat's has 50 sides)."""

    def __init__(self, height: float, radius: float, radial_segments: int = 12) -> None:
        super().__init__()
        self.height, self.radius, self.radial_segments = float(height), float(radius), int(radial_segments)

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {
            "uuid": self.uuid,
            "type": "CylinderGeometry",
            "radiusTop": self.radius,
            "radiusBottom": self.radius,
            "height": self.height,
            "radialSegments": self.radial_segments,
            "openEnded": True,
        }


class JpegImage(mg.Image):
    """A JPEG texture image (Chromium decodes JPEG data URIs several times faster than PNG)."""

    def __init__(self, data: bytes) -> None:
        super().__init__()
        self.data = data

    def lower(self, object_data: Any) -> dict[str, Any]:
        return {
            "uuid": self.uuid,
            "url": "data:image/jpeg;base64," + base64.b64encode(self.data).decode("ascii"),
        }


def encode_jpeg(image_bgr: np.ndarray, quality: int = 80, max_width: int | None = 640) -> bytes:
    """JPEG bytes of a BGR uint8 image, downscaled to ``max_width`` px if wider."""
    import cv2

    img = np.asarray(image_bgr)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    if img.dtype != np.uint8:
        img = np.clip(img, 0, 255).astype(np.uint8)
    if max_width is not None and img.shape[1] > max_width:
        s = max_width / img.shape[1]
        img = cv2.resize(img, (max_width, max(1, round(img.shape[0] * s))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def set_object(path: str, obj: mg.Object) -> dict[str, Any]:
    """Lowered ``set_object`` command."""
    return {"type": "set_object", "object": obj.lower(), "path": path}


def set_transform(path: str, T: np.ndarray) -> dict[str, Any]:
    """Lowered ``set_transform`` command (column-major 4x4, Python floats)."""
    return {
        "type": "set_transform",
        "path": path,
        "matrix": [float(v) for v in np.asarray(T, float).T.ravel()],
    }


def set_property(path: str, key: str, value: Any) -> dict[str, Any]:
    """Lowered ``set_property`` command."""
    return {"type": "set_property", "path": path, "property": key, "value": value}


def delete(path: str) -> dict[str, Any]:
    """Lowered ``delete`` command."""
    return {"type": "delete", "path": path}


def _translation(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = p
    return T


def _segment_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Placement of a y-axis cylinder (three.js) centred between a and b, y along b - a."""
    T = np.eye(4)
    d = b - a
    if np.linalg.norm(d) > 1e-9:
        T[:3, :3] = rotation_between(np.array([0.0, 1.0, 0.0]), d)
    T[:3, 3] = 0.5 * (a + b)
    return T


# ---------------------------------------------------------------------- scene
@dataclass(frozen=True)
class SceneStyle:
    """Colours (0xRRGGBB), sizes [m] and image settings of the scene."""

    skeleton_color: int = 0xFF8000
    truth_color: int = 0x20C040
    truth_opacity: float = 0.7
    truth_wireframe: bool = True  # a wire cage over the estimate's solids
    goal_color: int = 0xFF00FF
    keypoint_color: int = 0xFFE000
    joint_color: int = 0xC04000
    camera_color: int = 0x202020
    joint_radius: float = 0.022
    keypoint_radius: float = 0.018
    goal_radius: float = 0.03
    frustum_depth: float = 0.35
    view_azimuth_deg: float = -30.0
    view_elevation_deg: float = 20.0
    fit_camera: bool = False  # start far enough back to see the camera's frustum too
    view_margin: float = 1.5  # start view distance / content radius, times 1/tan(fov/2)
    limb_opacity: float = 1.0  # < 1 shows the joint spheres inside, but software WebGL renders ~1.6x slower
    material: str = "lambert"  # "lambert" (per-vertex light: cheap in software WebGL) or "phong"
    plane_height: float | None = None  # video plane height [m]; None: the skeleton's height
    plane_gap: float = 0.15
    jpeg_quality: int = 80
    max_image_width: int = 640
    show_grid: bool = True


@dataclass
class _Structure:
    joint_ids: list[int] = field(default_factory=list)  # pinocchio joints with a node


class SkeletonScene:
    """Builds meshcat commands for a skeleton (and optionally camera, video frame, truth, goals).

    Layout: one node per Pinocchio joint that carries geometry (``<root>/<kind>/j<id>``) whose
    transform is the joint placement ``oMi``; limbs (cylinder + end spheres), joint spheres and
    keypoint spheres are static children, so a pose update is one transform per such joint.
    The video plane stands beside the skeleton, parallel to the camera's image plane and upright
    as the camera sees it; the camera is drawn as its frustum. Further ``cameras`` (the other views of a
    multi-camera clip) get their frustums at their own poses and their frames on planes in a row beside
    the first one (``<root>/frame<i>/image``, i = 1, 2, ...; :meth:`frame_command` with ``view=i``). With
    ``through_camera`` the plane is instead the camera's image plane far behind the person (every pixel on
    its viewing ray), to be seen from the camera's centre (:meth:`camera_view`; ``humim init``): the
    skeleton then lies over its projection in the image.

    Not thread-safe (owns a copy of the skeleton's Pinocchio data).
    """

    def __init__(
        self,
        skeleton: Skeleton,
        camera: Camera | None = None,
        *,
        style: SceneStyle | None = None,
        root: str = ROOT,
        through_camera: bool = False,
        cameras: Sequence[Camera] = (),
    ) -> None:
        if through_camera and camera is None:
            raise InvalidParameter("SkeletonScene(through_camera=True) needs a camera")
        if cameras and (camera is None or through_camera):
            raise InvalidParameter("SkeletonScene(cameras=...) needs a first camera and no through_camera view")
        self.skeleton = skeleton.copy()
        self.camera = camera
        self.cameras = list(cameras)
        #: per further camera, (T_world_plane 4x4, width, height [m]) of its video plane
        self.extra_planes: list[tuple[np.ndarray, float, float]] = []
        self.through_camera = through_camera
        self.style = style or SceneStyle()
        self.root = root
        self.image_path = f"{root}/frame/image"
        self._n_goals = 0
        model = self.skeleton.model
        up = self.skeleton.up
        R_up = rotation_between(up, np.array([0.0, 0.0, 1.0]))
        q0 = self.skeleton.rest()
        self.skeleton.forward(q0)
        A, B, _ = self.skeleton._limb_segments_from_data()
        pts = [A, B, np.array([self.skeleton.data.oMi[j].translation for j in range(model.njoints)])]
        P = np.concatenate([p.reshape(-1, 3) for p in pts])
        lo, hi = P.min(0), P.max(0)
        self.skeleton_center = 0.5 * (lo + hi)
        extent_up = float(np.ptp(P @ up)) if len(P) else 1.0
        self.plane_w = self.plane_h = 0.0
        self.T_world_plane = np.eye(4)
        content = [P]
        if camera is not None and through_camera:
            # the video frame far behind the person, each pixel on its own viewing ray: seen from the
            # camera's centre the skeleton's projection lines up with the image
            depth = float(np.clip(2.0 * camera.depth(P).max() + 1.0, 2.0, THROUGH_CAMERA_MAX_DEPTH))
            T, w, h = image_plane_pose(camera, depth)
            self.plane_w, self.plane_h, self.T_world_plane = float(w), float(h), T
            content.append(T[:3, 3][None])
        elif camera is not None:
            h = self.style.plane_height or max(extent_up, 0.5)
            w = h * camera.width / camera.height
            self.plane_h, self.plane_w = float(h), float(w)
            right = camera.R[0]  # camera x axis in world
            # half-width of the skeleton seen along the camera's right axis
            half = 0.5 * float(np.ptp(P @ right)) if len(P) else 0.3
            centre = self.skeleton_center + right * (half + self.style.plane_gap + 0.5 * w)
            T = np.eye(4)
            T[:3, :3] = camera.R.T @ R_CV_GL  # plane axes: x = cam x, y = -cam y, z = -cam z
            T[:3, 3] = centre
            self.T_world_plane = T
            corners = np.array([[sx * w / 2, sy * h / 2, 0.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
            content.append((corners @ T.T)[:, :3])
            prev_w = w
            for cam in self.cameras:  # the other views' planes in a row beside the first, parallel to it
                wi = h * cam.width / cam.height
                centre = centre + right * (0.5 * prev_w + self.style.plane_gap + 0.5 * wi)
                Ti = T.copy()
                Ti[:3, 3] = centre
                self.extra_planes.append((Ti, float(wi), float(h)))
                ci = np.array([[sx * wi / 2, sy * h / 2, 0.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
                content.append((ci @ Ti.T)[:, :3])
                prev_w = wi
        C = np.concatenate(content)
        self.center = 0.5 * (C.min(0) + C.max(0))
        self.radius = float(np.linalg.norm(C - self.center, axis=1).max())
        self.T_scene_world = np.eye(4)
        self.T_scene_world[:3, :3] = R_up
        self.T_scene_world[:3, 3] = -R_up @ self.center
        # nodes: joints carrying limbs, keypoints or joint spheres
        frames = model.frames
        self._joint_items: dict[int, list[tuple[str, mg.Geometry, np.ndarray, str]]] = {}

        def add(j: int, name: str, geom: mg.Geometry, T: np.ndarray, kind: str) -> None:
            self._joint_items.setdefault(j, []).append((name, geom, T, kind))

        for limb in self.skeleton.limbs:
            fr = frames[self.skeleton.frame_id(limb.frame)]
            jMf = fr.placement.homogeneous
            a = jMf[:3, :3] @ limb.start + jMf[:3, 3]
            b = jMf[:3, :3] @ limb.end + jMf[:3, 3]
            length = float(np.linalg.norm(b - a))
            if length > 1e-6:
                add(
                    fr.parentJoint,
                    f"limb_{limb.name}",
                    CylinderGeometry(length, limb.radius),
                    _segment_transform(a, b),
                    "limb",
                )
            add(fr.parentJoint, f"cap0_{limb.name}", SphereGeometry(limb.radius), _translation(a), "limb")
            add(fr.parentJoint, f"cap1_{limb.name}", SphereGeometry(limb.radius), _translation(b), "limb")
        seen: dict[int, list[np.ndarray]] = {}
        for j in range(1, model.njoints):
            parent = model.parents[j]
            p = model.jointPlacements[j].translation.copy()
            if any(np.linalg.norm(p - s) < 1e-3 for s in seen.get(parent, [])):
                continue
            seen.setdefault(parent, []).append(p)
            add(
                parent,
                f"joint_{model.names[j]}",
                SphereGeometry(self.style.joint_radius),
                _translation(p),
                "joint",
            )
        for name, fname in self.skeleton.keypoints.items():
            fr = frames[self.skeleton.frame_id(fname)]
            add(
                fr.parentJoint,
                f"kp_{name}",
                SphereGeometry(self.style.keypoint_radius),
                _translation(fr.placement.translation),
                "keypoint",
            )
        self.node_joints = sorted(self._joint_items)

    def _material(self, color: int, opacity: float = 1.0, on_top: bool = False, wireframe: bool = False) -> mg.Material:
        cls = mg.MeshPhongMaterial if self.style.material == "phong" else mg.MeshLambertMaterial
        extra = {"depthTest": False, "depthWrite": False} if on_top else {}
        return cls(color=color, opacity=opacity, transparent=opacity < 1 or on_top, wireframe=wireframe, **extra)

    # ------------------------------------------------------------------ setup
    def viewpoint(self) -> np.ndarray:
        """Where meshcat's orbit camera goes (scene coordinates); seen through the camera, its centre.

        From the video camera's side, turned ``view_azimuth`` about the up axis and raised by
        ``view_elevation`` so the frustum is seen obliquely, far enough to fit the skeleton, the
        video plane and the camera centre.
        """
        fov = math.radians(75.0)  # meshcat's default PerspectiveCamera (vertical field of view)
        R = self.T_scene_world[:3, :3]
        if self.through_camera and self.camera is not None:  # at the camera's centre (camera_view())
            return R @ (self.camera.center - self.center)
        dist = self.style.view_margin * self.radius
        if self.camera is not None:
            d = R @ (self.camera.center - self.center)
            # the camera is usually metres away: include (some of) it in the view
            dist = max(dist, (1.05 if self.style.fit_camera else 0.55) * float(np.linalg.norm(d)))
        else:
            d = R @ np.array([1.0, 0.0, 0.0])
        az = math.atan2(d[1], d[0]) + math.radians(self.style.view_azimuth_deg)
        el = math.radians(self.style.view_elevation_deg)
        direction = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return direction * (dist / math.tan(fov / 2))

    def setup_commands(self) -> list[dict[str, Any]]:
        """Commands that create the whole scene (skeleton, truth, camera, plane, grid, viewpoint)."""
        st = self.style
        cmds: list[dict[str, Any]] = [delete(self.root)]
        cmds.append(set_transform(self.root, self.T_scene_world))
        for kind, color, opacity in (
            ("skeleton", st.skeleton_color, st.limb_opacity),
            ("truth", st.truth_color, st.truth_opacity),
        ):
            for j in self.node_joints:
                for name, geom, T, item_kind in self._joint_items[j]:
                    c = {
                        "limb": color,
                        "joint": st.joint_color if kind == "skeleton" else color,
                        "keypoint": st.keypoint_color if kind == "skeleton" else color,
                    }[item_kind]
                    op = opacity if item_kind == "limb" or kind == "truth" else 1.0
                    # keypoints are markers drawn over the limbs (no depth test)
                    mat = self._material(
                        color=c,
                        opacity=op,
                        on_top=item_kind == "keypoint" and kind == "skeleton",
                        wireframe=kind == "truth" and st.truth_wireframe,
                    )
                    path = f"{self.root}/{kind}/j{j}/{name}"
                    cmds.append(set_object(path, mg.Mesh(geom, mat)))
                    cmds.append(set_transform(path, T))
        cmds.append(set_property(f"{self.root}/truth", "visible", False))
        if self.camera is not None:
            if not self.through_camera:  # (seen from the camera, its frustum is a dot)
                cmds += self._camera_commands()
            cmds.append(set_transform(f"{self.root}/frame", self.T_world_plane))
            blank = np.full((self.camera.height, self.camera.width, 3), 40, np.uint8)
            cmds.append(self.frame_command(blank))
            for i, (cam, (Ti, _, _)) in enumerate(zip(self.cameras, self.extra_planes, strict=True), start=1):
                cmds += self._camera_commands(cam, f"{self.root}/camera{i}/frustum")
                cmds.append(set_transform(f"{self.root}/frame{i}", Ti))
                cmds.append(self.frame_command(np.full((cam.height, cam.width, 3), 40, np.uint8), view=i))
        # meshcat's grid and axes at the world origin / floor
        cmds.append(set_transform("/Grid", self.T_scene_world))
        cmds.append(set_transform("/Axes", self.T_scene_world))
        cmds.append(set_property("/Grid", "visible", bool(st.show_grid) and not self.through_camera))
        if self.through_camera:
            cmds.append(set_property("/Axes", "visible", False))
        cmds.append(
            set_property(
                "/Cameras/default/rotated/<object>",
                "position",
                [float(v) for v in scene_to_threejs(self.viewpoint())],
            )
        )
        return cmds

    def camera_view(self) -> dict[str, Any]:
        """How a page looks through the clip's camera (three.js world coordinates, y up).

        ``eye`` is the camera centre, ``target`` the video plane's centre, ``up`` the image's up
        direction; ``fov_x_deg`` / ``fov_y_deg`` the camera's fields of view; ``plane`` the video
        plane's scene path and ``plane_size`` its width and height [m]; ``width`` / ``height`` the
        image size [px]. A pixel (u, v) sits at plane coordinates :func:`pixel_to_plane`.
        """
        cam = self.camera
        if cam is None:
            raise InvalidParameter("camera_view() needs a scene with a camera")
        R, t = self.T_scene_world[:3, :3], self.T_scene_world[:3, 3]

        def to3(p: np.ndarray) -> list[float]:
            return [float(v) for v in scene_to_threejs(R @ p + t)]

        K = cam.K
        return {
            "eye": to3(cam.center),
            "target": to3(self.T_world_plane[:3, 3]),
            "up": [float(v) for v in scene_to_threejs(R @ -cam.R[1])],
            "fov_x_deg": math.degrees(2 * math.atan(0.5 * cam.width / K[0, 0])),
            "fov_y_deg": math.degrees(2 * math.atan(0.5 * cam.height / K[1, 1])),
            "plane": self.image_path,
            "plane_size": [self.plane_w, self.plane_h],
            "width": cam.width,
            "height": cam.height,
        }

    def _camera_commands(self, camera: Camera | None = None, path: str | None = None) -> list[dict[str, Any]]:
        cam = camera or self.camera
        assert cam is not None
        T_plane, w, h = image_plane_pose(cam, self.style.frustum_depth)
        corners_px = np.array(
            [[0, 0], [cam.width - 1, 0], [cam.width - 1, cam.height - 1], [0, cam.height - 1]], float
        ) + np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
        local = pixel_to_plane(corners_px, cam.width, cam.height, w, h)
        world = (np.c_[local, np.ones(4)] @ T_plane.T)[:, :3]
        c = cam.center
        segs = []
        for i in range(4):
            segs += [c, world[i], world[i], world[(i + 1) % 4]]
        # a small "up" tick: the image top edge's midpoint pushed outwards
        top_mid = 0.5 * (world[0] + world[1])
        segs += [top_mid, top_mid - cam.R[1] * 0.25 * h]
        verts = np.array(segs, dtype=np.float32).T  # meshcat packs float32 vertex arrays itself
        lines = mg.LineSegments(mg.PointsGeometry(verts), mg.LineBasicMaterial(color=self.style.camera_color))
        return [set_object(path or f"{self.root}/camera/frustum", lines)]

    # ------------------------------------------------------------------ updates
    def _node_transforms(self, kind: str, q: np.ndarray) -> list[dict[str, Any]]:
        sk = self.skeleton
        sk.forward(sk.check_q(q))
        oMi = sk.data.oMi
        return [set_transform(f"{self.root}/{kind}/j{j}", oMi[j].homogeneous) for j in self.node_joints]

    def pose_commands(self, q: np.ndarray) -> list[dict[str, Any]]:
        """Set the estimated skeleton to joint vector q (nq,) [rad]."""
        return self._node_transforms("skeleton", q)

    def truth_commands(self, q: np.ndarray | None) -> list[dict[str, Any]]:
        """Show the ground-truth skeleton at q (or hide it for None)."""
        if q is None:
            return [set_property(f"{self.root}/truth", "visible", False)]
        return [set_property(f"{self.root}/truth", "visible", True), *self._node_transforms("truth", q)]

    def goal_commands(self, goals: Mapping[str, np.ndarray] | Sequence[Any] | None) -> list[dict[str, Any]]:
        """Spheres at the goal positions (world, m): a mapping name -> (3,), or objects with ``.target``."""
        points = goal_points(goals)
        cmds: list[dict[str, Any]] = []
        for i, p in enumerate(points):
            path = f"{self.root}/goals/g{i}"
            if i >= self._n_goals:
                mat = self._material(color=self.style.goal_color)
                cmds.append(set_object(path, mg.Mesh(SphereGeometry(self.style.goal_radius), mat)))
            cmds.append(set_transform(path, _translation(p)))
        for i in range(len(points), self._n_goals):
            cmds.append(delete(f"{self.root}/goals/g{i}"))
        self._n_goals = len(points)
        return cmds

    def encode(self, image_bgr: np.ndarray) -> bytes:
        """JPEG bytes of a video frame with this scene's quality and size settings."""
        return encode_jpeg(image_bgr, self.style.jpeg_quality, self.style.max_image_width)

    def view_image_path(self, view: int = 0) -> str:
        """Scene path of view ``view``'s video plane (0: the first camera's, :attr:`image_path`)."""
        return self.image_path if view == 0 else f"{self.root}/frame{view}/image"

    def frame_command(self, image_bgr: np.ndarray | bytes, view: int = 0) -> dict[str, Any]:
        """Replace a video plane's texture (BGR uint8 image, or JPEG bytes): the first camera's (``view`` 0) or
        further camera ``view``'s (1, 2, ...)."""
        data = (
            image_bgr
            if isinstance(image_bgr, bytes | bytearray)
            else encode_jpeg(image_bgr, self.style.jpeg_quality, self.style.max_image_width)
        )
        if view == 0:
            w, h = self.plane_w, self.plane_h
        elif 1 <= view <= len(self.extra_planes):
            _, w, h = self.extra_planes[view - 1]
        else:
            raise InvalidParameter(f"view {view} outside 0..{len(self.extra_planes)} (the scene's cameras)")
        mat = mg.MeshBasicMaterial(map=mg.ImageTexture(image=JpegImage(bytes(data))))
        return set_object(self.view_image_path(view), mg.Mesh(PlaneGeometry(w, h), mat))


def goal_points(goals: Mapping[str, Any] | Sequence[Any] | None) -> list[np.ndarray]:
    """World positions (3,) of goals given as name -> position, positions, or objects with ``.target``."""
    if goals is None:
        return []
    items = list(goals.values()) if isinstance(goals, Mapping) else list(goals)
    out = []
    for g in items:
        target = getattr(g, "target", g)
        p = np.asarray(target, dtype=float).reshape(-1)
        if p.shape == (3,) and np.all(np.isfinite(p)):
            out.append(p)
    return out
