"""Trajectories for animation tools: resampled to a frame rate, written as NPZ, CSV and glTF.

Animators finish in Blender, Houdini or Maya. :func:`export` writes, per body group of a
:class:`~aerodiff.Trajectory`, resampled to ``fps`` frames per second (frame ``k`` at
``k / fps`` s):

- ``GROUP.npz``: ``times`` (K,), per-body transforms ``positions`` (K, B, 3) (the centroid:
  a leaf's centre of mass, a particle's position) and ``orientations`` (K, B, 4) unit
  quaternions (w, x, y, z) (identity for particles), and for leaves the per-frame vertex
  positions ``vertices`` (K, L, V, 3), ``triangles`` (T, 3) and ``mesh`` (L, V, 3), each
  leaf's template mesh in its body frame; also ``fps``, ``up``, ``units``.
- ``GROUP.csv``: the transforms, one row per frame and body:
  ``frame, time, body, px, py, pz, qw, qx, qy, qz``; for leaves also
  ``GROUP_vertices.csv``: ``frame, time, body, vertex, x, y, z``.
- ``GROUP.glb``: binary glTF 2.0 (through pygltflib, the ``export`` extra), which Blender,
  Houdini and Maya import directly: one node per body under a root node named GROUP, a leaf
  node with its own mesh (vertices in the leaf's body frame, so that node transform times
  mesh gives the leaf), a particle node with a small octahedron; one animation GROUP with
  LINEAR translation (and, for leaves, rotation) channels sampled at the frame times. glTF
  interpolates rigid motion only: a leaf's small spring deformation is in the NPZ and CSV.
- given the scene (``obstacles=scene``, or ``triangles=scene`` as ``aerodiff solve
  --export`` passes it), its solid obstacles: ``obstacles.npz`` (per obstacle
  ``NAME.mesh`` (V, 3), its surface relative to its position, ``NAME.triangles`` (T, 3) and
  ``NAME.positions`` (K, 3) at the frame times: a keyframed ``centre`` or ``point`` (a
  Track) moves, the others stand), ``obstacles.csv`` (``frame, time, obstacle, px, py,
  pz``), ``obstacles_mesh.csv`` and ``obstacles_triangles.csv``, and ``obstacles.glb`` (a
  grey node per obstacle, translated by a LINEAR channel where it moves); the manifest
  lists each one's kind and parameters (see :func:`surface_mesh` for the surfaces).
- ``export.json``: frame rate, frame count, units, axes and the files written.

Units are metres and seconds throughout. Axes: aerodiff is z-up, glTF is y-up. With
``up="y"`` (default) every file holds the standard z-up to y-up conversion, a rotation by
-90 degrees about x: positions (x, y, z) -> (x, z, -y), and quaternions (w, x, y, z) ->
(w, x, z, -y) (the rotation conjugated by the same change of axes, so a leaf lying flat
keeps the identity rotation and its mesh normal points along +y). ``up="z"`` keeps
aerodiff's frame (the glTF is then lying on its back in a y-up tool).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from ._checks import positive_number
from ._version import __version__
from .body.leaves import leaf_triangles
from .obstacles import AbstractObstacle
from .scene import Scene
from .sim import Trajectory
from .tracks import Track, interpolate

FORMATS = ("npz", "csv", "gltf")
OBSTACLES_STEM = "obstacles"  # the obstacles' files: obstacles.npz, .csv, .glb
Up = Literal["y", "z"]
# A frame time within this fraction of a frame of the trajectory's end still counts as inside:
# float32 frame times (e.g. 0.39999998 for 0.4 s) must not lose the last frame.
_END_TOLERANCE = 1e-3


@dataclasses.dataclass(frozen=True)
class Frames:
    """One body group resampled at the frame times; aerodiff's frame (z-up), m.

    Attributes:
        positions: (K, *S, 3) m, particle positions or leaf vertex positions.
        centroids: (K, B, 3) m, per-body positions (leaf centres of mass).
        orientations: (K, L, 4) unit quaternions (w, x, y, z) of leaves, sign-continuous
            between frames (the first with w >= 0); None for particles.
    """

    positions: np.ndarray
    centroids: np.ndarray
    orientations: np.ndarray | None


def frame_times(t0: float, t1: float, fps: float) -> Float[np.ndarray, " K"]:
    """Times k / fps (s) of the frames in [t0, t1] (within a thousandth of a frame)."""
    first = math.ceil(t0 * fps - _END_TOLERANCE)
    last = math.floor(t1 * fps + _END_TOLERANCE)
    return np.arange(first, last + 1, dtype=np.float64) / fps


def resample(traj: Trajectory, fps: float = 24,
             groups: Sequence[str] | None = None) -> tuple[Float[np.ndarray, " K"],
                                                            dict[str, Frames]]:
    """Resample a trajectory to frames at k / fps s covering its time span.

    Positions and centroids are interpolated linearly between the saved frames. Orientations
    are interpolated by slerp (constant angular velocity between two saved frames), after
    flipping signs so that successive saved quaternions lie in one hemisphere: q and -q are
    the same rotation, and slerp between opposite-signed neighbours would take the long way
    round. Slerp rather than normalised lerp because it is what glTF importers do between
    LINEAR rotation keys, so the exported keys and the tool's in-betweens agree; between
    frames that close, the two differ by less than a part in a thousand of the angle anyway.

    Arguments:
        traj: a :class:`~aerodiff.Trajectory`; its times must increase.
        fps: frames per second (24, 25, 30 or any positive number).
        groups: body groups to resample; default all.

    Returns:
        ``(times, frames)``: frame times (K,) in s, float64, and group name ->
        :class:`Frames` (float64, aerodiff's frame).

    Raises:
        ValueError: for a bad fps, an unknown group, non-increasing times, a trajectory that
            holds no frame time, or non-finite values (a failed simulation).
    """
    fps = _check_fps(fps)
    groups = _check_groups(traj, groups)
    t = _saved_times(traj)
    times = frame_times(float(t[0]), float(t[-1]), fps)
    if times.size == 0:
        raise ValueError(
            f"the trajectory spans {t[0]:.6g} s to {t[-1]:.6g} s, which holds no frame time "
            f"k / {fps:g} s; simulate longer or raise fps")
    # Each frame time's position i + w among the saved frames (held at the ends, so that
    # times a rounding error outside the span take the end frames): slerp's interval and
    # weight.
    position = _interpolate64(t, np.arange(t.size, dtype=np.float64), times)
    lo = np.minimum(np.floor(position).astype(np.intp), max(t.size - 2, 0))
    hi = np.minimum(lo + 1, t.size - 1)
    w = position - lo
    out = {}
    for name in groups:
        arrays = _finite_arrays(traj, name, t)
        q = arrays.get("orientations")
        out[name] = Frames(
            positions=_interpolate64(t, arrays["positions"], times),
            centroids=_interpolate64(t, arrays["centroids"], times),
            orientations=None if q is None else _slerp(_continuous(q), lo, hi, w),
        )
    return times, out


def export(traj: Trajectory, directory: str | Path, fps: float = 24,
           groups: Sequence[str] | None = None,
           formats: Sequence[str] = FORMATS, *, up: Up = "y",
           triangles=None, particle_size: float = 0.01, obstacles=None) -> list[Path]:
    """Write a trajectory for animation tools (see the module docstring for the files).

    Arguments:
        traj: a :class:`~aerodiff.Trajectory`.
        directory: output folder (created when missing).
        fps: frames per second.
        groups: body groups to write; default all.
        formats: any of ``"npz"``, ``"csv"``, ``"gltf"`` (binary ``.glb``).
        up: ``"y"`` (default): convert aerodiff's z-up frame to the y-up frame of glTF,
            Houdini and Maya, (x, y, z) -> (x, z, -y), in every file; ``"z"``: keep it.
        triangles: the leaves' triangles: the :class:`~aerodiff.Scene` (or a dict of
            body groups) that was simulated, or a dict group -> (T, 3) indices; default the
            six-triangle leaf of :func:`~aerodiff.leaf_template` for leaves of 7 vertices
            (see :func:`aerodiff.body.leaf_triangles`).
        particle_size: m, the size of the octahedron that stands for a particle in glTF.
        obstacles: the :class:`~aerodiff.Scene` that was simulated (its obstacles) or a
            dict name -> obstacle: written too, as ``obstacles.*`` (see the module
            docstring); default the obstacles of ``triangles`` when it is the Scene (``{}``
            writes none).

    Returns:
        The paths written.

    Raises:
        ValueError: bad arguments (named), see also :func:`resample`.
        ImportError: ``"gltf"`` asked for without pygltflib (``pip install aerodiff[export]``).
    """
    formats = tuple(formats)
    unknown = [f for f in formats if f not in FORMATS]
    if unknown or not formats:
        raise ValueError(f"formats must be some of {FORMATS}, got {formats}")
    if up not in ("y", "z"):
        raise ValueError(f"up must be 'y' (glTF, Houdini, Maya) or 'z' (aerodiff), got {up!r}")
    positive_number("particle_size", particle_size, "of m")
    gltf = _import_pygltflib() if "gltf" in formats else None  # fail before writing anything
    if obstacles is None and isinstance(triangles, Scene):
        obstacles = triangles  # the scene that was simulated: its solids go with it
    solids = _check_obstacles(obstacles, _check_groups(traj, groups))
    times, frames = resample(traj, fps, groups)
    fps = float(fps)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    manifest = {"fps": fps, "frames": int(times.size), "start_s": float(times[0]),
                "end_s": float(times[-1]), "units": {"length": "m", "time": "s"},
                "up": up, "axes": _AXES[up], "quaternions": "unit, (w, x, y, z) in NPZ/CSV, "
                "(x, y, z, w) in glTF", "groups": {}}
    for name, fr in frames.items():
        data = _group_data(name, fr, traj[name].positions.shape, up, triangles)
        files = []
        if "npz" in formats:
            files.append(_write_npz(directory / f"{name}.npz", times, fps, up, data))
        if "csv" in formats:
            files.extend(_write_csv(directory, name, times, data))
        if gltf is not None:
            files.append(_write_glb(gltf, directory / f"{name}.glb", name, times, fps, up,
                                    data, particle_size))
        written.extend(files)
        manifest["groups"][name] = {"kind": "particles" if data.leaves is None else "leaves",
                                    "bodies": int(data.positions.shape[1]),
                                    "files": [p.name for p in files]}
    if solids:
        data = {name: _obstacle_data(o, times, up) for name, o in solids.items()}
        files = _write_obstacles(directory, data, times, fps, up, formats, gltf)
        written.extend(files)
        manifest["obstacles"] = {"files": [p.name for p in files],
                                 **{name: {**o.record, "moving": o.moving}
                                    for name, o in data.items()}}
    manifest_path = directory / "export.json"
    manifest_path.write_text(json.dumps(manifest, indent=2) + "\n")
    written.append(manifest_path)
    return written


# --- resampling ------------------------------------------------------------------------------

def _check_fps(fps) -> float:
    return positive_number("fps", fps, "of frames per second")


def _check_groups(traj: Trajectory, groups) -> list[str]:
    if groups is None:
        return list(traj.bodies)
    if isinstance(groups, str):
        groups = [groups]
    missing = [g for g in groups if g not in traj.bodies]
    if missing or not groups:
        raise ValueError(f"groups must name body groups of the trajectory "
                         f"({sorted(traj.bodies)}), got {list(groups)}")
    return list(groups)


def _saved_times(traj: Trajectory) -> np.ndarray:
    t = np.asarray(traj.times, dtype=np.float64)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"traj.times must have shape (F,) with F >= 1, got {t.shape}")
    if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
        raise ValueError("traj.times must be finite and strictly increasing")
    return t


def _finite_arrays(traj: Trajectory, name: str, t: np.ndarray) -> dict[str, np.ndarray]:
    """The group's positions, centroids and (leaves) orientations in float64, refused when
    a frame is non-finite."""
    body = traj[name]
    arrays = {"positions": np.asarray(body.positions, dtype=np.float64),
              "centroids": np.asarray(body.centroids, dtype=np.float64)}
    if body.orientations is not None:
        arrays["orientations"] = np.asarray(body.orientations, dtype=np.float64)
    for key, a in arrays.items():
        bad = ~np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)
        if bad.any():
            raise ValueError(
                f"traj[{name!r}].{key} is non-finite from t = {t[np.argmax(bad)]:.6g} s "
                f"on ({traj.message or 'non-finite values'}); nothing to export")
    return arrays


def _interpolate64(times: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """:func:`aerodiff.tracks.interpolate` in float64, numpy in and out."""
    with jax.enable_x64(True):
        return np.asarray(interpolate(jnp.asarray(times, jnp.float64),
                                      jnp.asarray(values, jnp.float64),
                                      jnp.asarray(at, jnp.float64)))


def _continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so that each quaternion is within 90 degrees (4D) of the one
    before: the cumulative product of the signs of successive dot products."""
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    signs = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q = q.copy()
    q[1:] *= signs[..., None]
    return q


def _slerp(q: np.ndarray, lo, hi, w) -> np.ndarray:
    """Slerp between q[lo] and q[hi] (same hemisphere) with weights w; (K, L, 4)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)  # saved in float32: not quite unit
    a, b = q[lo], q[hi]
    w = w[:, None]
    # The 4D angle between a and b; atan2 of the chord lengths stays accurate for the small
    # angles between saved frames, where arccos(a . b) loses half the digits.
    angle = 2.0 * np.arctan2(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))
    sin = np.sin(angle)
    small = sin < 1e-9  # (nearly) the same rotation: lerp, no 0/0
    safe = np.where(small, 1.0, sin)
    ca = np.where(small, 1.0 - w, np.sin((1.0 - w) * angle) / safe)
    cb = np.where(small, w, np.sin(w * angle) / safe)
    out = ca[..., None] * a + cb[..., None] * b
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


# --- the data of one group, in the output frame -----------------------------------------------

_AXES = {"y": "y up: aerodiff's (x, y, z) written as (x, z, -y)",
         "z": "z up: aerodiff's frame, unchanged"}


def _to_up(p: np.ndarray, up: str) -> np.ndarray:
    """Points (..., 3) from aerodiff's z-up frame to the output frame."""
    if up == "z":
        return p
    return np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)


def _quat_to_up(q: np.ndarray, up: str) -> np.ndarray:
    """Quaternions (..., 4) (w, x, y, z) conjugated by the change of axes: the vector part
    turns like a point, w stays."""
    if up == "z":
        return q
    return np.concatenate([q[..., :1], _to_up(q[..., 1:], up)], axis=-1)


def _rotation_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) (w, x, y, z) to rotation matrices (..., 3, 3) (numpy)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


@dataclasses.dataclass(frozen=True)
class _LeafMeshes:
    vertices: np.ndarray  # (K, L, V, 3), output frame
    triangles: np.ndarray  # (T, 3)
    mesh: np.ndarray  # (L, V, 3) body frame


@dataclasses.dataclass(frozen=True)
class _GroupData:
    positions: np.ndarray  # (K, B, 3), output frame
    orientations: np.ndarray  # (K, B, 4) (w, x, y, z), output frame
    leaves: _LeafMeshes | None  # None for particles


def _group_data(name: str, fr: Frames, shape, up: str, triangles) -> _GroupData:
    positions = _to_up(fr.centroids, up)
    if fr.orientations is None:  # particles: identity rotations
        q = np.zeros(positions.shape[:-1] + (4,))
        q[..., 0] = 1.0
        return _GroupData(positions, q, None)
    vertices = _to_up(fr.positions, up)
    q = _quat_to_up(fr.orientations, up)
    # The template: the first frame's vertices in each leaf's body frame, R(q0)^T (x0 - c0).
    mesh = np.einsum("lji,lvj->lvi", _rotation_matrix(q[0]), vertices[0] - positions[0][:, None])
    tris = leaf_triangles(triangles, name, int(shape[-2]))
    return _GroupData(positions, q, _LeafMeshes(vertices, tris, mesh))


# --- writers ---------------------------------------------------------------------------------

def _write_npz(path: Path, times, fps: float, up: str, data: _GroupData) -> Path:
    arrays = {"times": times, "fps": np.float64(fps), "up": np.str_(up),
              "units": np.str_("m, s"), "positions": data.positions,
              "orientations": data.orientations}
    if data.leaves is not None:
        arrays.update(vertices=data.leaves.vertices, triangles=data.leaves.triangles,
                      mesh=data.leaves.mesh)
    np.savez_compressed(path, **arrays)
    return path


def _fmt(x: float) -> str:
    return f"{x:.9g}"  # float32-exact, short


def _write_csv(directory: Path, name: str, times, data: _GroupData) -> list[Path]:
    path = directory / f"{name}.csv"
    n_frames, n_bodies = data.positions.shape[:2]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frame", "time", "body", "px", "py", "pz", "qw", "qx", "qy", "qz"])
        for k in range(n_frames):
            time = _fmt(times[k])
            for b in range(n_bodies):
                writer.writerow([k, time, b, *map(_fmt, data.positions[k, b]),
                                 *map(_fmt, data.orientations[k, b])])
    if data.leaves is None:
        return [path]
    vertices = data.leaves.vertices
    vpath = directory / f"{name}_vertices.csv"
    with vpath.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["frame", "time", "body", "vertex", "x", "y", "z"])
        for k in range(n_frames):
            time = _fmt(times[k])
            for b in range(n_bodies):
                for v in range(vertices.shape[2]):
                    writer.writerow([k, time, b, v, *map(_fmt, vertices[k, b, v])])
    return [path, vpath]


def _import_pygltflib():
    try:
        import pygltflib
    except ImportError as e:
        raise ImportError(
            "writing glTF needs pygltflib: pip install aerodiff[export] (or pip install "
            "pygltflib), or leave 'gltf' out of formats") from e
    return pygltflib


class _Blob:
    """The GLB's binary buffer: buffer views and accessors appended as arrays are added."""

    def __init__(self, g, doc):
        self.g, self.doc, self.chunks, self.size = g, doc, [], 0

    def add(self, array: np.ndarray, kind: str, target: int | None = None,
            name: str | None = None) -> int:
        g = self.g
        component = {np.dtype(np.float32): g.FLOAT, np.dtype(np.uint32): g.UNSIGNED_INT}
        data = np.ascontiguousarray(array)
        raw = data.tobytes()
        self.doc.bufferViews.append(g.BufferView(buffer=0, byteOffset=self.size,
                                                 byteLength=len(raw), target=target))
        pad = -len(raw) % 4  # glTF wants 4-byte aligned views
        self.chunks.append(raw + b"\x00" * pad)
        self.size += len(raw) + pad
        flat = data.reshape(data.shape[0], -1) if kind != "SCALAR" else data.reshape(-1, 1)
        cast = float if data.dtype.kind == "f" else int
        self.doc.accessors.append(g.Accessor(
            bufferView=len(self.doc.bufferViews) - 1, byteOffset=0,
            componentType=component[data.dtype], count=int(flat.shape[0]), type=kind,
            min=[cast(v) for v in flat.min(0)], max=[cast(v) for v in flat.max(0)],
            name=name))
        return len(self.doc.accessors) - 1

    def bytes(self) -> bytes:
        return b"".join(self.chunks)


def _octahedron(size: float):
    r = 0.5 * size
    verts = np.array([(r, 0, 0), (-r, 0, 0), (0, r, 0), (0, -r, 0), (0, 0, r), (0, 0, -r)],
                     dtype=np.float32)
    tris = np.array([(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4),
                     (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)], dtype=np.uint32)
    return verts, tris


def _write_glb(g, path: Path, name: str, times, fps: float, up: str, data: _GroupData,
               particle_size: float) -> Path:

    doc = g.GLTF2(asset=g.Asset(version="2.0", generator=f"aerodiff {__version__}"))
    doc.asset.extras = {"units": "m, s", "up": up, "axes": _AXES[up], "fps": fps}
    blob = _Blob(g, doc)
    colour = [0.45, 0.55, 0.15, 1.0] if data.leaves is not None else [0.6, 0.5, 0.4, 1.0]
    doc.materials.append(g.Material(
        name=f"{name}_material", doubleSided=True,  # a leaf is seen from both faces
        pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=colour,
                                                    metallicFactor=0.0, roughnessFactor=0.9)))
    meshes = _glb_meshes(g, doc, blob, name, data, particle_size)
    time_input = blob.add(times.astype(np.float32), "SCALAR", name=f"{name}_times")
    animation = g.Animation(name=name)
    children = [_glb_body(g, doc, blob, animation, time_input, f"{name}_{b:04d}", mesh,
                          data.positions[:, b],
                          None if data.leaves is None else data.orientations[:, b])
                for b, mesh in enumerate(meshes)]
    doc.nodes.append(g.Node(name=name, children=children))
    doc.scenes.append(g.Scene(name=name, nodes=[len(doc.nodes) - 1]))
    doc.animations.append(animation)
    return _save_glb(doc, blob, path)


def _glb_meshes(g, doc, blob: _Blob, name: str, data: _GroupData,
                particle_size: float) -> list[int]:
    """The mesh index of each body: a leaf's own mesh in its body frame, or one shared
    octahedron for particles."""

    def add_mesh(verts, tris, mesh_name):
        return _glb_mesh(g, doc, blob, verts, tris, mesh_name)

    n_bodies = data.positions.shape[1]
    if data.leaves is None:
        return [add_mesh(*_octahedron(particle_size), f"{name}_particle")] * n_bodies
    leaves = data.leaves
    return [add_mesh(leaves.mesh[b], leaves.triangles, f"{name}_{b:04d}")
            for b in range(n_bodies)]


def _glb_mesh(g, doc, blob: _Blob, verts: np.ndarray, tris: np.ndarray, name: str) -> int:
    """A mesh of vertices (V, 3) and triangles (T, 3) with the document's first material;
    returns its index."""
    position = blob.add(verts.astype(np.float32), "VEC3", g.ARRAY_BUFFER)
    indices = blob.add(tris.astype(np.uint32).reshape(-1), "SCALAR", g.ELEMENT_ARRAY_BUFFER)
    doc.meshes.append(g.Mesh(name=name, primitives=[g.Primitive(
        attributes=g.Attributes(POSITION=position), indices=indices, material=0,
        mode=g.TRIANGLES)]))
    return len(doc.meshes) - 1


def _glb_body(g, doc, blob: _Blob, animation, time_input: int, label: str, mesh: int,
              positions: np.ndarray, orientations: np.ndarray | None) -> int:
    """One body's node and its LINEAR animation channels: translation (K, 3) and, for a
    leaf, rotation from quaternions (K, 4) (w, x, y, z). Returns the node's index."""
    # The node's static transform is the first frame, for tools that ignore animation.
    node = g.Node(name=label, mesh=mesh, translation=[float(v) for v in positions[0]])
    channels = [("translation", positions, "VEC3")]
    if orientations is not None:
        xyzw = orientations[..., [1, 2, 3, 0]]  # glTF order
        node.rotation = [float(v) for v in xyzw[0]]
        channels.append(("rotation", xyzw, "VEC4"))
    doc.nodes.append(node)
    node_index = len(doc.nodes) - 1
    for path_name, values, kind in channels:
        output = blob.add(values.astype(np.float32), kind, name=f"{label}_{path_name}")
        animation.samplers.append(g.AnimationSampler(input=time_input, output=output,
                                                     interpolation=g.ANIM_LINEAR))
        animation.channels.append(g.AnimationChannel(
            sampler=len(animation.samplers) - 1,
            target=g.AnimationChannelTarget(node=node_index, path=path_name)))
    return node_index


# --- obstacles -------------------------------------------------------------------------------

# A plane is unbounded: a square of this side (m) stands for it, centred on its point.
PLANE_SIZE = 10.0
# segments round a sphere's, a cylinder's or a round bin's circle
_SEGMENTS = 32
_POSE_FIELDS = ("centre", "point")  # the field that positions each kind (a mesh: none)


def surface_mesh(obstacle: AbstractObstacle) -> tuple[Float[np.ndarray, "V 3"],
                                                      Float[np.ndarray, "T 3"]]:
    """An obstacle's surface as triangles: vertices (V, 3) m relative to its position (its
    ``centre`` or ``point``; a mesh's own vertices, which place it) and indices (T, 3).

    Spheres, cylinders and round bins have ``_SEGMENTS`` sides; a box's edges are sharp
    (its ``rounding`` is in the manifest); a plane is a square of ``PLANE_SIZE`` m; a bin
    is its wall (inner and outer faces, the rim) and floor, open at the mouth; an open mesh
    is its mid-surface (its ``thickness`` is in the manifest)."""
    from .obstacles import (
        Bin,
        BoxObstacle,
        CylinderObstacle,
        MeshObstacle,
        PlaneObstacle,
        SphereObstacle,
    )

    if isinstance(obstacle, MeshObstacle):
        return np.asarray(obstacle.vertices, float), np.asarray(obstacle.faces, np.int64)
    if isinstance(obstacle, SphereObstacle):
        return _sphere(float(obstacle.radius))
    if isinstance(obstacle, BoxObstacle):
        return _box(0.5 * np.asarray(obstacle.size, float))
    if isinstance(obstacle, CylinderObstacle):
        return _cylinder(np.asarray(obstacle.axis, float), float(obstacle.radius))
    if isinstance(obstacle, Bin):
        square = obstacle.shape == "square"
        return _bin(float(obstacle.radius), float(obstacle.thickness), float(obstacle.height),
                    float(obstacle.floor), 4 if square else _SEGMENTS,
                    np.sqrt(2.0) if square else 1.0)
    if isinstance(obstacle, PlaneObstacle):
        return _plane(np.asarray(obstacle.normal, float))
    raise TypeError(f"export: no surface for a {type(obstacle).__name__}")


def _ring(radius: float, z: float, n: int, scale: float = 1.0) -> np.ndarray:
    """n points (n, 3) round the z axis at height z; ``scale`` sqrt 2 with n = 4: a square of
    half width ``radius`` (its corners on the diagonals)."""
    a = 2.0 * np.pi * np.arange(n) / n + (np.pi / 4 if n == 4 else 0.0)
    r = radius * scale
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(n, z)], -1)


def _band(i0: int, i1: int, n: int) -> list[tuple[int, int, int]]:
    """The quads (as triangle pairs) between two rings of n vertices starting at i0, i1."""
    out = []
    for k in range(n):
        a, b, c, d = i0 + k, i0 + (k + 1) % n, i1 + (k + 1) % n, i1 + k
        out += [(a, b, c), (a, c, d)]
    return out


def _fan(centre: int, i0: int, n: int, flip: bool) -> list[tuple[int, int, int]]:
    return [(centre, i0 + (k + 1) % n, i0 + k) if flip else (centre, i0 + k, i0 + (k + 1) % n)
            for k in range(n)]


def _sphere(r: float):
    n, rows = _SEGMENTS, _SEGMENTS // 2
    polar = np.pi * np.arange(1, rows) / rows
    rings = [_ring(r * np.sin(p), r * np.cos(p), n) for p in polar]
    v = np.concatenate([[[0.0, 0.0, r]], *rings, [[0.0, 0.0, -r]]])
    last = len(v) - 1
    tris = _fan(0, 1, n, flip=False)
    for i in range(rows - 2):
        tris += _band(1 + (i + 1) * n, 1 + i * n, n)
    tris += _fan(last, 1 + (rows - 2) * n, n, flip=True)
    return v, np.asarray(tris, np.int64)


def _box(half: np.ndarray):
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)],
                       float) * half
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4),
             (1, 5, 7, 3)]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    return corners, np.asarray(tris, np.int64)


def _cylinder(axis: np.ndarray, r: float):
    n = _SEGMENTS
    length = float(np.linalg.norm(axis))
    a = axis / length
    ref = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - np.dot(ref, a) * a
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    basis = np.stack([e1, e2, a])  # local (x, y, z) -> the cylinder's frame
    local = np.concatenate([_ring(r, 0.0, n), _ring(r, length, n), [[0, 0, 0], [0, 0, length]]])
    tris = _band(0, n, n) + _fan(2 * n, 0, n, flip=True) + _fan(2 * n + 1, n, n, flip=False)
    return local @ basis, np.asarray(tris, np.int64)


def _bin(radius: float, thickness: float, height: float, floor: float, n: int, scale: float):
    outer = radius + thickness
    v = np.concatenate([_ring(radius, floor, n, scale), _ring(radius, height, n, scale),
                        _ring(outer, height, n, scale), _ring(outer, 0.0, n, scale),
                        [[0.0, 0.0, floor], [0.0, 0.0, 0.0]]])
    tris = (_band(0, n, n)  # the inner face, floor to rim
            + _band(n, 2 * n, n)  # the rim
            + _band(2 * n, 3 * n, n)  # the outer face, rim to the ground
            + _fan(4 * n, 0, n, flip=True)  # the floor's top
            + _fan(4 * n + 1, 3 * n, n, flip=False))  # the underside
    return v, np.asarray(tris, np.int64)


def _plane(normal: np.ndarray):
    nrm = normal / np.linalg.norm(normal)
    ref = np.array([1.0, 0.0, 0.0]) if abs(nrm[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - np.dot(ref, nrm) * nrm
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(nrm, e1)
    h = 0.5 * PLANE_SIZE
    v = np.stack([h * (s1 * e1 + s2 * e2) for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
    return v, np.array([(0, 1, 2), (0, 2, 3)], np.int64)


@dataclasses.dataclass(frozen=True)
class _ObstacleData:
    mesh: np.ndarray  # (V, 3) relative to its position, output frame
    triangles: np.ndarray  # (T, 3)
    positions: np.ndarray  # (K, 3) at the frame times, output frame
    moving: bool
    record: dict  # kind and parameters, for the manifest


def _check_obstacles(obstacles, groups) -> dict[str, AbstractObstacle]:
    if obstacles is None:
        return {}
    if isinstance(obstacles, Scene):
        obstacles = obstacles.obstacles
    if not isinstance(obstacles, dict) or not all(
            isinstance(o, AbstractObstacle) for o in obstacles.values()):
        raise TypeError(f"obstacles must be a Scene or a dict name -> obstacle, got "
                        f"{type(obstacles).__name__}")
    if obstacles and OBSTACLES_STEM in groups:
        raise ValueError(f"obstacles: a body group is named {OBSTACLES_STEM!r}, the name of "
                         "the obstacles' files; export it under another name or leave "
                         "obstacles out")
    return dict(obstacles)


def _obstacle_data(obstacle: AbstractObstacle, times: np.ndarray, up: str) -> _ObstacleData:
    from .obstacles import OBSTACLE_KINDS

    mesh, tris = surface_mesh(obstacle)
    field = next((f for f in _POSE_FIELDS if hasattr(obstacle, f)), None)
    value = None if field is None else getattr(obstacle, field)
    if isinstance(value, Track):
        # compiled: evaluated op by op, the interpolation took seconds
        positions = np.asarray(_track_at(value, jnp.asarray(times, value.values.dtype)), float)
    else:
        at = np.zeros(3) if value is None else np.asarray(value, float)
        positions = np.broadcast_to(at, (times.size, 3))
    kind = next((k for k, cls in OBSTACLE_KINDS.items() if type(obstacle) is cls),
                type(obstacle).__name__)
    record: dict = {"kind": kind}
    for f in dataclasses.fields(obstacle):
        v = getattr(obstacle, f.name)
        if f.name in ("contact", "grid", "faces", "vertices"):
            continue  # the contact is not geometry; a mesh's are in its files
        if isinstance(v, Track):
            record[f.name] = {"times": np.asarray(v.times, float).tolist(),
                              "values": np.asarray(v.values, float).tolist(),
                              "interpolation": v.interpolation}
        elif isinstance(v, bool | str):
            record[f.name] = v
        else:
            record[f.name] = np.asarray(v, float).tolist()
    return _ObstacleData(_to_up(mesh, up), tris, _to_up(positions, up),
                         isinstance(value, Track), record)


@eqx.filter_jit
def _track_at(track: Track, times):
    """A Track's values at ``times`` (K,): (K, *S)."""
    return jax.vmap(track)(times)


def _write_obstacles(directory: Path, obstacles: dict[str, _ObstacleData], times, fps: float,
                     up: str, formats, gltf) -> list[Path]:
    """``obstacles.npz`` (``NAME.mesh`` (V, 3), ``NAME.triangles`` (T, 3), ``NAME.positions``
    (K, 3) for each), ``obstacles.csv`` (frame, time, obstacle, px, py, pz),
    ``obstacles_mesh.csv`` (obstacle, vertex, x, y, z), ``obstacles_triangles.csv``
    (obstacle, triangle, a, b, c) and ``obstacles.glb`` (a node per obstacle, animated
    where it moves)."""
    written = []
    stem = OBSTACLES_STEM
    if "npz" in formats:
        arrays = {"times": times, "fps": np.float64(fps), "up": np.str_(up),
                  "units": np.str_("m, s"), "names": np.asarray(list(obstacles))}
        for name, o in obstacles.items():
            arrays.update({f"{name}.mesh": o.mesh, f"{name}.triangles": o.triangles,
                           f"{name}.positions": o.positions})
        np.savez_compressed(directory / f"{stem}.npz", **arrays)
        written.append(directory / f"{stem}.npz")
    if "csv" in formats:
        rows = {f"{stem}.csv": (["frame", "time", "obstacle", "px", "py", "pz"],
                                [[k, _fmt(times[k]), name, *map(_fmt, o.positions[k])]
                                 for k in range(times.size) for name, o in obstacles.items()]),
                f"{stem}_mesh.csv": (["obstacle", "vertex", "x", "y", "z"],
                                     [[name, i, *map(_fmt, p)] for name, o in obstacles.items()
                                      for i, p in enumerate(o.mesh)]),
                f"{stem}_triangles.csv": (["obstacle", "triangle", "a", "b", "c"],
                                          [[name, i, *map(int, t)]
                                           for name, o in obstacles.items()
                                           for i, t in enumerate(o.triangles)])}
        for file, (header, body) in rows.items():
            with (directory / file).open("w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(header)
                writer.writerows(body)
            written.append(directory / file)
    if gltf is not None:
        written.append(_write_obstacles_glb(gltf, directory / f"{stem}.glb", obstacles, times,
                                            fps, up))
    return written


def _write_obstacles_glb(g, path: Path, obstacles: dict[str, _ObstacleData], times, fps: float,
                         up: str) -> Path:
    doc = g.GLTF2(asset=g.Asset(version="2.0", generator=f"aerodiff {__version__}"))
    doc.asset.extras = {"units": "m, s", "up": up, "axes": _AXES[up], "fps": fps}
    blob = _Blob(g, doc)
    doc.materials.append(g.Material(
        name=f"{OBSTACLES_STEM}_material", doubleSided=True,  # a sheet is seen from both sides
        pbrMetallicRoughness=g.PbrMetallicRoughness(baseColorFactor=[0.5, 0.5, 0.5, 1.0],
                                                    metallicFactor=0.0, roughnessFactor=0.8)))
    time_input = blob.add(times.astype(np.float32), "SCALAR", name=f"{OBSTACLES_STEM}_times")
    animation = g.Animation(name=OBSTACLES_STEM)
    children = []
    for name, o in obstacles.items():
        mesh = _glb_mesh(g, doc, blob, o.mesh, o.triangles, name)
        if o.moving:
            children.append(_glb_body(g, doc, blob, animation, time_input, name, mesh,
                                      o.positions, None))
        else:  # a still obstacle: its node's transform, no channel
            doc.nodes.append(g.Node(name=name, mesh=mesh,
                                    translation=[float(v) for v in o.positions[0]]))
            children.append(len(doc.nodes) - 1)
    doc.nodes.append(g.Node(name=OBSTACLES_STEM, children=children))
    doc.scenes.append(g.Scene(name=OBSTACLES_STEM, nodes=[len(doc.nodes) - 1]))
    if animation.channels:
        doc.animations.append(animation)
    return _save_glb(doc, blob, path)

def _save_glb(doc, blob, path: Path) -> Path:
    """Write ``doc`` (its first scene the default) with ``blob``'s bytes as its one binary
    buffer to ``path`` (.glb)."""
    g = _import_pygltflib()

    doc.scene = 0
    raw = blob.bytes()
    doc.buffers.append(g.Buffer(byteLength=len(raw)))
    doc.set_binary_blob(raw)
    doc.save_binary(str(path))
    return path
