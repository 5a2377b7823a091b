"""Scenes: an MJCF model, its pose space, its silhouette parts, its shape parameters and its cameras.

``load_scene`` accepts a built-in name (``hand``, ``body``: a scene description under ``scenes/``), a
scene description ``.json``, or any MJCF ``.xml``. A scene description is data: the MJCF file, pose-space
overrides (bounds and steps in degrees or metres, levels as name patterns), shape segments, a camera rig
and scripted motions. A bare MJCF gets derived bounds and levels, one segment per moving body (bodies
sharing a mesh asset share one, named ``a+b``), and an automatic rig around the model.

What counts as silhouette: geoms in groups 0-2 (MuJoCo's visible default) with non-zero alpha on bodies
that move (not welded to the world), so floors and scenery never show in a silhouette.
"""

from __future__ import annotations

import copy
import json
import re
import warnings
import xml.etree.ElementTree as ElementTree
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from silenv.core.exceptions import CalibrationError, SceneError, SilenvWarning
from silenv.model.cameras import Camera, CameraRig, rig_from_mjcf
from silenv.model.kinematics import Kinematics
from silenv.model.pose_space import PoseSpace
from silenv.model.shape import ShapeParameters

__all__ = ["Scene", "load_scene", "check_scene_name", "available_scenes", "scripted_motions", "scene_files",
           "SceneError"]

_CALIBRATION_SUFFIXES = {".yaml", ".yml", ".xml", ".json", ".gz"}
_SILHOUETTE_GROUPS = (0, 1, 2)


def _scenes_dir() -> Path:
    return Path(str(resources.files("silenv.scenes")))


def available_scenes() -> list[str]:
    """Names of the built-in scenes (scene descriptions shipped in ``scenes/``)."""
    return sorted(p.stem for p in _scenes_dir().glob("*.json"))


def scripted_motions() -> dict[str, list[str]]:
    """The scripted motions of each built-in scene, by scene name, read without loading the models."""
    return {name: list(_load_description(_scenes_dir() / f"{name}.json").get("sequences", {}))
            for name in available_scenes()}


class Scene:
    """A loaded model with everything needed to pose it and see it."""

    def __init__(self, model: mujoco.MjModel, name: str, description: Mapping[str, Any] | None = None,
                 mjcf_path: Path | None = None):
        description = dict(description or {})
        self.name = name
        self.model = model
        self.mjcf_path = mjcf_path
        self.description = description
        self.pose_space = PoseSpace(model, description.get("dofs"))
        segments = description.get("segments") or _default_segments(model)
        self.shape = ShapeParameters(model, segments)
        self.sequences: dict[str, Any] = dict(description.get("sequences", {}))
        # kinds of recorded real motion this scene's DOFs are made from (silenv.input.sequences.RECORDINGS)
        self.recordings: list[str] = list(description.get("recordings", []))
        self._data = mujoco.MjData(model)
        self._init_parts()
        # the compiled kinematics every renderer poses batches with: the silhouette geoms' world frames
        self.kinematics = Kinematics(model, geoms=np.flatnonzero(self.silhouette_geoms), shape=self.shape)
        self._rig = self._default_rig()
        self.cameras: CameraRig = self._rig

    # --- silhouette parts ------------------------------------------------------------------------------
    def _init_parts(self) -> None:
        m = self.model
        moving = m.body_weldid[m.geom_bodyid] != 0
        visible = np.isin(m.geom_group, _SILHOUETTE_GROUPS) & (m.geom_rgba[:, 3] > 0)
        self.silhouette_geoms = moving & visible
        bodies = sorted({int(b) for b in m.geom_bodyid[self.silhouette_geoms]})
        if not bodies:
            raise SceneError(f"scene {self.name!r} has no moving visible geoms, so it has no silhouette")
        self.part_names = [m.body(b).name or f"body{b}" for b in bodies]
        # per part, the kinematic chain that moves it (PoseSpace.chains; -1 for none)
        self.part_chain = self.pose_space.body_chain[bodies].copy()
        part_of_body = np.full(m.nbody, -1, dtype=np.int16)
        part_of_body[bodies] = np.arange(len(bodies))
        self.geom_part = np.where(self.silhouette_geoms, part_of_body[m.geom_bodyid], -1).astype(np.int16)

    # --- cameras -------------------------------------------------------------------------------------
    def _default_rig(self) -> CameraRig:
        desc = self.description.get("cameras")
        width, height = self.description.get("image_size", (160, 120))
        if desc:
            cams = []
            for c in desc:
                c = dict(c)
                try:
                    cams.append(Camera.look_at(width=width, height=height, **c))
                except TypeError as exc:
                    raise SceneError(f"scene {self.name!r}: bad camera entry {c}: {exc}") from exc
            return CameraRig(cams)
        return self.auto_rig(width, height)

    def auto_rig(self, width: int = 160, height: int = 120, fovy_deg: float = 45.0) -> CameraRig:
        """Three cameras around the model at its default pose: front (-y), then 75 deg to each side."""
        lo, hi = self.bounding_box(self.pose_space.default)
        center = (lo + hi) / 2
        radius = 0.5 * float(np.linalg.norm(hi - lo))
        dist = 1.15 * radius / np.tan(np.radians(fovy_deg) / 2)
        cams = []
        for name, az in (("front", 0.0), ("left", 75.0), ("right", -75.0)):
            a = np.radians(az)
            eye = center + dist * np.array([np.sin(a), -np.cos(a), 0.15])
            cams.append(Camera.look_at(name, eye, center, width, height, fovy_deg=fovy_deg))
        return CameraRig(cams)

    def select_cameras(self, cameras: int | str | Path | Sequence[str] | CameraRig) -> CameraRig:
        """Resolve the ``cameras=`` argument of :func:`load_scene` to a rig."""
        if isinstance(cameras, CameraRig):
            return cameras
        if isinstance(cameras, (bool, np.bool_)) or cameras is None or isinstance(cameras, (float, np.floating)) \
                or not isinstance(cameras, (int, np.integer, str, Path, list, tuple)):
            raise SceneError(f"cameras must be 1, 2, 3, camera names, a CameraRig or a calibration file; got "
                             f"{cameras!r}")
        if isinstance(cameras, (int, np.integer)):
            return self._rig.select(int(cameras))
        if isinstance(cameras, (str, Path)):
            text = str(cameras)
            if text == "mjcf":
                return rig_from_mjcf(self.model, self.model.qpos0, self._rig.width, self._rig.height)
            if text.isascii() and text.isdigit():  # not '²', which isdigit() also accepts
                return self._rig.select(int(text))
            if Path(text).suffix.lower() in _CALIBRATION_SUFFIXES or Path(text).exists():
                return CameraRig.load(text)
            return self._named_cameras([text])
        return self._named_cameras(list(cameras))

    def _named_cameras(self, names: list[str]) -> CameraRig:
        if all(n in self._rig.names for n in names):
            return self._rig.select(names)
        mjcf_names = [self.model.camera(i).name for i in range(self.model.ncam)]
        if all(n in mjcf_names for n in names):
            return rig_from_mjcf(self.model, self.model.qpos0, self._rig.width, self._rig.height, names)
        raise CalibrationError(
            f"unknown camera(s) {[n for n in names if n not in self._rig.names]}; scene {self.name!r} has "
            f"rig cameras {self._rig.names} and MJCF cameras {mjcf_names}"
        )

    # --- kinematics -------------------------------------------------------------------------------------
    def _posed(self, pose: np.ndarray) -> mujoco.MjData:
        self._data.qpos[:] = self.pose_space.to_qpos(pose)
        mujoco.mj_kinematics(self.model, self._data)
        return self._data

    @property
    def keypoint_names(self) -> list[str]:
        """Bodies (joint centres) then sites (e.g. fingertips): the points of the 3D joint error."""
        m = self.model
        return [m.body(b).name or f"body{b}" for b in range(1, m.nbody)] + [
            m.site(s).name or f"site{s}" for s in range(m.nsite)
        ]

    def keypoints(self, poses: np.ndarray) -> np.ndarray:
        """World positions ``(n_keypoints, 3)`` or ``(B, n_keypoints, 3)`` of :attr:`keypoint_names`."""
        arr, single = self.pose_space.validate(poses, check_bounds=False)
        arr = self.pose_space.clip(arr)
        out = np.empty((arr.shape[0], self.model.nbody - 1 + self.model.nsite, 3))
        for i, p in enumerate(arr):
            d = self._posed(p)
            out[i, : self.model.nbody - 1] = d.xpos[1:]
            out[i, self.model.nbody - 1 :] = d.site_xpos
        return out[0] if single else out

    def geom_positions(self, poses: np.ndarray) -> np.ndarray:
        """World centres ``(B, G, 3)`` of the silhouette geoms (``kinematics.geoms``) for poses ``(B, n_dof)``,
        clipped into the bounds; the compiled kinematics, batched, no render."""
        space = self.pose_space
        return self.kinematics.compute(space.qpos_of_valid(space.clip(np.atleast_2d(poses))))[0]

    def bounding_box(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned world box around the silhouette geoms' bounding spheres at ``pose``."""
        d = self._posed(pose)
        g = self.silhouette_geoms
        r = self.model.geom_rbound[g][:, None]
        return (d.geom_xpos[g] - r).min(axis=0), (d.geom_xpos[g] + r).max(axis=0)

    def set_shape(self, values: Mapping[str, float] | None = None, **scales: float) -> None:
        """Change shape parameters (``scale`` and segment names) in place; renderers see it at once."""
        self.shape.apply({**(values or {}), **scales})

    def geometry_changed(self) -> None:
        """Call after editing the model's geometry directly (``model.geom_size`` and the like), so that the
        kinematics, the renderers' packed geometry and cached targets are made again."""
        self.shape.touch()

    def copy(self) -> Scene:
        """The same scene with its own MuJoCo model (same cameras and shape), to change one without the other.

        The world that makes the targets and the model being fitted are two such scenes.
        """
        twin = Scene(copy.deepcopy(self.model), self.name, self.description, self.mjcf_path)
        twin.cameras = self.cameras
        twin.shape.adopt(self.shape)  # the same unscaled base and values: the copy scales as the original does
        return twin

    def __repr__(self) -> str:
        return (f"Scene({self.name!r}, {self.pose_space.n_dof} DOF, {len(self.part_names)} parts, "
                f"cameras {self.cameras!r})")


def _default_segments(model: mujoco.MjModel) -> dict[str, list[str]]:
    """One shape segment per named moving body with geoms (scenery and a fixed base have none: resizing them
    would move the object as a translation it cannot make); bodies whose geoms share a mesh asset form one
    segment (named ``a+b``), since a mesh's vertices can have one scale only."""
    bodies = [b for b in range(1, model.nbody)
              if model.body(b).name and model.body_weldid[b] != 0 and np.any(model.geom_bodyid == b)]
    group = {b: b for b in bodies}

    def root(b: int) -> int:
        while group[b] != b:
            b = group[b]
        return b

    for mesh in range(model.nmesh):
        users = sorted({int(model.geom_bodyid[g]) for g in np.flatnonzero(model.geom_dataid == mesh)
                        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH and int(model.geom_bodyid[g]) in group})
        for other in users[1:]:
            group[root(other)] = root(users[0])
    members: dict[int, list[int]] = {}
    for b in bodies:
        members.setdefault(root(b), []).append(b)
    return {"+".join(model.body(b).name for b in chain): [model.body(b).name for b in chain]
            for chain in sorted(members.values())}


def _load_mjcf(path: Path) -> mujoco.MjModel:
    if not path.is_file():
        raise SceneError(f"MJCF file {path} does not exist")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        detail = " ".join(str(exc).split())  # (MuJoCo's messages hold line breaks)
        hint = ("check that the files it names (includes, meshes, textures) are there: MuJoCo looks from the "
                "MJCF's folder (through the compiler's meshdir, texturedir or assetdir), then from the folder of "
                "the file naming one, and reports the last place it tried" if "Error opening file" in detail
                else "check that it is valid MuJoCo XML")
        raise SceneError(f"could not load MJCF {path}: {detail}; {hint}") from exc


def _mjcf_of(description: Mapping[str, Any], path: Path) -> str:
    mjcf = description.get("mjcf") if isinstance(description, Mapping) else None
    if not isinstance(mjcf, str) or not mjcf:
        raise SceneError(f"scene description {path} has no \"mjcf\" entry naming its MJCF file (a path relative to "
                         "the description), e.g. \"mjcf\": \"hand.xml\"")
    return mjcf


def _load_description(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SceneError(f"scene description {path} is not valid JSON: {exc}") from exc
    except UnicodeDecodeError as exc:
        raise SceneError(f"scene description {path} is not UTF-8 text ({exc.reason} at byte {exc.start}); save it "
                         "as UTF-8 JSON") from exc


_ASSET_DIRS = {"mesh": "meshdir", "hfield": "meshdir", "skin": "meshdir", "flexcomp": "meshdir",
               "texture": "texturedir"}
_COMMENT = re.compile(rb"(<!\[CDATA\[.*?\]\]>)|<!--.*?-->", re.DOTALL)  # comments, CDATA kept as it is
_FILE_ATTRIBUTES = ("file", "fileright", "fileleft", "fileup", "filedown", "filefront", "fileback")


def scene_files(scene: str | Path) -> list[Path]:
    """The files a scene setting loads, for sweeps that run a recorded run again when they change: a description
    ``.json``, the MJCF it names and that MJCF's files; an MJCF's own. [] for a built-in scene's name (it changes
    only with silenv's version). See :func:`mjcf_files` for what an MJCF reads."""
    path = Path(scene)
    if not path.is_file():
        return []
    if path.suffix.lower() == ".json":
        try:
            mjcf = path.parent.resolve() / _mjcf_of(_load_description(path), path)  # as load_scene takes it
        except (SceneError, OSError, ValueError):
            return [path]  # the run says what is wrong with it
        return [path, *mjcf_files(mjcf)]
    return mjcf_files(path)


def mjcf_files(path: Path) -> list[Path]:
    """An MJCF file and the files MuJoCo reads for it: its ``<include>``s, however deep, and the files of its
    meshes, height fields, skins, flexcomps and textures, and of the models it attaches (``<model file>``, with
    their own files in turn).

    Each is where MuJoCo finds it: from the main file's folder (an asset through the compiler's ``meshdir`` or
    ``texturedir``, else ``assetdir``; the last ``<compiler>`` of the document, includes expanded in place, sets
    each; ``strippath`` keeps only the file's name), else the name alone from the folder of the file that names
    it; a file in neither place is listed at the first (it counts as absent). A file that does not parse as XML
    is parsed again without its comments (MuJoCo's parser takes ``--`` in them); one that still does not is
    listed alone, with a SilenvWarning that edits to the files it names go unnoticed."""
    root_dir = path.parent
    files: dict[Path, None] = {path: None}  # (ordered, and a set: big models name thousands of meshes)
    named: list[tuple[str, str, Path]] = []  # (tag, file, folder of the file naming it), in document order
    compilers: list[dict[str, str]] = []

    def located(name: str, folder: Path, under: Path) -> Path:
        first = root_dir / under / name
        if first.exists() or Path(name).is_absolute() or folder == root_dir or not (folder / name).exists():
            return first
        return folder / name

    def walk(file: Path) -> None:
        try:
            data = file.read_bytes()  # (bytes: the XML declaration says how the text is encoded)
        except OSError:
            return  # (not there: listed, as absent)
        try:
            root = ElementTree.fromstring(data)
        except (ElementTree.ParseError, ValueError):
            try:  # what MuJoCo's parser takes and ElementTree does not: "--" inside a comment
                root = ElementTree.fromstring(_COMMENT.sub(lambda m: m.group(1) or b"", data))
            except (ElementTree.ParseError, ValueError) as exc:
                warnings.warn(f"cannot list the files {file} names ({exc}): a sweep will not notice edits to its "
                              "includes and meshes", SilenvWarning, stacklevel=2)
                return
        for element in root.iter():
            if element.tag == "compiler":
                compilers.append(dict(element.attrib))
            elif element.tag == "include" and element.attrib.get("file"):
                found = located(element.attrib["file"], file.parent, Path())
                if found not in files:
                    files[found] = None
                    walk(found)
            elif element.tag in (*_ASSET_DIRS, "model"):
                named.extend((element.tag, element.attrib[a], file.parent) for a in _FILE_ATTRIBUTES
                             if element.attrib.get(a))

    walk(path)
    settings = {key: value for compiler in compilers for key, value in compiler.items()}  # the last one wins
    strip = settings.get("strippath", "false").lower() == "true"
    for tag, name, folder in named:
        if tag == "model":  # an attached model: its own folder and compiler
            child = located(name, folder, Path())
            if child not in files:
                files.update(dict.fromkeys(mjcf_files(child) if child.is_file() else [child]))
            continue
        under = Path(settings.get(_ASSET_DIRS[tag], settings.get("assetdir", "")))
        files[located(Path(name).name if strip else name, folder, under)] = None
    return list(files)


def check_scene_name(scene: str | Path) -> None:
    """Refuse (SceneError) what names no scene: neither a built-in scene nor a file (a description, an MJCF)."""
    text = str(scene)
    path = Path(text)
    if text not in available_scenes() and not (path.is_file() or path.suffix.lower() == ".xml"):
        raise SceneError(
            f"unknown scene {text!r}: use one of {available_scenes()}, a scene description .json or an MJCF .xml path"
        )


def load_scene(scene: str | Path = "hand",
               cameras: int | str | Path | Sequence[str] | CameraRig = 1) -> Scene:
    """Load a scene by built-in name, scene-description JSON or MJCF path, with its cameras selected.

    ``cameras``: ``1``, ``2`` or ``3`` (the first cameras of the scene's rig), camera names, ``"mjcf"``
    (the MJCF's own cameras), a :class:`~silenv.model.cameras.CameraRig`, or an OpenCV calibration file.
    """
    text = str(scene)
    path = Path(text)
    if path.suffix.lower() == ".json" and path.is_file():
        desc = _load_description(path)
        mjcf = path.parent.resolve() / _mjcf_of(desc, path)  # a link there is kept: MuJoCo reads next to it
        loaded = Scene(_load_mjcf(mjcf), desc.get("name", path.stem), desc, mjcf)
    elif path.suffix.lower() == ".xml" or path.is_file():
        try:
            loaded = Scene(_load_mjcf(path), path.stem, None, path)
        except SceneError as exc:
            if text not in available_scenes():
                raise
            raise SceneError(f"{exc} (a file named {text} where the scene is read is taken before the built-in "
                             f"scene {text}: rename the file, or run from another folder)") from None
    else:
        check_scene_name(text)
        desc_path = _scenes_dir() / f"{text}.json"
        desc = _load_description(desc_path)
        mjcf = desc_path.parent / _mjcf_of(desc, desc_path)
        loaded = Scene(_load_mjcf(mjcf), text, desc, mjcf)
    loaded.cameras = loaded.select_cameras(cameras)
    return loaded
