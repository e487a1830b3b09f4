"""Trajectory export: files read back with numpy, csv and pygltflib and compared with the
trajectory, interpolated here by hand (np.interp, closed forms, scipy's rotations)."""

import contextlib
import csv
import io
import json
import math
import sys

import equinox as eqx
import jax
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import aerodiff as ad
from aerodiff import cli
from aerodiff import export as ex
from aerodiff import io as scene_io
from aerodiff.body import leaf_triangles
from aerodiff.sim import RESULTS, BodyTrajectory, Trajectory

T1, DT, SAVE_EVERY = 0.4, 1 / 240, 4  # saved frames every 1/60 s
# frames k / fps for k = 0 .. floor(0.4 fps): 24 fps -> 0..9, 25 -> 0..10, 30 -> 0..12
FRAME_COUNTS = {24: 10, 25: 11, 30: 13}
# z-up to y-up: (x, y, z) -> (x, z, -y), a proper rotation (-90 degrees about x)
C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


@pytest.fixture(scope="module")
def scene():
    flow = ad.Flow(
        wind=ad.Uniform(velocity=[1.5, 0.0, 0.0]),
        roller=ad.LineVortex(centre=[[0.0, 0.0, 0.6]], axis=[[0, 1, 0]], strength=[4.0]),
    )
    leaves = ad.Leaves.random(3, jax.random.key(1), ad.Box(lo=[-0.3, -0.3, 0.8],
                                                           hi=[0.3, 0.3, 1.2]))
    dust = ad.Particles(positions=np.array([[0.0, 0.0, 1.0], [0.1, 0.2, 1.1],
                                            [-0.2, 0.1, 0.9], [0.3, -0.1, 1.0]]),
                        mass=1e-3, drag=2e-3)
    return ad.Scene(flow=flow, bodies={"leaves": leaves, "dust": dust})


@pytest.fixture(scope="module")
def traj(scene):
    traj = ad.simulate(scene, t1=T1, dt=DT, save_every=SAVE_EVERY,
                       substeps=ad.scenes.stable_substeps(scene, DT))
    assert bool(np.all(traj.finite))
    return traj


@pytest.fixture(scope="module")
def exported(traj, scene, tmp_path_factory):
    """export() once per axis convention, at 25 fps (frames off and on the saved grid)."""
    out = {}
    for up in ("y", "z"):
        folder = tmp_path_factory.mktemp(f"export_{up}")
        formats = ("npz", "csv", "gltf") if _has_pygltflib() else ("npz", "csv")
        out[up] = folder, ex.export(traj, folder, fps=25, up=up, triangles=scene,
                                    formats=formats)
    return out


def _has_pygltflib():
    try:
        import pygltflib  # noqa: F401
    except ImportError:
        return False
    return True


def hand_interp(t, a, s):
    """np.interp of every component of a (F, ...) along the frame axis at times s."""
    a = np.asarray(a, dtype=np.float64)
    flat = a.reshape(a.shape[0], -1)
    cols = [np.interp(s, np.asarray(t, np.float64), flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, -1).reshape((len(s), *a.shape[1:]))


def to_y(p):
    return np.asarray(p) @ C.T


def matrices(q_wxyz):
    """Rotation matrices from (w, x, y, z) quaternions, by scipy (scalar-last input)."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    flat = q.reshape(-1, 4)[:, [1, 2, 3, 0]]
    return Rotation.from_quat(flat).as_matrix().reshape(q.shape[:-1] + (3, 3))


def angle(a, b):
    """Rotation angle (rad) between unit quaternions a and b, any signs, from scipy."""
    ra, rb = Rotation.from_quat(a[..., [1, 2, 3, 0]]), Rotation.from_quat(b[..., [1, 2, 3, 0]])
    return (ra.inv() * rb).magnitude()


def same_rotation(a, b):
    """Max over quaternions of min(|a - b|, |a + b|): q and -q are one rotation."""
    return float(np.max(np.minimum(np.linalg.norm(a - b, axis=-1),
                                   np.linalg.norm(a + b, axis=-1))))


# --- resample -------------------------------------------------------------------------------

@pytest.mark.parametrize("fps", [24, 25, 30])
def test_frame_count_and_times(traj, fps):
    times, frames = ex.resample(traj, fps)
    n = FRAME_COUNTS[fps]
    np.testing.assert_allclose(times, np.arange(n) / fps, rtol=0, atol=1e-15)
    assert set(frames) == {"leaves", "dust"}
    assert frames["leaves"].positions.shape == (n, 3, 7, 3)
    assert frames["leaves"].centroids.shape == (n, 3, 3)
    assert frames["leaves"].orientations.shape == (n, 3, 4)
    assert frames["dust"].positions.shape == (n, 4, 3)
    assert frames["dust"].orientations is None


def test_float32_end_time_keeps_its_last_frame():
    """0.4 s in float32 is 0.4000000059604645 or, after arithmetic, a hair below 0.4; both
    must end on frame 12 at 30 fps, not lose it."""
    below = np.nextafter(np.float32(0.4), np.float32(0))
    assert float(below) < 0.4
    assert len(ex.frame_times(0.0, float(below), 30)) == 13
    assert len(ex.frame_times(0.0, float(np.float32(0.4)), 30)) == 13
    assert len(ex.frame_times(0.0, 0.39, 30)) == 12
    np.testing.assert_allclose(ex.frame_times(0.05, 0.2, 20), [0.05, 0.1, 0.15, 0.2])


@pytest.mark.parametrize("fps", [24, 25, 30])
def test_positions_are_the_hand_interpolation(traj, fps):
    times, frames = ex.resample(traj, fps)
    t = np.asarray(traj.times)
    for name in ("leaves", "dust"):
        np.testing.assert_allclose(frames[name].positions,
                                   hand_interp(t, traj[name].positions, times), atol=1e-12)
        np.testing.assert_allclose(frames[name].centroids,
                                   hand_interp(t, traj[name].centroids, times), atol=1e-12)


@pytest.mark.parametrize("fps", [24, 25, 30])
def test_orientations_are_slerp_of_the_saved_ones(traj, fps):
    """Unit; equal (up to sign) to the trajectory's where a frame time is a saved time; in
    between, rotated from the earlier saved frame by the fraction w of the angle to the next
    (slerp's constant angular velocity); one hemisphere from frame to frame."""
    times, frames = ex.resample(traj, fps)
    q = frames["leaves"].orientations
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    assert np.all(np.sum(q[1:] * q[:-1], -1) > 0)
    assert np.all(q[0, :, 0] >= 0)
    t = np.asarray(traj.times, np.float64)
    qt = np.asarray(traj["leaves"].orientations, np.float64)
    coinciding = 0
    for k, s in enumerate(times):
        i = min(int(np.floor(s * 60 + 1e-6)), len(t) - 2)  # saved frames are i / 60 s
        w = (s - t[i]) / (t[i + 1] - t[i])
        if abs(w) < 1e-5 or abs(w - 1) < 1e-5:
            j = i if abs(w) < 1e-5 else i + 1
            assert same_rotation(q[k], qt[j]) < 1e-5
            coinciding += 1
            continue
        total = angle(qt[i], qt[i + 1])
        np.testing.assert_allclose(angle(qt[i], q[k]), w * total, atol=2e-6)
        np.testing.assert_allclose(angle(q[k], qt[i + 1]), (1 - w) * total, atol=2e-6)
    assert coinciding >= 3  # 0, 0.2, 0.4 s at 25 fps; every other frame at 24 and 30 fps


def _spinning_trajectory(omega=2 * math.pi * 0.9, axis=(1.0, 2.0, 2.0), n=21, h=0.05):
    """A rigid spin about a fixed axis at a constant rate, centroid c(t) = g t^2; the saved
    quaternions have w >= 0 (as aerodiff stores them), so their sign flips at 180 degrees."""
    t = np.arange(n) * h
    axis = np.asarray(axis) / np.linalg.norm(axis)

    def q_true(s):
        half = 0.5 * omega * np.asarray(s)[..., None]
        return np.concatenate([np.cos(half), np.sin(half) * axis], -1)

    q = q_true(t)
    q = np.where(q[:, :1] < 0, -q, q)[:, None]  # (F, 1, 4)
    g = np.array([0.3, -0.2, -4.9])
    c = (t[:, None] ** 2 * g)[:, None]  # (F, 1, 3)
    verts = c[:, :, None] + np.zeros((1, 1, 7, 3))
    leaves = BodyTrajectory(verts, np.zeros_like(verts), c, q)
    dust = BodyTrajectory(c, np.zeros_like(c), c)
    times = np.asarray(t, np.float32)
    return (Trajectory(times, {"leaves": leaves, "dust": dust}, np.ones(n, bool),
                       RESULTS.successful), q_true, g, h)


def test_constant_spin_is_reproduced_exactly():
    """Slerp is exact for a constant-rate spin about a fixed axis, across the stored sign
    flip; linear interpolation of g t^2 errs by exactly w (1 - w) h^2 g."""
    traj, q_true, g, h = _spinning_trajectory()
    assert np.any(np.sum(np.asarray(traj["leaves"].orientations)[1:, 0]
                         * np.asarray(traj["leaves"].orientations)[:-1, 0], -1) < 0)
    times, frames = ex.resample(traj, 30)
    assert len(times) == 31
    q = frames["leaves"].orientations[:, 0]
    np.testing.assert_allclose(q, q_true(times), atol=1e-6)  # continuous: not even a sign off
    w = (times / h) % 1.0
    w = np.where(w > 1 - 1e-9, 0.0, w)
    expected = (times**2 + w * (1 - w) * h**2)[:, None] * g
    np.testing.assert_allclose(frames["dust"].centroids[:, 0], expected, atol=1e-6)
    np.testing.assert_allclose(frames["leaves"].centroids[:, 0], expected, atol=1e-6)


@pytest.mark.parametrize("fps", [0, -24, float("nan"), "24", True])
def test_bad_fps_is_refused(traj, fps):
    with pytest.raises(ValueError, match="fps must be a positive number"):
        ex.resample(traj, fps)


def test_bad_groups_formats_and_up_are_refused(traj, tmp_path):
    with pytest.raises(ValueError, match=r"groups must name body groups .*'dust', 'leaves'"):
        ex.resample(traj, 24, groups=["leafs"])
    with pytest.raises(ValueError, match="formats must be some of"):
        ex.export(traj, tmp_path, formats=("fbx",))
    with pytest.raises(ValueError, match="up must be 'y'"):
        ex.export(traj, tmp_path, up="x")
    assert list(tmp_path.iterdir()) == []


def test_nonfinite_trajectory_is_refused(tmp_path):
    traj, *_ = _spinning_trajectory()
    c = np.asarray(traj["dust"].centroids).copy()
    c[7:] = np.nan
    broken = Trajectory(traj.times, {"dust": BodyTrajectory(c, c, c)}, traj.finite,
                        RESULTS.nonfinite)
    with pytest.raises(ValueError, match=r"non-finite from t = 0\.35 s"):
        ex.export(broken, tmp_path, formats=("npz",))
    assert list(tmp_path.iterdir()) == []


def test_template_topology_needs_seven_vertices(tmp_path):
    traj, *_ = _spinning_trajectory()
    v = np.asarray(traj["leaves"].positions)[:, :, :5]
    odd = BodyTrajectory(v, v, traj["leaves"].centroids, traj["leaves"].orientations)
    odd_traj = Trajectory(traj.times, {"leaves": odd}, traj.finite, traj.result)
    with pytest.raises(ValueError, match="pass triangles="):
        ex.export(odd_traj, tmp_path, formats=("npz",))
    paths = ex.export(odd_traj, tmp_path, formats=("npz",), triangles={"leaves": [[0, 1, 2]]})
    np.testing.assert_array_equal(np.load(paths[0])["triangles"], [[0, 1, 2]])


def test_leaf_triangles_one_rule_for_every_way_of_naming_them(scene):
    """A Scene, a dict of body groups, a dict of index arrays, the Leaves, (T, 3) indices and
    None (the template for 7 vertices) name the same mesh; anything else is refused."""
    template = np.asarray(ad.leaf_template()[1])
    leaves = scene.bodies["leaves"]
    for given in (None, scene, dict(scene.bodies), {"leaves": template}, leaves, template,
                  template.tolist()):
        tris = leaf_triangles(given, "leaves", 7)
        assert tris.dtype == np.int64
        np.testing.assert_array_equal(tris, template)
    with pytest.raises(ValueError, match="dict with body group 'leaves'"):
        leaf_triangles({"dust": template}, "leaves", 7)
    with pytest.raises(ValueError, match=r"in \[0, 7\)"):
        leaf_triangles([[0, 1, 7]], "leaves", 7)
    with pytest.raises(ValueError, match="integer vertex indices"):
        leaf_triangles(template.astype(float), "leaves", 7)
    with pytest.raises(ValueError, match=r"plot: the leaves of 'leaves' have 5 vertices"):
        leaf_triangles(None, "leaves", 5, "plot")


# --- NPZ and CSV ----------------------------------------------------------------------------

def test_files_written(exported):
    for up in ("y", "z"):
        folder, paths = exported[up]
        names = {p.name for p in paths}
        expected = {"leaves.npz", "leaves.csv", "leaves_vertices.csv", "dust.npz", "dust.csv",
                    "export.json"}
        if _has_pygltflib():
            expected |= {"leaves.glb", "dust.glb"}
        assert names == expected
        assert all(p.is_file() and p.parent == folder for p in paths)
        manifest = json.loads((folder / "export.json").read_text())
        assert manifest["fps"] == 25 and manifest["frames"] == 11 and manifest["up"] == up
        assert manifest["units"] == {"length": "m", "time": "s"}
        assert manifest["groups"]["leaves"]["bodies"] == 3
        assert manifest["groups"]["dust"]["kind"] == "particles"


@pytest.mark.parametrize("up", ["y", "z"])
def test_npz_holds_the_resampled_trajectory(exported, traj, scene, up):
    folder, _ = exported[up]
    convert = to_y if up == "y" else np.asarray
    t = np.asarray(traj.times)
    times = np.arange(11) / 25
    with np.load(folder / "leaves.npz") as f:
        assert str(f["up"]) == up and float(f["fps"]) == 25 and str(f["units"]) == "m, s"
        np.testing.assert_allclose(f["times"], times, atol=1e-15)
        np.testing.assert_allclose(f["positions"],
                                   convert(hand_interp(t, traj["leaves"].centroids, times)),
                                   atol=1e-12)
        vertices = convert(hand_interp(t, traj["leaves"].positions, times))
        np.testing.assert_allclose(f["vertices"], vertices, atol=1e-12)
        np.testing.assert_array_equal(f["triangles"], scene.bodies["leaves"].triangles)
        q, mesh, pos = f["orientations"], f["mesh"], f["positions"]
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-12)
    # Orientations at saved times (0, 0.2, 0.4 s = saved frames 0, 12, 24) are the
    # trajectory's rotations, seen in the output frame: C R C^T.
    r_traj = matrices(np.asarray(traj["leaves"].orientations)[[0, 12, 24]])
    r_out = matrices(q[[0, 5, 10]])
    expected = C @ r_traj @ C.T if up == "y" else r_traj
    np.testing.assert_allclose(r_out, expected, atol=1e-5)
    # The mesh in the body frame, moved by the first frame's transform, is the first frame.
    r = matrices(q)  # (K, L, 3, 3)
    placed = np.einsum("klij,lvj->klvi", r, mesh) + pos[:, :, None]
    np.testing.assert_allclose(placed[0], vertices[0], atol=1e-6)
    # Later frames: the leaves flex (up to ~1.5 cm here), so no rigid motion of the mesh
    # fits exactly; the exported one fits about as well as the best (Kabsch, by scipy).
    err = np.linalg.norm(placed - vertices, axis=-1).max(-1)  # (K, L)
    for k in range(1, 11):
        for leaf in range(3):
            centred = vertices[k, leaf] - pos[k, leaf]
            best, _ = Rotation.align_vectors(centred, mesh[leaf])
            best_err = np.linalg.norm(best.apply(mesh[leaf]) - centred, axis=-1).max()
            assert err[k, leaf] <= 1.25 * best_err + 1e-3
    with np.load(folder / "dust.npz") as f:
        np.testing.assert_allclose(f["positions"],
                                   convert(hand_interp(t, traj["dust"].positions, times)),
                                   atol=1e-12)
        np.testing.assert_array_equal(f["orientations"],
                                      np.broadcast_to([1.0, 0.0, 0.0, 0.0], (11, 4, 4)))
        assert "vertices" not in f and "mesh" not in f


def test_y_up_is_z_up_turned(exported):
    """The same export in both frames: y-up height is z-up height, y-up z is -(z-up y)."""
    with np.load(exported["y"][0] / "dust.npz") as fy, \
            np.load(exported["z"][0] / "dust.npz") as fz:
        py, pz = fy["positions"], fz["positions"]
    np.testing.assert_array_equal(py[..., 0], pz[..., 0])
    np.testing.assert_array_equal(py[..., 1], pz[..., 2])
    np.testing.assert_array_equal(py[..., 2], -pz[..., 1])


def test_csv_rows_are_the_transforms(exported):
    folder, _ = exported["y"]
    with np.load(folder / "leaves.npz") as f:
        times, pos, q, verts = f["times"], f["positions"], f["orientations"], f["vertices"]
    with (folder / "leaves.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "time", "body", "px", "py", "pz", "qw", "qx", "qy", "qz"]
    rows = rows[1:]
    assert len(rows) == 11 * 3
    for row in rows:
        k, b = int(row[0]), int(row[2])
        assert float(row[1]) == pytest.approx(times[k], abs=1e-12)
        np.testing.assert_allclose([float(x) for x in row[3:6]], pos[k, b], rtol=1e-8,
                                   atol=1e-12)
        np.testing.assert_allclose([float(x) for x in row[6:10]], q[k, b], rtol=1e-8,
                                   atol=1e-12)
    assert {(int(r[0]), int(r[2])) for r in rows} == {(k, b) for k in range(11)
                                                      for b in range(3)}
    with (folder / "leaves_vertices.csv").open(newline="") as fh:
        vrows = list(csv.reader(fh))
    assert vrows[0] == ["frame", "time", "body", "vertex", "x", "y", "z"]
    assert len(vrows) - 1 == 11 * 3 * 7
    got = np.array([[float(x) for x in r[4:]] for r in vrows[1:]]).reshape(11, 3, 7, 3)
    np.testing.assert_allclose(got, verts, rtol=1e-8, atol=1e-12)
    with (folder / "dust.csv").open(newline="") as fh:
        drows = list(csv.reader(fh))[1:]
    assert len(drows) == 11 * 4
    assert all([float(x) for x in r[6:]] == [1.0, 0.0, 0.0, 0.0] for r in drows)


# --- glTF -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def glb(exported):
    pygltflib = pytest.importorskip("pygltflib")
    folder, _ = exported["y"]
    return {name: pygltflib.GLTF2.load(str(folder / f"{name}.glb"))
            for name in ("leaves", "dust")}


def read(doc, index):
    """An accessor's data as a float64 array (count, components) or (count,)."""
    acc = doc.accessors[index]
    view = doc.bufferViews[acc.bufferView]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
    data = np.frombuffer(doc.binary_blob(), dtype=dtype, count=acc.count * width,
                         offset=view.byteOffset + acc.byteOffset)
    return data.reshape(acc.count, width).squeeze(-1) if width == 1 else \
        data.reshape(acc.count, width)


def check_min_max(doc, index):
    acc, data = doc.accessors[index], read(doc, index)
    data = data.reshape(acc.count, -1)
    np.testing.assert_allclose(acc.min, data.min(0), rtol=1e-7)
    np.testing.assert_allclose(acc.max, data.max(0), rtol=1e-7)


def test_gltf_structure(glb):
    for name, count in (("leaves", 3), ("dust", 4)):
        doc = glb[name]
        assert doc.asset.version == "2.0" and doc.asset.extras["up"] == "y"
        root = doc.nodes[doc.scenes[doc.scene].nodes[0]]
        assert root.name == name and len(root.children) == count
        assert all(doc.nodes[c].mesh is not None for c in root.children)
        (anim,) = doc.animations
        per_node = 2 if name == "leaves" else 1
        assert len(anim.channels) == per_node * count
        assert {s.interpolation for s in anim.samplers} == {"LINEAR"}
        paths = sorted(ch.target.path for ch in anim.channels)
        expected = ["rotation"] * count * (per_node - 1) + ["translation"] * count
        assert paths == expected
        for i in range(len(doc.accessors)):
            check_min_max(doc, i)


def test_gltf_animation_is_the_converted_trajectory(glb, traj):
    """Sampler input = the frame times; translations = the y-up centroids interpolated by
    hand; rotations = the NPZ quaternions in (x, y, z, w) order, unit."""
    t = np.asarray(traj.times)
    times = np.arange(11) / 25
    for name in ("leaves", "dust"):
        doc = glb[name]
        (anim,) = doc.animations
        centroids = to_y(hand_interp(t, traj[name].centroids, times))
        root = doc.nodes[doc.scenes[0].nodes[0]]
        for ch in anim.channels:
            sampler = anim.samplers[ch.sampler]
            np.testing.assert_allclose(read(doc, sampler.input), times, rtol=0, atol=1e-7)
            assert doc.accessors[sampler.input].count == 11
            b = root.children.index(ch.target.node)
            out = read(doc, sampler.output)
            if ch.target.path == "translation":
                np.testing.assert_allclose(out, centroids[:, b], atol=2e-7)
                # aerodiff's height is glTF's y
                np.testing.assert_allclose(out[:, 1], hand_interp(
                    t, traj[name].centroids, times)[:, b, 2], atol=2e-7)
            else:
                np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-6)
                qt = np.asarray(traj[name].orientations)[[0, 12, 24], b]  # 0, 0.2, 0.4 s
                expected = C @ matrices(qt) @ C.T
                got = Rotation.from_quat(out[[0, 5, 10]]).as_matrix()  # scalar-last: glTF's
                np.testing.assert_allclose(got, expected, atol=1e-5)


def test_gltf_meshes_placed_by_the_first_frame_are_the_leaves(glb, traj):
    doc = glb["leaves"]
    root = doc.nodes[doc.scenes[0].nodes[0]]
    first = to_y(np.asarray(traj["leaves"].positions)[0])  # (L, V, 3), t = 0 is frame 0
    for b, index in enumerate(root.children):
        node = doc.nodes[index]
        prim = doc.meshes[node.mesh].primitives[0]
        verts = read(doc, prim.attributes.POSITION)
        assert doc.accessors[prim.attributes.POSITION].count == 7
        indices = read(doc, prim.indices).reshape(-1, 3)
        np.testing.assert_array_equal(indices, ad.leaf_template()[1])
        r = Rotation.from_quat(node.rotation).as_matrix()
        placed = verts @ r.T + np.asarray(node.translation)
        np.testing.assert_allclose(placed, first[b], atol=1e-5)
        assert doc.materials[prim.material].doubleSided


def test_gltf_particles_are_small_octahedra(glb, traj):
    doc = glb["dust"]
    root = doc.nodes[doc.scenes[0].nodes[0]]
    first = to_y(np.asarray(traj["dust"].positions)[0])
    for b, index in enumerate(root.children):
        node = doc.nodes[index]
        verts = read(doc, doc.meshes[node.mesh].primitives[0].attributes.POSITION)
        assert verts.shape == (6, 3)
        np.testing.assert_allclose(np.linalg.norm(verts, axis=-1), 0.005, rtol=1e-6)
        np.testing.assert_allclose(node.translation, first[b], atol=1e-6)
        assert node.rotation is None


def test_gltf_without_pygltflib_names_the_extra(traj, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pygltflib", None)  # import now raises ImportError
    with pytest.raises(ImportError, match=r"pip install aerodiff\[export\]"):
        ex.export(traj, tmp_path / "out")
    assert not (tmp_path / "out").exists()  # refused before writing anything


# --- aerodiff solve --export ------------------------------------------------------------------

# Three particles in a uniform wind whose velocity is free, no gravity: drag / mass = 40 /s,
# dt = 1/120 s, so semi-implicit Euler gives exactly x_n = x_0 + U dt (n - q (1 - q^n) / (1 - q))
# with q = 2/3. At 30 fps frame k is step n = 4 k, a saved frame (the solve saves every 1, 2
# or 4 steps), so the export must equal the closed form there.
# the solve problem of the command-line tests (its held-out bodies do not affect the export)
from tests.cli.test_cli import SOLVE_TOML  # noqa: E402


def test_cli_solve_export(tmp_path):
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(SOLVE_TOML)
    out, folder = tmp_path / "out", tmp_path / "anim"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = cli.main(["solve", str(scene_file), "--out", str(out), "--export",
                           str(folder), "--fps", "30", "--quiet"])
    assert status == 0, stdout.getvalue() + stderr.getvalue()
    report = json.loads((out / "report.json").read_text())
    assert {p.split("/")[-1] for p in report["files"]["export"]} >= {"dust.npz", "dust.csv",
                                                                    "export.json"}
    wind = np.asarray(scene_io.load(out / "solved.toml").scene.flow["wind"].velocity)
    x0 = np.array([[0.0, 0.0, 1.0], [0.0, 0.2, 1.0], [0.0, -0.2, 1.0]])
    n, q, dt = 4 * np.arange(16), 2 / 3, 1 / 120
    travel = dt * (n - q * (1 - q**n) / (1 - q))
    expected = to_y(x0[None] + travel[:, None, None] * wind)
    with np.load(folder / "dust.npz") as f:
        np.testing.assert_allclose(f["times"], np.arange(16) / 30, atol=1e-15)
        np.testing.assert_allclose(f["positions"], expected, atol=2e-6)
    if _has_pygltflib():
        assert (folder / "dust.glb").is_file()


@pytest.mark.parametrize("fps", ["0", "-24", "nan"])
def test_cli_refuses_a_bad_fps(tmp_path, fps):
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = cli.main(["solve", str(tmp_path / "scene.toml"), "--export", str(tmp_path),
                           "--fps", fps])
    assert status == 2 and "--fps must be a positive number" in stderr.getvalue()


# --- obstacles ------------------------------------------------------------------------------

def _obstacles():
    track = ad.Track([0.0, 0.4], [[0.0, 0.0, 0.2], [0.4, 0.0, 0.6]])
    faces = [[0, 1, 2], [0, 2, 3]]
    return {"lift": ad.BoxObstacle(track, [0.4, 0.3, 0.2]),
            "bin": ad.Bin([1.0, 0.0, 0.0], 0.3, 0.5, thickness=0.05, floor=0.03),
            "crate": ad.Bin([2.0, 0.0, 0.0], 0.3, 0.5, shape="square"),
            "ball": ad.SphereObstacle([0.0, 1.0, 0.5], 0.25),
            "post": ad.CylinderObstacle([0.0, -1.0, 0.0], [0.2, 0.0, 0.8], 0.1),
            "floor": ad.PlaneObstacle([0.0, 0.0, -0.5], [0.0, 0.3, 1.0]),
            "slide": ad.MeshObstacle([[0, 0, 1], [1, 0, 0.5], [1, 1, 0.5], [0, 1, 1]], faces)}


# compiled: evaluated op by op, the distances took seconds per obstacle
_distance = eqx.filter_jit(lambda obstacle, points: obstacle.signed_distance(points))


def test_obstacles_are_written_with_their_surfaces_and_keyframed_positions(traj, tmp_path):
    """Each obstacle's surface (every vertex on the solid's surface, a sheet's on its
    mid-surface, a bin's base over the solid it reaches under it) and its position at every
    frame (a Track's, interpolated by hand), in NPZ, CSV, glTF and the manifest, turned
    y-up."""
    obstacles = _obstacles()
    formats = ("npz", "csv", "gltf") if _has_pygltflib() else ("npz", "csv")
    written = ex.export(traj, tmp_path, fps=25, groups=["dust"], formats=formats,
                        obstacles=obstacles)
    names = {p.name for p in written}
    assert {"obstacles.npz", "obstacles.csv", "obstacles_mesh.csv",
            "obstacles_triangles.csv"} <= names
    times = np.arange(11) / 25
    z = np.load(tmp_path / "obstacles.npz")
    assert list(z["names"]) == list(obstacles)
    np.testing.assert_allclose(z["times"], times)
    lift = np.stack([np.interp(times, [0.0, 0.4], [a, b]) for a, b in ((0, 0.4), (0, 0),
                                                                        (0.2, 0.6))], -1)
    np.testing.assert_allclose(z["lift.positions"], to_y(lift), atol=1e-6)
    np.testing.assert_allclose(z["bin.positions"], to_y(np.tile([1.0, 0.0, 0.0], (11, 1))))
    for name, obstacle in obstacles.items():
        at = np.asarray(z[f"{name}.positions"][0]) @ C  # back to z-up
        mesh, tris = np.asarray(z[f"{name}.mesh"]) @ C + at, z[f"{name}.triangles"]
        assert tris.min() == 0 and tris.max() == len(mesh) - 1, name
        want = -0.02 if name == "slide" else np.zeros(len(mesh))  # a sheet's mid-surface
        if isinstance(obstacle, ad.Bin):  # the base is drawn over the solid reaching under it
            local = mesh - np.asarray(obstacle.centre)
            outer = float(obstacle.radius + obstacle.thickness)
            inset = outer - (np.hypot(local[:, 0], local[:, 1]) if obstacle.shape == "round"
                             else np.abs(local[:, :2]).max(1))
            want = np.where(np.abs(local[:, 2]) < 1e-6,
                            -np.minimum(min(float(obstacle.thickness), float(obstacle.floor)),
                                        inset), 0.0)
        d = np.asarray(_distance(obstacle, np.asarray(mesh, np.float32)))
        np.testing.assert_allclose(d, want, atol=1e-5, err_msg=name)
    with (tmp_path / "obstacles.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 11 * len(obstacles)
    row = next(r for r in rows if r["obstacle"] == "lift" and r["frame"] == "5")
    np.testing.assert_allclose([float(row[k]) for k in ("px", "py", "pz")],
                               z["lift.positions"][5], rtol=1e-7)
    with (tmp_path / "obstacles_triangles.csv").open() as f:
        assert sum(1 for r in csv.DictReader(f) if r["obstacle"] == "slide") == 2
    manifest = json.loads((tmp_path / "export.json").read_text())["obstacles"]
    assert manifest["lift"]["kind"] == "box" and manifest["lift"]["moving"] is True
    assert manifest["lift"]["centre"]["times"] == [0.0, pytest.approx(0.4)]
    assert manifest["crate"]["shape"] == "square" and manifest["bin"]["moving"] is False
    if "gltf" in formats:
        import pygltflib

        doc = pygltflib.GLTF2().load_binary(str(tmp_path / "obstacles.glb"))
        root = doc.nodes[doc.scenes[doc.scene].nodes[0]]
        assert [doc.nodes[c].name for c in root.children] == list(obstacles)
        (anim,) = doc.animations  # the lift's translation only: the rest stand
        (channel,) = anim.channels
        assert doc.nodes[channel.target.node].name == "lift"
        np.testing.assert_allclose(read(doc, anim.samplers[channel.sampler].output),
                                   z["lift.positions"], atol=1e-6)
        ball = doc.nodes[root.children[3]]
        np.testing.assert_allclose(ball.translation, z["ball.positions"][0], atol=1e-6)


def test_the_scene_given_for_the_leaves_triangles_brings_its_obstacles(traj, scene, tmp_path):
    """export(..., triangles=scene), as ``aerodiff solve --export`` calls it, writes the
    scene's obstacles too; ``obstacles={}`` none."""
    solid = eqx.tree_at(lambda s: s.obstacles, scene,
                        {"ball": ad.SphereObstacle([0.0, 0.0, -1.0], 0.5)})
    names = {p.name for p in ex.export(traj, tmp_path / "a", groups=["dust"],
                                       formats=("npz",), triangles=solid)}
    assert "obstacles.npz" in names
    names = {p.name for p in ex.export(traj, tmp_path / "b", groups=["dust"],
                                       formats=("npz",), triangles=solid, obstacles={})}
    assert "obstacles.npz" not in names


def test_bad_obstacles_are_refused_by_name(traj, tmp_path):
    with pytest.raises(TypeError, match="obstacles must be a Scene or a dict"):
        ex.export(traj, tmp_path, obstacles=[ad.SphereObstacle([0, 0, 0], 1.0)])
    renamed = Trajectory(traj.times, {"obstacles": traj["dust"]}, traj.finite, traj.result)
    with pytest.raises(ValueError, match="a body group is named 'obstacles'"):
        ex.export(renamed, tmp_path, obstacles={"ball": ad.SphereObstacle([0, 0, 0], 1.0)})
