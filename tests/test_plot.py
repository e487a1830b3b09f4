"""aerodiff.plot: streamlines with glyphs and stagnation lines, leaves, solves, animations.

Pictures are checked for content: the artists drawn (found by the gids the plot functions
give them) against closed forms (the Rankine half-body, the vortex in a uniform stream),
counts (a glyph per primitive, a line per body, a polygon per leaf triangle, a frame per
frame asked for) and rendered images that are not blank.
"""

import math
import sys

import jax
import matplotlib
import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import aerodiff as ad
from aerodiff import plot
from aerodiff.design import Outcome

matplotlib.use("Agg")


def rendered(fig) -> np.ndarray:
    """The figure rendered by Agg: RGB floats (H, W, 3) in [0, 1]."""
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3] / 255.0


def assert_not_blank(fig):
    rgb = rendered(fig)
    assert rgb.std() > 0.05
    colours = np.unique((rgb.reshape(-1, 3) * 255).astype(np.uint8), axis=0)
    assert len(colours) > 50  # a picture, not axes on white


def gids(ax, prefix: str) -> set[str]:
    return {a.get_gid() for a in ax.findobj() if (a.get_gid() or "").startswith(prefix)}


def by_gid(ax, gid: str):
    return [a for a in ax.findobj() if a.get_gid() == gid]


def first(ax, gid: str, kind: str, **props):
    """The first artist of type ``kind`` with the gid (and the given properties)."""
    return next(a for a in by_gid(ax, gid) if type(a).__name__ == kind
                and all(getattr(a, f"get_{k}")() == v for k, v in props.items()))


def stagnation_vertices(ax) -> np.ndarray:
    (lines,) = by_gid(ax, "stagnation")
    return np.concatenate(lines.get_segments())


# --- streamlines ----------------------------------------------------------------------------


U, NOSE = 1.5, 0.6
FLUX = 2 * math.pi * U * NOSE  # a line source of this flux in U x-hat: the nose at x = -0.6


@pytest.fixture(scope="module")
def rankine():
    flow = ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]), src=ad.LineSource([[0.0, 0.0, 0.0]], FLUX))
    fig = Figure(figsize=(7, 5))
    ax = fig.add_subplot()
    assert plot.streamlines(flow, "xy", extent=(-1.5, 3.0, -2.0, 2.0), ax=ax,
                            psi_contours=True) is ax
    return flow, fig, ax


def test_rankine_stagnation_line_is_the_analytic_half_body(rankine):
    """Uniform flow U x-hat plus a line source a: the dividing streamline is the Rankine
    half-body r(theta) = a (pi - theta) / (2 pi U sin theta), plus the x axis upstream of the
    body (from the source to the nose and from the nose upstream). The library's psi has its
    branch cut along -x, through the stagnation point: the plot must turn it away."""
    _, _, ax = rankine
    (point,) = by_gid(ax, "stagnation-points")
    np.testing.assert_allclose(point.get_xydata(), [[-NOSE, 0.0]], atol=1e-5)
    v = stagnation_vertices(ax)
    x, y = v[:, 0], v[:, 1]
    on_axis = (np.abs(y) < 1e-6) & (x < 1e-9)  # the source itself included
    body = v[~on_axis]
    theta = np.mod(np.arctan2(body[:, 1], body[:, 0]), 2 * math.pi)
    r = np.hypot(body[:, 0], body[:, 1])
    r_exact = FLUX * (math.pi - theta) / (2 * math.pi * U * np.sin(theta))
    assert np.max(np.abs(r - r_exact) / r_exact) < 0.02
    # both halves of the body, from the nose to the edge of the picture
    assert (body[:, 1] > 0).sum() > 50 and (body[:, 1] < 0).sum() > 50
    assert theta.min() < 0.8 and theta.max() > 2 * math.pi - 0.8
    assert np.any(np.isclose(theta, math.pi, atol=0.05))
    assert on_axis.sum() > 10 and x[on_axis].min() < -1.4  # upstream to the picture's edge


def test_psi_contours_are_levels_of_the_stream_function(rankine):
    """psi = U y + a theta / (2 pi) with theta in [0, 2 pi) (the cut downstream, inside the
    body): every contour vertex is on its level; none runs along the cut."""
    _, _, ax = rankine
    (cs,) = by_gid(ax, "psi")
    assert len(cs.levels) == 24
    checked = 0
    for level, path in zip(cs.levels, cs.get_paths(), strict=True):
        p = path.vertices
        p = p[np.hypot(p[:, 0], p[:, 1]) > 0.15]  # the angle is poorly resolved at the source
        theta = np.mod(np.arctan2(p[:, 1], p[:, 0]), 2 * math.pi)
        psi = U * p[:, 1] + FLUX * theta / (2 * math.pi)
        assert np.all(np.abs(psi - level) < 0.01 * FLUX)
        checked += len(p)
    assert checked > 500


def test_streamlines_picture_content(rankine):
    _, fig, ax = rankine
    (lines,) = by_gid(ax, "streamlines")
    assert len(lines.get_segments()) > 200
    speed = lines.get_array()
    assert speed.min() >= 0 and speed.max() > U  # coloured by speed, faster beside the body
    assert gids(ax, "glyph:") == {"glyph:source:src:0", "glyph:uniform:wind:0"}
    assert len(fig.axes) == 2  # the colour bar
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"
    assert_not_blank(fig)


def test_vortex_in_a_stream_on_a_plane_given_by_vectors():
    """Uniform U x-hat plus a vortex b (fig 2): the stagnation point is at y = b / (2 pi U)
    above the vortex; the dividing streamlines are psi = U y - b ln(r) / (2 pi) = psi_s."""
    b = 4.0
    flow = ad.Flow(wind=ad.Uniform([U, 0.0, 0.0]), swirl=ad.LineVortex([[0.0, 0.0, 0.0]], b))
    plane = ([0.3, -0.2, 0.7], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0])  # the x-y plane at z = 0.7
    extent = (-2.0, 2.0, -1.5, 2.0)
    y_s = b / (2 * math.pi * U)
    np.testing.assert_allclose(plot.stagnation_points(flow, plane, extent),
                               [[0.0, y_s, 0.7]], atol=1e-6)
    ax = Figure().add_subplot()
    plot.streamlines(flow, plane, extent, ax=ax, colorbar=False)
    v = stagnation_vertices(ax)
    x, y = v[:, 0], v[:, 1]
    r2 = x * x + y * y
    psi = U * y - b * np.log(r2) / (4 * math.pi)
    psi_s = U * y_s - b * math.log(y_s) / (2 * math.pi)
    speed = np.hypot(U - b * y / (2 * math.pi * r2), b * x / (2 * math.pi * r2))
    # away from the saddle (where v -> 0) |psi - psi_s| / |v| is the distance to the exact
    # streamline: within 1 mm (the grid's cells are 2.5 cm)
    away = np.hypot(x, y - y_s) > 0.1
    assert away.sum() > 200
    assert np.max(np.abs(psi - psi_s)[away] / speed[away]) < 1e-3
    # the closed loop round the vortex: its bottom solves psi(0, y) = psi_s for y < 0
    from scipy.optimize import brentq

    bottom = brentq(lambda y: U * y - b * math.log(-y) / (2 * math.pi) - psi_s, -1.0, -0.06)
    assert abs(y.min() - bottom) < 1e-3
    assert gids(ax, "glyph:") == {"glyph:vortex:swirl:0", "glyph:uniform:wind:0"}
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "y (m)"


def test_point_source_slice_traces_the_3d_rankine_body():
    """Uniform U x-hat plus a point source a seen in the x-z plane: no planar stream function,
    so the dividing streamlines are traced from the saddle at r_s = sqrt(a / (4 pi U)) along
    its eigenvectors. They lie on the 3D half-body r = sqrt(a (1 + cos t) / (2 pi U)) / sin t
    (Stokes stream function U r^2 sin^2 t / 2 - a cos t / (4 pi) = a / (4 pi))."""
    a = 4 * math.pi * 0.25
    flow = ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0]), src=ad.PointSource([[0.0, 0.0, 0.0]], a))
    ax = Figure().add_subplot()
    plot.streamlines(flow, "xz", extent=(-1.5, 3.0, -1.5, 1.5), ax=ax, colorbar=False)
    (point,) = by_gid(ax, "stagnation-points")
    np.testing.assert_allclose(point.get_xydata(), [[-0.5, 0.0]], atol=1e-6)
    v = stagnation_vertices(ax)
    off_axis = v[np.abs(v[:, 1]) > 1e-3]
    t = np.arctan2(np.abs(off_axis[:, 1]), off_axis[:, 0])
    r_exact = np.sqrt(a * (1 + np.cos(t)) / (2 * math.pi)) / np.sin(t)
    assert np.max(np.abs(np.hypot(*off_axis.T) - r_exact) / r_exact) < 0.02
    assert len(off_axis) > 300 and ax.get_ylabel() == "z (m)"
    assert gids(ax, "glyph:") == {"glyph:point-source:src:0", "glyph:uniform:wind:0"}


def test_a_glyph_per_primitive_of_every_kind():
    """Figure 1: each primitive drawn by its kind and sign, named, vortices turning their way."""
    flow = ad.Flow(
        wind=ad.Uniform([0.5, 0.5, 0.0]),
        up=ad.Uniform([0.0, 0.0, 1.0]),  # across the x-y plane: a dot in a circle
        src=ad.LineSource([[-2.0, 1.5, 0.0]], 1.0),
        sink=ad.LineSource([[2.0, 1.5, 0.0]], -1.0),
        swirl=ad.LineVortex([[-2.0, -1.5, 0.0], [2.0, -1.5, 0.0]], [2.0, -2.0]),
        cyclone=ad.SpiralVortex([[0.0, -2.0, 0.0]], 2.0, -1.0),
        cyl=ad.LineDoublet([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]),
        ball=ad.PointSource([[0.0, 2.0, 0.3]], -1.0),
        dip=ad.PointDoublet([[1.0, 0.5, 0.0]], [[0.0, 1.0, 0.0]]),
        far=ad.LineVortex([[10.0, 0.0, 0.0]], 1.0),  # outside the picture: no glyph
    )
    fig = Figure(figsize=(6, 6))
    ax = fig.add_subplot()
    plot.streamlines(flow, "xy", extent=(-3, 3, -3, 3), ax=ax, stagnation=False, density=0.6)
    assert gids(ax, "glyph:") == {
        "glyph:uniform:wind:0", "glyph:uniform:up:0", "glyph:source:src:0",
        "glyph:sink:sink:0", "glyph:vortex:swirl:0", "glyph:vortex:swirl:1",
        "glyph:spiral:cyclone:0", "glyph:doublet:cyl:0", "glyph:point-sink:ball:0",
        "glyph:point-doublet:dip:0"}
    assert not by_gid(ax, "stagnation")

    def texts(gid):
        return [a.get_text() for a in by_gid(ax, gid) if hasattr(a, "get_text")]

    assert "+" in texts("glyph:source:src:0") and "\u2212" in texts("glyph:sink:sink:0")
    assert "swirl[1]" in texts("glyph:vortex:swirl:1")
    assert {"+", "\u2212"} <= set(texts("glyph:doublet:cyl:0"))
    rendered(fig)  # arrows need a renderer for their paths

    def turning(gid, centre):
        """Signed angle swept by a vortex glyph's arc about its centre (> 0: counter-clockwise)."""
        arc = first(ax, gid, "FancyArrowPatch")
        p = arc.get_path().vertices[:30] - np.asarray(centre)
        return np.sum(p[:-1, 0] * p[1:, 1] - p[:-1, 1] * p[1:, 0])

    assert turning("glyph:vortex:swirl:0", (-2.0, -1.5)) > 0  # positive b: counter-clockwise
    assert turning("glyph:vortex:swirl:1", (2.0, -1.5)) < 0
    assert_not_blank(fig)


def test_streamlines_refuse_bad_planes_and_extents():
    flow = ad.Flow(wind=ad.Uniform([1.0, 0.0, 0.0]))
    with pytest.raises(ValueError, match="plane must be one of"):
        plot.streamlines(flow, "side")
    with pytest.raises(ValueError, match="must not be parallel"):
        plot.streamlines(flow, ([0, 0, 0], [1, 0, 0], [2, 0, 0]))
    with pytest.raises(ValueError, match="extent must be"):
        plot.streamlines(flow, "xy", extent=(1, 0, 0, 1))
    with pytest.raises(TypeError, match="Flow or a primitive"):
        plot.streamlines("wind")


# --- leaves, trajectories, regions ----------------------------------------------------------


@pytest.fixture(scope="module")
def sim():
    """3 leaves and 2 particles blown about for 0.25 s: 6 saved frames."""
    flow = ad.Flow(wind=ad.Uniform([1.5, 0.0, 0.0]),
                   cyclone=ad.LineVortex([[0.5, 0.0, 0.0]], strength=3.0))
    leaves = ad.Leaves.random(3, jax.random.key(0), ad.Box([-0.3, -0.2, 0.3], [0.3, 0.2, 0.6]))
    dust = ad.Particles(positions=np.array([[0.0, 0.0, 0.5], [0.1, 0.1, 0.6]]), mass=1e-3,
                        drag=2e-3)
    scene = ad.Scene(flow=flow, bodies={"leaves": leaves, "dust": dust},
                     ground=ad.Ground(height=0.0))
    traj = ad.simulate(scene, t1=0.25, dt=1 / 240, save_every=12)
    assert traj.times.shape == (6,)
    return scene, traj


def flat_and_upright_leaves():
    """Two flat (dome 0) template leaves: one lying flat (normal z), one standing up in the
    x-z plane (normal y), for two frames, the second 1 m further along x."""
    verts, tris = ad.leaf_template(dome=0.0)
    upright = verts[:, [0, 2, 1]]  # (x, y, z) -> (x, 0, y): the leaf in the x-z plane
    frame = np.stack([verts + [0.0, 0.0, 0.5], upright + [0.3, 0.0, 0.5]])  # (L, V, 3)
    pos = np.stack([frame, frame + [1.0, 0.0, 0.0]])  # (F, L, V, 3)
    body = ad.BodyTrajectory(positions=pos, velocities=np.zeros_like(pos),
                             centroids=pos.mean(axis=2))
    traj = ad.Trajectory(times=np.array([0.0, 1.0]), bodies={"leaves": body},
                         finite=np.ones(2, bool), result=ad.RESULTS.successful)
    return traj, np.asarray(tris)


@pytest.mark.parametrize("projection", ["3d", "xz"])
def test_leaves_are_shaded_triangles_one_polygon_per_triangle(projection):
    traj, tris = flat_and_upright_leaves()
    fig = Figure()
    ax = fig.add_subplot(projection="3d") if projection == "3d" else fig.add_subplot()
    plot.leaves(traj, "leaves", ax=ax, projection=projection, light=(0, 0, 1), ambient=0.3,
                color="tab:blue", paths=False)
    rendered(fig)  # 3D collections project their polygons when drawn
    base = np.asarray(matplotlib.colors.to_rgb("tab:blue"))
    for f in (0, 1):
        (coll,) = by_gid(ax, f"leaves:leaves:frame:{f}")
        assert len(coll.get_paths()) == 2 * len(tris)
        # lit from above: the flat leaf at full brightness, the upright one at the ambient
        shades = np.sort(np.unique(np.round(coll.get_facecolor()[:, :3] / base, 6), axis=0)[:, 0])
        np.testing.assert_allclose(shades, [0.3, 1.0], atol=1e-6)
    if projection == "xz":
        (coll,) = by_gid(ax, "leaves:leaves:frame:1")
        xs = np.concatenate([p.vertices[:, 0] for p in coll.get_paths()])
        np.testing.assert_allclose([xs.min(), xs.max()], [1.0 - 0.035, 1.3 + 0.035])


def test_leaves_of_a_simulation_at_chosen_frames(sim):
    scene, traj = sim
    fig = Figure(figsize=(6, 4))
    ax = fig.add_subplot(projection="3d")
    plot.leaves(traj, "leaves", frames=[0, 2, -1], ax=ax, triangles=scene, scale=3.0)
    rendered(fig)
    assert gids(ax, "leaves:") == {f"leaves:leaves:frame:{f}" for f in (0, 2, 5)}
    for coll in (a for a in ax.findobj() if (a.get_gid() or "").startswith("leaves:")):
        assert len(coll.get_paths()) == 3 * 6  # 3 leaves of 6 triangles
    assert len(gids(ax, "path:")) == 3
    assert_not_blank(fig)
    with pytest.raises(ValueError, match="not a group of leaves"):
        plot.leaves(traj, "dust", ax=ax)
    with pytest.raises(ValueError, match="out of range"):
        plot.leaves(traj, "leaves", frames=[6], ax=ax)


def test_trajectories_draw_targets_and_regions(sim):
    _, traj = sim
    mouth = ad.Disk(centre=[1.0, 0.0, 0.2], normal=[0.0, 0.0, 1.0], radius=0.3)
    targets = [ad.Capture("dust", region=mouth, by=0.25),
               ad.Keyframe("leaves", time=0.25, region=ad.Box([0.5, -1, 0], [1.5, 1, 0.4])),
               ad.Avoid("leaves", region=ad.Sphere([0.2, 0.0, 0.8], 0.1)),
               ad.Path("dust", points=[[0, 0, 0.5], [0.5, 0, 0.4], [1, 0, 0.2]],
                       times=[0.05, 0.15, 0.25])]
    fig = Figure()
    ax = fig.add_subplot()
    plot.trajectories(traj, "leaves", ax=ax, projection="xz", targets=targets)
    assert gids(ax, "trajectory:") == {f"trajectory:leaves:{b}" for b in range(3)}
    assert {g.split(":")[2] for g in gids(ax, "region:")} == {"Capture", "Keyframe", "Avoid",
                                                               "Path"}
    # the mouth seen edge on: a line at its height across its diameter
    edge = first(ax, "region:0:Capture", "Line2D")
    np.testing.assert_allclose(edge.get_ydata(), 0.2, atol=1e-9)
    np.testing.assert_allclose([edge.get_xdata().min(), edge.get_xdata().max()], [0.7, 1.3],
                               atol=1e-3)
    box = first(ax, "region:1:Keyframe", "Rectangle")
    np.testing.assert_allclose([box.get_x(), box.get_y(), box.get_width(), box.get_height()],
                               [0.5, 0.0, 1.0, 0.4])
    ball = first(ax, "region:2:Avoid", "Circle")
    np.testing.assert_allclose([*ball.center, ball.radius], [0.2, 0.8, 0.1])
    keys = first(ax, "region:3:Path", "Line2D", marker="o")
    np.testing.assert_allclose(keys.get_xydata(), [[0, 0.5], [0.5, 0.4], [1, 0.2]])
    assert_not_blank(fig)
    # in 3D: wireframes
    ax3 = Figure().add_subplot(projection="3d")
    plot.regions(targets, ax3, projection="3d")
    assert len(by_gid(ax3, "region:1:Keyframe")) == 6 + 1  # 2 rectangles, 4 edges, a label


# --- solves ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def design(sim):
    """A DesignResult as solve() makes one, built by hand: a solve costs compile time."""
    scene, traj = sim
    before = jax.tree.map(lambda a: a, traj)
    rows = [{"step": k + 1, "loss": 10.0 ** (1 - k), "best_loss": 10.0 ** (1 - k),
             "met": [m, 0], "finite": True, "seconds": 0.1} for k, m in enumerate([0, 1, 2, 2])]
    report = [{"target": "Capture(dust)", "bodies": "dust", "met": 2, "total": 2,
               "fraction": 1.0},
              {"target": "Keyframe(leaves)", "bodies": "leaves", "met": 0, "total": 3,
               "fraction": 0.0}]
    initial = [dict(r, met=0, fraction=0.0) for r in report]
    return ad.DesignResult(scene=scene, parameters={}, initial_parameters={}, history=rows,
                           report=report, initial_report=initial, holdout_report=None,
                           result=Outcome.max_steps, stats={"iterations": 4},
                           trajectory=traj, initial_trajectory=before)


def test_history_shows_loss_on_a_log_scale_and_targets_met(design):
    fig = Figure()
    ax = fig.add_subplot()
    assert plot.history(design, ax=ax) is ax
    assert ax.get_yscale() == "log"
    (loss,) = by_gid(ax, "loss")
    np.testing.assert_allclose(loss.get_xydata(), [[1, 10], [2, 1], [3, 0.1], [4, 0.01]])
    (twin,) = (a for a in fig.axes if a is not ax)
    (met0,) = by_gid(twin, "met:0")
    (met1,) = by_gid(twin, "met:1")
    np.testing.assert_allclose(met0.get_ydata(), [0, 0.5, 1, 1])
    np.testing.assert_allclose(met1.get_ydata(), [0, 0, 0, 0])
    assert "max_steps" in ax.get_title()
    assert_not_blank(fig)


def test_before_after_side_by_side_on_one_scale(design):
    mouth = ad.Disk(centre=[1.0, 0.0, 0.2], normal=[0.0, 0.0, 1.0], radius=0.3)
    fig = Figure(figsize=(10, 4))
    axes = fig.subplots(1, 2)
    assert plot.before_after(design, "dust", targets=[mouth], ax=axes) is fig
    for a in axes:
        assert gids(a, "trajectory:") == {"trajectory:dust:0", "trajectory:dust:1"}
        assert gids(a, "region:") == {"region:0:Disk"}
    assert axes[0].get_title() == "before: targets met 0/2"
    assert axes[1].get_title() == "after: targets met 2/2"
    assert axes[0].get_xlim() == axes[1].get_xlim()
    assert axes[0].get_ylim() == axes[1].get_ylim()
    assert_not_blank(fig)


# --- animation ------------------------------------------------------------------------------


def test_animate_writes_a_gif_with_the_frames_asked_for(sim, tmp_path, capsys):
    from PIL import Image

    _, traj = sim
    path = plot.animate(traj, "leaves", tmp_path / "leaves.gif", frames=9, fps=12,
                        size=(3, 2), dpi=50, scale=3.0)
    assert path == tmp_path / "leaves.gif"
    with Image.open(path) as gif:
        assert gif.n_frames == 9
        assert gif.size == (150, 100)
        assert abs(gif.info["duration"] - 1000 / 12) <= 10  # GIF keeps centiseconds
        gif.seek(4)
        assert np.asarray(gif.convert("RGB"), float).std() > 10  # not blank
    assert "9/9 frames" in capsys.readouterr().err
    # every saved frame, particles as dots in a side view, quietly
    path = plot.animate(traj, "dust", tmp_path / "dust.gif", size=(3, 2), dpi=40,
                        projection="xz", progress=False)
    with Image.open(path) as gif:
        assert gif.n_frames == traj.times.shape[0]
    assert capsys.readouterr().err == ""


def test_animate_mp4_needs_ffmpeg(sim, tmp_path, monkeypatch):
    _, traj = sim
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        plot.animate(traj, "dust", tmp_path / "dust.avi")
    with monkeypatch.context() as m:
        m.setitem(sys.modules, "imageio_ffmpeg", None)  # as if not installed
        with pytest.raises(RuntimeError, match="pip install imageio-ffmpeg"):
            plot.animate(traj, "dust", tmp_path / "dust.mp4")
    ffmpeg = pytest.importorskip("imageio_ffmpeg")
    path = plot.animate(traj, "dust", tmp_path / "dust.mp4", frames=7, size=(2.05, 1.5),
                        dpi=50, projection="xy", progress=False)
    frames, _ = ffmpeg.count_frames_and_secs(str(path))
    assert frames == 7


# --- plot.trajectories ------------------------------------------------------------------


@pytest.fixture(scope="module")
def straight():
    """Two bodies on known straight paths: frames at t = 0, 1, 2 s."""
    t = np.array([0.0, 1.0, 2.0])
    c = np.stack([np.stack([t, 0 * t, 1 + t], -1), np.stack([-t, 1 + 0 * t, 2 * t], -1)], 1)
    body = ad.BodyTrajectory(positions=c, velocities=np.zeros_like(c), centroids=c)
    return ad.Trajectory(times=t, bodies={"dust": body}, finite=np.ones(3, bool),
                         result=ad.RESULTS.successful), c


@pytest.mark.parametrize("projection, axes", [("xz", (0, 2)), ("xy", (0, 1)), ("yz", (1, 2))])
def test_trajectories_draws_one_line_per_body_through_the_centroids(straight, projection,
                                                                     axes):
    from matplotlib.figure import Figure

    traj, c = straight
    ax = Figure().add_subplot()
    assert plot.trajectories(traj, "dust", ax=ax, projection=projection, ground=0.0) is ax
    paths = [line for line in ax.lines if line.get_label() != "ground"]
    assert len(paths) == 2
    for b, line in enumerate(paths):
        np.testing.assert_allclose(line.get_xydata(), c[:, b][:, list(axes)])
    grounds = [line for line in ax.lines if line.get_label() == "ground"]
    assert len(grounds) == (1 if 2 in axes else 0)  # the ground line where z is shown
    if grounds:
        np.testing.assert_allclose(grounds[0].get_ydata(), 0.0)
    # start and end markers at the first and last centroids
    start, end = ax.collections[:2]
    np.testing.assert_allclose(start.get_offsets(), c[0][:, list(axes)])
    np.testing.assert_allclose(end.get_offsets(), c[-1][:, list(axes)])


def test_trajectories_3d_and_new_figures(straight):
    from matplotlib.figure import Figure

    traj, c = straight
    ax = Figure().add_subplot(projection="3d")
    plot.trajectories(traj, "dust", ax=ax, projection="3d")
    x, y, z = ax.lines[0].get_data_3d()
    np.testing.assert_allclose(np.stack([x, y, z], -1), c[:, 0])
    import matplotlib.pyplot as plt

    ax = plot.trajectories(traj, "dust")  # no ax: a new pyplot figure
    assert ax.get_xlabel() == "x (m)" and ax.get_ylabel() == "z (m)"
    plt.close(ax.figure)


def test_trajectories_refuses_bad_input(straight):
    from matplotlib.figure import Figure

    traj, _ = straight
    with pytest.raises(ValueError, match="projection must be one of"):
        plot.trajectories(traj, "dust", projection="side")
    with pytest.raises(KeyError, match="no body group 'leaves'"):
        plot.trajectories(traj, "leaves", ax=Figure().add_subplot())
    with pytest.raises(ValueError, match="3D Axes"):
        plot.trajectories(traj, "dust", ax=Figure().add_subplot(), projection="3d")
