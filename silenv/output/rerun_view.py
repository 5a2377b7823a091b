"""A 3D view of a run in rerun (rerun.io): streamed live to rerun's viewer, or saved as an ``.rrd`` file.

:class:`RerunView` follows a search tracker's frames as a frame hook (its :meth:`~RerunView.frame_done` is
each closed frame's record) or takes records one by one (:meth:`~RerunView.log_frame`). Per frame, on the
timeline ``frame`` (and ``time``, seconds at the sequence's fps), it logs:

- ``cameras/<camera>/input``, ``.../model``, ``.../overlay``: the input and model silhouettes and their
  overlay, coloured as the run's video (:func:`silenv.output.visualize.overlay`);
- ``world/tracked/<kind>`` and, where the truth is known, ``world/truth/<kind>``: the silhouette geoms posed
  by the compiled kinematics (the truth by the world's scene, whose shape made the targets), one entity per
  primitive kind (``capsules``, ``ellipsoids``, ``boxes``, ``cylinders``, ``meshes``); other geom types are
  not drawn;
- ``metrics/error``, ``metrics/iou`` and ``metrics/camera_iou/<camera>``: scalars.

Once, as static data: the world's axes (MuJoCo's, z up) and each camera at ``world/cameras/<camera>``
(its extrinsics as a Transform3D, its intrinsics as a Pinhole; lens distortion is not drawn).

rerun-sdk is optional (``pip install 'silenv[rerun]'``). Each view has its own recording stream, so two
runs in one process never mix. Drawing a frame renders the model's silhouettes once more (outside the
budget): while a run is followed live, that time counts in its ``frames_per_second``.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from silenv.core.exceptions import OutputError, UsageError
from silenv.input.sequences import TargetSequence
from silenv.model.scene import Scene
from silenv.output.files import check_output_file
from silenv.output.viewer import has_display
from silenv.output.visualize import INPUT_ONLY, MODEL_ONLY, overlay
from silenv.rendering import Renderer
from silenv.rendering.counts import binary_silhouettes
from silenv.tracking.session import FrameRecord

__all__ = ["RerunView", "IMAGE_KINDS"]

IMAGE_KINDS = ("input", "model", "overlay")
_INSTALL = "pip install 'silenv[rerun]'"
_VIEWER_PORT = 9876  # rerun's default: a viewer already listening there is reused


def _import_rerun() -> Any:
    """The ``rerun`` module; OutputError saying how to install it where it is missing."""
    try:
        import rerun
    except ImportError:
        raise OutputError(f"the 3D view (--viewer rerun, --save-rrd) needs rerun-sdk, which is not installed: "
                          f"{_INSTALL}") from None
    return rerun


class _PosedGeoms:
    """One scene's silhouette geoms as rerun primitives, posed by the scene's compiled kinematics.

    Sizes are read from the model at every pose, so a shape fitted after the view was made shows.
    """

    def __init__(self, scene: Scene, colour: tuple[int, int, int], fill: str):
        self.scene = scene
        self.colour = colour
        self.fill = fill
        m = scene.model
        types = m.geom_type[scene.kinematics.geoms]
        kind = mujoco.mjtGeom
        groups = {"capsules": (kind.mjGEOM_CAPSULE,), "ellipsoids": (kind.mjGEOM_SPHERE, kind.mjGEOM_ELLIPSOID),
                  "boxes": (kind.mjGEOM_BOX,), "cylinders": (kind.mjGEOM_CYLINDER,), "meshes": (kind.mjGEOM_MESH,)}
        # positions in kinematics.geoms of each kind's geoms, for the kinds the scene has
        self.members = {name: index for name, group in groups.items()
                        if (index := np.flatnonzero(np.isin(types, [int(t) for t in group]))).size}
        self.spheres = types == int(kind.mjGEOM_SPHERE)

    def archetypes(self, rr: Any, pose: np.ndarray) -> dict[str, Any]:
        """The geoms at ``pose`` (clipped into the bounds), one archetype per kind."""
        space, kinematics = self.scene.pose_space, self.scene.kinematics
        pos, mat = kinematics.compute(space.qpos_of_valid(space.clip(np.atleast_2d(pose))))
        pos, mat = pos[0], mat[0]
        size = self.scene.model.geom_size[kinematics.geoms]
        quat = Rotation.from_matrix(mat).as_quat()  # x, y, z, w: rerun's order
        common = {"colors": [self.colour], "fill_mode": self.fill}
        out: dict[str, Any] = {}
        for name, i in self.members.items():
            if name == "capsules":  # MuJoCo's is centred on its frame; rerun's starts at it, along +z
                half = size[i, 1]
                out[name] = rr.Capsules3D(lengths=2 * half, radii=size[i, 0], quaternions=quat[i],
                                          translations=pos[i] - mat[i, :, 2] * half[:, None], **common)
            elif name == "ellipsoids":
                half_sizes = np.where(self.spheres[i, None], size[i, :1], size[i])
                out[name] = rr.Ellipsoids3D(half_sizes=half_sizes, centers=pos[i], quaternions=quat[i], **common)
            elif name == "boxes":
                out[name] = rr.Boxes3D(half_sizes=size[i], centers=pos[i], quaternions=quat[i], **common)
            elif name == "cylinders":
                out[name] = rr.Cylinders3D(lengths=2 * size[i, 1], radii=size[i, 0], centers=pos[i],
                                           quaternions=quat[i], **common)
            else:
                out[name] = self._meshes(rr, i, pos, mat)
        return out

    def _meshes(self, rr: Any, index: np.ndarray, pos: np.ndarray, mat: np.ndarray) -> Any:
        """The mesh geoms ``index`` as one triangle mesh in world coordinates."""
        m = self.scene.model
        vertices, triangles, offset = [], [], 0
        for i in index:
            mesh = m.geom_dataid[self.scene.kinematics.geoms[i]]
            local = m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
            vertices.append(pos[i] + local @ mat[i].T)
            triangles.append(m.mesh_face[m.mesh_faceadr[mesh]:m.mesh_faceadr[mesh] + m.mesh_facenum[mesh]] + offset)
            offset += len(local)
        return rr.Mesh3D(vertex_positions=np.concatenate(vertices), triangle_indices=np.concatenate(triangles),
                         albedo_factor=[*self.colour, 255])


class RerunView:
    """A run in rerun: to its viewer (``spawn``, which needs a display) and/or an ``.rrd`` file (``save``).

    Made before the run is built (it checks that rerun is installed, that a viewer window can open and that
    the file can be written, and opens nothing); :meth:`start` then opens the stream for the run's model
    and sequence and logs what does not change. Frames are logged by :meth:`log_frame`, a listener of the run
    (``Run.track(listeners=[view.log_frame])``, any tracker; or a session's ``add_listener``); :meth:`close`
    finishes the file.
    """

    def __init__(self, spawn: bool = False, save: str | Path | None = None):
        if not spawn and save is None:
            raise UsageError("a RerunView goes somewhere: give spawn=True, save=FILE or both")
        self.rr = _import_rerun()
        if spawn and not has_display():
            raise OutputError("--viewer rerun opens rerun's viewer window, and this machine has no display (DISPLAY "
                              "and WAYLAND_DISPLAY are not set): use --save-rrd FILE and open the file where there "
                              "is one (rerun FILE)")
        self.spawn = spawn
        self.save = None if save is None else check_output_file(save, "--save-rrd")
        self.stream: Any = None
        self._model: Renderer | None = None
        self._fps = 1.0
        self._target: Callable[[int], np.ndarray] | None = None
        self._tracked: _PosedGeoms | None = None
        self._truth: _PosedGeoms | None = None

    # --- opening ----------------------------------------------------------------------------------------
    def start(self, model: Renderer, sequence: TargetSequence) -> None:
        """Open the stream for a run of ``model`` on ``sequence``: the sinks, a layout, the cameras."""
        rr = self.rr
        self._model, self._fps, self._target = model, float(sequence.fps), sequence.target
        self._tracked = _PosedGeoms(model.scene, MODEL_ONLY, "solid")
        world = sequence.world_scene if sequence.has_ground_truth else None
        self._truth = None if world is None else _PosedGeoms(world, INPUT_ONLY, "majorwireframe")
        self.stream = rr.RecordingStream("silenv")
        self._open_sinks(self._layout())
        self.stream.send_recording_name(f"{model.scene.name} / {sequence.name}")
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        centre = model.scene.geom_positions(model.scene.pose_space.default)[0].mean(axis=0)
        for camera in model.rig:
            distance = float(np.linalg.norm(camera.center - centre))
            self.stream.log(f"world/cameras/{camera.name}", rr.Transform3D(translation=camera.center,
                                                                             mat3x3=camera.R.T), static=True)
            self.stream.log(f"world/cameras/{camera.name}",
                            rr.Pinhole(image_from_camera=camera.K, resolution=[camera.width, camera.height],
                                       camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3 * distance),
                            static=True)

    def _open_sinks(self, layout: Any) -> None:
        rr = self.rr
        if self.spawn:
            # the viewer is the `rerun` command: on the PATH, or beside this Python (a venv not activated)
            beside = Path(sys.executable).with_name("rerun")
            executable = shutil.which("rerun") or (str(beside) if beside.is_file() else None)
            try:
                rr.spawn(port=_VIEWER_PORT, connect=False, executable_path=executable, recording=self.stream)
            except (RuntimeError, OSError) as exc:
                reason = str(exc).strip().splitlines()[0]
                raise OutputError(f"--viewer rerun could not start rerun's viewer ({reason}); check that the "
                                  f"'rerun' command runs ({_INSTALL}), or use --save-rrd FILE") from None
        sinks = [rr.GrpcSink(f"rerun+http://127.0.0.1:{_VIEWER_PORT}/proxy")] if self.spawn else []
        if self.save is not None:
            self.save.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(self.save))
        self.stream.set_sinks(*sinks, default_blueprint=layout)

    def _layout(self) -> Any:
        """The viewer's layout: the 3D scene beside a grid of camera images, the error and the IoU plots; the
        ``frame`` timeline played at the sequence's fps."""
        rrb = self.rr.blueprint
        assert self._model is not None
        images = [rrb.Spatial2DView(origin=f"cameras/{camera}/{kind}", name=f"{camera} {kind}")
                  for camera in self._model.rig.names for kind in IMAGE_KINDS]
        return rrb.Blueprint(rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="3D: tracked (solid), true (wireframe)"),
            rrb.Vertical(rrb.Grid(*images, grid_columns=len(IMAGE_KINDS)),
                         rrb.TimeSeriesView(origin="metrics/error", name="error"),
                         rrb.TimeSeriesView(origin="metrics", contents=["metrics/iou", "metrics/camera_iou/**"],
                                            name="IoU")),
            column_shares=[3, 2]), rrb.TimePanel(timeline="frame", fps=self._fps))

    # --- frames -----------------------------------------------------------------------------------------
    def log_frame(self, record: FrameRecord) -> None:
        """Log one frame's images, posed geoms (tracked and true) and scalars at its place on the timeline."""
        if self._model is None or self._target is None or self._tracked is None:
            raise UsageError("call RerunView.start(model, sequence) before logging frames")
        rr, stream, model = self.rr, self.stream, self._model
        stream.set_time("frame", sequence=record.frame)
        stream.set_time("time", duration=record.frame / self._fps)
        targets = binary_silhouettes(self._target(record.frame))
        models = model.render(record.pose)
        for name, target, silhouette in zip(model.rig.names, targets, models, strict=True):
            pictures = (target.astype(np.uint8) * 255, silhouette.astype(np.uint8) * 255, overlay(target, silhouette))
            for kind, picture in zip(IMAGE_KINDS, pictures, strict=True):
                stream.log(f"cameras/{name}/{kind}", rr.Image(picture, color_model="L" if picture.ndim == 2 else "RGB"))
        for kind, archetype in self._tracked.archetypes(rr, record.pose).items():
            stream.log(f"world/tracked/{kind}", archetype)
        if self._truth is not None and record.truth is not None:
            for kind, archetype in self._truth.archetypes(rr, record.truth).items():
                stream.log(f"world/truth/{kind}", archetype)
        stream.log("metrics/error", rr.Scalars(record.error))
        stream.log("metrics/iou", rr.Scalars(record.iou))
        if record.camera_iou is not None:
            for name, value in zip(model.rig.names, record.camera_iou, strict=True):
                stream.log(f"metrics/camera_iou/{name}", rr.Scalars(value))

    def close(self) -> None:
        """Send what is buffered and finish the file (the viewer keeps what it was sent)."""
        if self.stream is not None:
            self.stream.flush()
            self.stream.disconnect()
            self.stream = None
