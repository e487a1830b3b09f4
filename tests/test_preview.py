"""Live preview: update() re-simulates without recompiling and redraws the figure in place."""

import equinox as eqx
import matplotlib
import numpy as np
import pytest

import aerodiff as ad
from aerodiff import preview
from aerodiff._tracing import TRACES

matplotlib.use("Agg")

T1, DT = 0.5, 1 / 50
WIND = 2.0


def _preview_traces():
    return TRACES["preview.streamlines"] + TRACES["preview.simulate"]


def _scene():
    # Particles already moving with the wind, no gravity: at the initial wind they drift
    # exactly x0 + u t (drag acts on the zero relative velocity only).
    x0 = np.stack([np.linspace(-1.0, 1.0, 6), np.linspace(-0.5, 0.5, 6), np.full(6, 0.5)], 1)
    flow = ad.Flow(wind=ad.Uniform(velocity=[WIND, 0.0, 0.0]),
                   swirl=ad.LineVortex(centre=[[0.0, 0.0, 0.0]], strength=[1.0],
                                       core_radius=0.3))
    dust = ad.Particles(x0, velocities=np.tile([WIND, 0.0, 0.0], (6, 1)), mass=1e-3, drag=2e-3)
    return ad.Scene(flow=flow, bodies={"dust": dust}, gravity=(0.0, 0.0, 0.0)), x0


@pytest.fixture(scope="module")
def pv():
    scene, x0 = _scene()
    # Vortex strength 0 to start, so that the start is the closed form.
    scene = eqx.tree_at(lambda s: s.flow.groups["swirl"].strength, scene,
                        np.zeros(1, np.float32))
    p = preview.Preview(scene, {"flow.swirl.strength": (-3.0, 3.0),
                                "flow.wind.velocity[0]": (0.5, 4.0)},
                        T1, DT, group="dust", save_every=5, substeps=2)
    return p, scene, x0


def _line_xy(p):
    return np.stack([np.stack(line.get_data(), -1) for line in p.lines], 1)  # (F, B, 2)


def test_initial_paths_are_the_closed_form(pv):
    p, _, x0 = pv
    times = np.arange(0.0, T1 + 1e-9, 5 * DT)
    drawn = _line_xy(p)
    want = np.stack([x0[None, :, 0] + WIND * times[:, None],
                     np.broadcast_to(x0[None, :, 2], (times.size, 6))], -1)
    np.testing.assert_allclose(drawn, want, atol=1e-4)
    assert len(p.lines) == 6
    assert p.values == {"flow.swirl.strength": 0.0, "flow.wind.velocity[0]": WIND}


def test_update_redraws_without_retrace_and_matches_simulate(pv):
    p, scene, _ = pv
    before = _line_xy(p).copy()
    flow_artists = len(p.ax_flow.collections)
    traces = _preview_traces()
    sim_traces = TRACES["simulate"]
    p.update(**{"flow.swirl.strength": 2.5, "flow.wind.velocity[0]": 3.0})
    p.update(**{"flow.swirl.strength": -1.5})
    assert _preview_traces() == traces, "update() recompiled the simulation"
    assert TRACES["simulate"] == sim_traces
    after = _line_xy(p)
    assert np.abs(after - before).max() > 0.05

    # The drawn paths are the simulation of the scene with those values set.
    want_scene = eqx.tree_at(
        lambda s: (s.flow.groups["swirl"].strength, s.flow.groups["wind"].velocity), scene,
        (np.array([-1.5], np.float32), np.array([3.0, 0.0, 0.0], np.float32)))
    traj = ad.simulate(want_scene, T1, DT, save_every=5, substeps=2)
    c = np.asarray(traj["dust"].centroids)
    np.testing.assert_allclose(after, c[..., [0, 2]], atol=1e-5)
    np.testing.assert_allclose(p.centroids, c, atol=1e-5)
    assert "-1.5" in p.ax_paths.get_title()
    assert len(p.ax_flow.collections) >= 1 and flow_artists >= 1
    assert p.last_update_s > 0.0


def test_update_clips_and_rejects_unknown(pv):
    p, _, _ = pv
    p.update(**{"flow.swirl.strength": 99.0})
    assert p.values["flow.swirl.strength"] == 3.0
    with pytest.raises(ValueError, match="unknown parameter"):
        p.update(nope=1.0)


def test_bad_arguments():
    scene, _ = _scene()
    with pytest.raises(ValueError, match="lo < hi"):
        preview.Preview(scene, {"flow.swirl.strength": (1.0, -1.0)}, T1, DT, group="dust")
    with pytest.raises(ValueError, match="no body group"):
        preview.Preview(scene, {"flow.swirl.strength": (-1.0, 1.0)}, T1, DT, group="leaves")
    with pytest.raises(ValueError, match=r"flow\.swirl\.strength"):
        preview.Preview(scene, {"flow.swirl.strenght": (-1.0, 1.0)}, T1, DT, group="dust")


def test_widget_has_a_slider_per_parameter(pv):
    pytest.importorskip("ipywidgets")
    p, _, _ = pv
    box = p.widget()
    sliders = box.children[:-1]
    assert [s.description for s in sliders] == list(p.names)
    traces = _preview_traces()
    before = _line_xy(p).copy()
    sliders[1].value = 1.0  # the wind slider drives update()
    assert p.values["flow.wind.velocity[0]"] == pytest.approx(1.0)
    assert _preview_traces() == traces
    assert np.abs(_line_xy(p) - before).max() > 0.05


def test_streamlines_follow_the_flow_and_redraw_in_place(pv):
    p, scene, _ = pv
    p.update(**{"flow.swirl.strength": 2.0, "flow.wind.velocity[0]": 1.0})
    stream = [c for c in p.ax_flow.collections if c.get_gid() == "streamlines"]
    assert len(stream) == 1
    seg = np.asarray(stream[0].get_segments())  # (S, 2, 2) in the xy plane
    assert len(seg) > 100
    mid = 0.5 * (seg[:, 0] + seg[:, 1])
    want_scene = eqx.tree_at(
        lambda s: (s.flow.groups["swirl"].strength, s.flow.groups["wind"].velocity), scene,
        (np.array([2.0], np.float32), np.array([1.0, 0.0, 0.0], np.float32)))
    v = np.asarray(want_scene.flow.velocity(np.concatenate([mid, np.zeros((len(mid), 1))], 1)
                                            .astype(np.float32), 0.0))[:, :2]
    d = seg[:, 1] - seg[:, 0]
    cos = np.sum(d * v, 1) / (np.linalg.norm(d, axis=1) * np.linalg.norm(v, axis=1))
    assert np.median(cos) > 0.999 and cos.min() > 0.9  # along the flow, in its sense
    colours = np.asarray(stream[0].get_array())
    np.testing.assert_allclose(np.median(colours), np.median(np.linalg.norm(v, axis=1)),
                               rtol=0.05)
    # the same artists, updated: one arrow head per seed, one glyph (marker and label)
    assert len(p.ax_flow.collections) == 2
    assert [a.get_gid() for a in p.ax_flow.lines] == ["glyph:vortex:swirl:0"]
    p.update(**{"flow.swirl.strength": -2.0})
    assert [a.get_gid() for a in p.ax_flow.lines] == ["glyph:vortex:swirl:0"]
    assert p.ax_flow.lines[0].get_marker() == r"$\circlearrowright$"


def test_the_paths_panel_draws_the_obstacles_and_moves_them_with_their_slider():
    """The scene's obstacles under the paths, as plot.regions draws them; a slider on an
    obstacle's position redraws its section there."""
    x0 = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.2]])
    scene = ad.Scene(ad.Flow(wind=ad.Uniform([0.0, 0.0, 0.0])),
                     {"dust": ad.Particles(x0, drag=0.0)},
                     obstacles={"box": ad.BoxObstacle([0.0, 0.0, 0.2], [0.6, 0.6, 0.4]),
                                "bin": ad.Bin([1.0, 0.0, 0.0], 0.3, 0.5)})
    p = preview.Preview(scene, {"obstacles.box.centre[0]": (-0.5, 0.5)}, 0.2, 0.02,
                        group="dust", save_every=5, substeps=25, streamlines=False)
    gids = {a.get_gid() for a in p.obstacle_artists}
    assert gids == {"region:0:obstacle", "region:1:obstacle"}

    def box_x():
        (patch,) = [a for a in p.obstacle_artists if a.get_label() == "box (obstacle)"]
        x = patch.get_path().vertices[:, 0]
        return 0.5 * (x.min() + x.max())

    assert box_x() == pytest.approx(0.0, abs=0.01)
    p.update(**{"obstacles.box.centre[0]": 0.4})
    assert box_x() == pytest.approx(0.4, abs=0.01)
    assert len(p.obstacle_artists) == len({id(a) for a in p.obstacle_artists})
    assert {a.get_gid() for a in p.obstacle_artists} == gids
