"""Live preview: the paper's "simulate, preview, change" loop in a notebook.

``Preview(scene, {"flow.cyclone.strength": (-10, 10)}, t1=4.0, dt=1/240)`` compiles one
simulation of ``scene`` as a function of the chosen parameters, draws the flow's streamlines
and the paths of a body group, and ``update(**values)`` re-simulates with new values (no
recompile: the parameters are traced inputs) and redraws both in place (the streamlines are
traced by a compiled function too, so a change costs no matplotlib ``streamplot``).
``widget()`` wires ipywidgets sliders to ``update``.

A parameter is named as for :func:`~aerodiff.free` (``flow.<group>.<field>``, ...), with an
optional element index: ``"flow.wind.velocity[0]"`` is the x component of the wind only;
without an index a slider's value fills the whole parameter (e.g. a group of one vortex).
"""

from __future__ import annotations

import re
import time

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Float

from ._tracing import traced
from .design import free, value_at
from .flow.analysis import (
    PlaneFrame,
    check_extent,
    default_extent,
    inside,
    plane_frame,
    primitive_points,
    seed_grid,
    trace_streaks,
)
from .flow.field import Flow
from .flow.primitives import LineVortex, SpiralVortex
from .plot.glyphs import GLYPH_COLOURS, glyph_kind, glyph_label, turns_counter_clockwise
from .scene import Scene
from .scenes import stable_substeps
from .sim import simulate

_VIEWS = {"xz": (0, 2), "xy": (0, 1), "yz": (1, 2)}
_INDEX = re.compile(r"^(?P<name>[^\[\]]+)(\[(?P<index>[0-9, ]+)\])?$")


def _parse(name: str) -> tuple[str, tuple[int, ...] | None]:
    m = _INDEX.match(name.strip())
    if m is None:
        raise ValueError(f"Preview: cannot read the parameter name {name!r} "
                         "(expected e.g. 'flow.cyclone.strength' or 'flow.wind.velocity[0]')")
    index = m.group("index")
    return m.group("name"), (tuple(int(i) for i in index.split(",")) if index else None)


def _set(scene: Scene, paths, indices, values) -> Scene:
    """``scene`` with each parameter (or its indexed element) set to its slider value."""
    old = tuple(jnp.asarray(value_at(scene, p)) for p in paths)
    new = []
    for o, idx, v in zip(old, indices, values, strict=True):
        v = jnp.asarray(v, o.dtype)
        new.append(jnp.full(o.shape, v, o.dtype) if idx is None else o.at[idx].set(v))
    return eqx.tree_at(lambda s: tuple(value_at(s, p) for p in paths), scene, replace=tuple(new))


def _sliders(scene: Scene, params: dict[str, tuple[float, float]]):
    """(leaf paths, element indices, bounds, start values) of the named parameters; a start
    value is the parameter's (first) value in ``scene``, clipped to its range."""
    parsed = [_parse(n) for n in params]
    fp = free(scene, *dict.fromkeys(base for base, _ in parsed))
    by_name = {n: paths[0] for n, paths in zip(fp.names, fp.paths, strict=True)}
    paths = tuple(by_name[base] for base, _ in parsed)
    indices = tuple(idx for _, idx in parsed)
    bounds, values = {}, {}
    for name, path, idx in zip(params, paths, indices, strict=True):
        lo, hi = (float(b) for b in params[name])
        if not lo < hi:
            raise ValueError(f"Preview: {name}: the range must have lo < hi, "
                             f"got {params[name]}")
        current = np.asarray(value_at(scene, path))
        v0 = float(current[idx] if idx is not None else current.ravel()[0])
        bounds[name] = (lo, hi)
        values[name] = float(np.clip(v0, lo, hi))
    return paths, indices, bounds, values


@eqx.filter_jit
def _flow_lines(scene: Scene, paths, indices, values, base, e1, e2, seeds, extent, ds,
                steps: int):
    """Streaks of the flow at t = 0 with the slider values set, from ``seeds`` (S, 2) both
    ways (:func:`~aerodiff.flow.analysis.trace_streaks`: fixed shapes, so that a new value
    never recompiles). Returns (points (S, 2 steps + 1, 2), NaN outside ``extent``, and the
    speed |v| (m/s) at each point)."""
    traced("preview.streamlines")
    # the wind the bodies feel: deflected by the obstacles, carried groups where rigs are
    wind = _set(scene, paths, indices, values).wind
    return trace_streaks(wind, base, e1, e2, seeds, extent, ds, steps)


@eqx.filter_jit
def _simulate_paths(scene: Scene, paths, indices, values, group: str, t1: float, dt: float,
                    save_every: int, substeps: int):
    traced("preview.simulate")
    traj = simulate(_set(scene, paths, indices, values), t1, dt, save_every=save_every,
                    substeps=substeps, checkpoint="none", check_stability=False, throw=False)
    return traj[group].centroids, jnp.all(traj.finite)


class Preview:
    """Sliders for chosen parameters of a scene; each change re-simulates and redraws.

    Arguments:
        scene: the :class:`~aerodiff.Scene` (its values are the sliders' start).
        params: ``{name: (lo, hi)}``: the parameters (see the module docstring) and their
            slider ranges, in the parameter's units.
        t1, dt: simulated time and frame step, s.
        group: the body group whose paths are drawn.
        save_every: frames kept for the paths.
        substeps: integration steps per ``dt``; default the fewest that are stable for the
            scene with every parameter at its initial value, all at ``lo`` and all at ``hi``.
        plane, extent: the streamlines' plane and extent (see :func:`aerodiff.plot.streamlines`);
            ``streamlines=False`` draws the paths only.
        projection: the paths' view, ``"xz"``, ``"xy"`` or ``"yz"``.
        density: streamlines per unit of the extent's longer side, over 16. The preview traces
            them in JAX (compiled once, like the simulation) from a grid of seeds, each a
            streak 2.5 seed spacings long with an arrow head at its seed, instead of
            matplotlib's ``streamplot``, which alone takes longer than a redraw may.
        figsize: the figure's size in inches.

    Attributes:
        figure: the matplotlib Figure; ``ax_flow`` (None without streamlines) and
            ``ax_paths`` its Axes; ``lines`` the path of each body (Line2D, gid
            ``"preview:<group>:<b>"``); ``obstacle_artists`` the scene's obstacles under the
            paths (as :func:`aerodiff.plot.regions` draws them, gids
            ``"region:<i>:obstacle"``), redrawn when a slider moves one.
        values: the current parameter values; ``last_update_s``: the last update's wall time
            (simulation and redraw, not the canvas's rendering), ``last_simulate_s`` the
            simulation's part.
    """

    def __init__(self, scene: Scene, params: dict[str, tuple[float, float]], t1: float,
                 dt: float, *, group: str = "leaves", save_every: int = 4,
                 substeps: int | None = None, plane="xy", extent=None, streamlines: bool = True,
                 projection: str = "xz", density: float = 0.7,
                 figsize=(11, 4.5)):
        if not params:
            raise ValueError("Preview: give at least one parameter, e.g. "
                             "{'flow.cyclone.strength': (-10.0, 10.0)}")
        if group not in scene.bodies:
            raise ValueError(f"Preview: no body group {group!r}; the scene has "
                             f"{sorted(scene.bodies)}")
        if projection not in _VIEWS:
            raise ValueError(f"Preview: projection must be 'xz', 'xy' or 'yz', got {projection!r}")
        self.scene = scene
        self.names = tuple(params)
        self._paths, self._indices, self.bounds, self.values = _sliders(scene, params)
        self.group, self.t1, self.dt, self.save_every = group, t1, dt, save_every
        self.substeps = self._stable_substeps(dt) if substeps is None else substeps
        self.projection = projection
        self._axes_idx = _VIEWS[projection]
        import matplotlib.pyplot as plt

        if streamlines:
            self.figure, (ax_flow, self.ax_paths) = plt.subplots(1, 2, figsize=figsize)
        else:
            self.figure, self.ax_paths = plt.subplots(figsize=figsize)
            ax_flow = None
        self._centroids = self._simulate(self.values)
        self.lines = self._draw_paths()
        self._rescale()
        self.obstacle_artists: list = []
        self._draw_obstacles()
        self._flow = (None if ax_flow is None else
                      _FlowPanel(ax_flow, self._scene_at(self.values).flow, plane, extent,
                                 density))
        self._update_flow()
        self._title()

    def _stable_substeps(self, dt: float) -> int:
        """The fewest substeps stable with every parameter at its start, all at lo and all
        at hi."""
        corners = [self.values, {n: b[0] for n, b in self.bounds.items()},
                   {n: b[1] for n, b in self.bounds.items()}]
        return max(stable_substeps(self._scene_at(c), dt) for c in corners)

    def _draw_paths(self) -> list:
        """A line per body through its centroids, coloured as in
        :func:`aerodiff.plot.trajectories`."""
        from matplotlib import colormaps

        n = self._centroids.shape[1]
        colours = colormaps["viridis"](np.linspace(0.0, 0.9, max(n, 1)))
        i, j = self._axes_idx
        lines = [self.ax_paths.plot(self._centroids[:, b, i], self._centroids[:, b, j], lw=0.8,
                                    color=colours[b], gid=f"preview:{self.group}:{b}")[0]
                 for b in range(n)]
        self.ax_paths.set_xlabel(f"{self.projection[0]} (m)")
        self.ax_paths.set_ylabel(f"{self.projection[1]} (m)")
        return lines

    def _draw_obstacles(self):
        """The scene's obstacles under the paths, as :func:`aerodiff.plot.regions` draws
        them (their sections through the middle, at t = 0, where the rigs put them), and the
        rigs' paths, with the current values."""
        from .plot import regions
        from .plot.outlines import draw_rig_paths

        for artist in self.obstacle_artists:
            artist.remove()
        self.obstacle_artists = []
        scene = self._scene_at(self.values)
        obstacles = scene.placed_obstacles
        if not obstacles and not scene.rigs:
            return
        ax = self.ax_paths
        before = set(ax.get_children())
        limits = ax.get_xlim(), ax.get_ylim()
        if obstacles:
            regions(obstacles, ax, projection=self.projection)
        times = np.linspace(0.0, self.t1, 61)
        draw_rig_paths(ax, {name: rig.path(times) for name, rig in scene.rigs.items()},
                       self.projection)
        ax.set_xlim(*limits[0])  # the paths frame the view; a plane's section fills it
        ax.set_ylim(*limits[1])
        self.obstacle_artists = [a for a in ax.get_children() if a not in before]

    def _scene_at(self, values: dict[str, float]) -> Scene:
        return _set(self.scene, self._paths, self._indices,
                    tuple(values[n] for n in self.names))

    def _simulate(self, values: dict[str, float]) -> np.ndarray:
        dtype = jnp.result_type(float)
        vals = tuple(jnp.asarray(values[n], dtype) for n in self.names)
        start = time.perf_counter()
        centroids, finite = _simulate_paths(self.scene, self._paths, self._indices, vals,
                                            self.group, self.t1, self.dt, self.save_every,
                                            self.substeps)
        centroids = np.asarray(centroids)
        self.finite = bool(finite)
        self.last_simulate_s = time.perf_counter() - start
        return centroids

    def _rescale(self):
        i, j = self._axes_idx
        pts = self._centroids[..., [i, j]].reshape(-1, 2)
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        if pts.size:
            lo, hi = pts.min(0), pts.max(0)
            pad = 0.05 * np.maximum(hi - lo, 1e-3)
            self.ax_paths.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
            self.ax_paths.set_ylim(lo[1] - pad[1], hi[1] + pad[1])

    @property
    def ax_flow(self):
        """The streamlines' Axes (None without streamlines)."""
        return None if self._flow is None else self._flow.ax

    @property
    def extent(self):
        """The streamlines' extent (u_min, u_max, w_min, w_max) in m (None without them)."""
        return None if self._flow is None else self._flow.extent

    def _update_flow(self):
        if self._flow is None:
            return
        dtype = jnp.result_type(float)
        vals = tuple(jnp.asarray(self.values[n], dtype) for n in self.names)
        panel = self._flow
        pts, speed = _flow_lines(self.scene, self._paths, self._indices, vals,
                                 *panel.frame.arrays(dtype), jnp.asarray(panel.seeds, dtype),
                                 jnp.asarray(panel.extent, dtype), jnp.asarray(panel.ds, dtype),
                                 panel.steps)
        panel.draw_streaks(np.asarray(pts), np.asarray(speed))
        panel.draw_glyphs(self._scene_at(self.values).flow)

    def _title(self):
        text = ", ".join(f"{n} = {v:.3g}" for n, v in self.values.items())
        warn = "" if self.finite else "  (non-finite!)"
        self.ax_paths.set_title(f"{self.group}: {text}{warn}", fontsize="small")

    def update(self, **values: float) -> float:
        """Set parameters by name (keyword names with dots are passed as ``**{name: v}``),
        re-simulate and redraw in place. Values are clipped to the sliders' ranges.

        Returns:
            The wall time of the update in s: the simulation and the artists' update (and
            for an interactive canvas, e.g. ipympl, the request to redraw; an inline figure
            renders when it is shown).
        """
        start = time.perf_counter()
        for name, v in values.items():
            if name not in self.values:
                raise ValueError(f"Preview.update: unknown parameter {name!r}; the preview has "
                                 f"{list(self.names)}")
            lo, hi = self.bounds[name]
            self.values[name] = float(np.clip(float(v), lo, hi))
        self._centroids = self._simulate(self.values)
        i, j = self._axes_idx
        for b, line in enumerate(self.lines):
            line.set_data(self._centroids[:, b, i], self._centroids[:, b, j])
        self._rescale()
        if any(n.startswith("obstacles.") for n in values):  # a slider moved an obstacle
            self._draw_obstacles()
        self._update_flow()
        self._title()
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        # A plain Agg canvas (the inline backend) renders when the figure is shown; drawing
        # here too would render every change twice.
        if type(self.figure.canvas) is not FigureCanvasAgg:
            self.figure.canvas.draw_idle()
        self.last_update_s = time.perf_counter() - start
        return self.last_update_s

    @property
    def centroids(self) -> Float[np.ndarray, "F B 3"]:
        """The drawn paths' centroids (frames, bodies, xyz) in m."""
        return self._centroids

    def widget(self, steps: int = 100):
        """An ipywidgets VBox: one FloatSlider per parameter (``steps`` steps over its range),
        each calling :meth:`update`, above the figure (shown through an Output widget)."""
        try:
            import ipywidgets as widgets
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("Preview.widget needs ipywidgets: pip install ipywidgets") from e

        sliders = []
        for name in self.names:
            lo, hi = self.bounds[name]
            slider = widgets.FloatSlider(value=self.values[name], min=lo, max=hi,
                                         step=(hi - lo) / steps, description=name,
                                         continuous_update=False, readout_format=".3g",
                                         style={"description_width": "initial"},
                                         layout=widgets.Layout(width="95%"))
            slider.observe(lambda change, n=name: self._on_change(n, change["new"]),
                           names="value")
            sliders.append(slider)
        self._output = widgets.Output()
        self._show()
        return widgets.VBox([*sliders, self._output])

    def _on_change(self, name: str, value: float):
        self.update(**{name: value})
        self._show()

    def _show(self):
        from IPython.display import display

        with self._output:
            self._output.clear_output(wait=True)
            display(self.figure)


class _FlowPanel:
    """The streamlines' Axes of a preview: streaks from a grid of seeds (a LineCollection
    coloured by speed), an arrow head at each seed (a quiver) and a light marker per
    primitive, all updated in place."""

    def __init__(self, ax, flow: Flow, plane, extent, density: float):
        from matplotlib.collections import LineCollection

        self.ax = ax
        self.frame: PlaneFrame = plane_frame(plane, "Preview")
        self.extent = (default_extent(primitive_points(flow, self.frame, 0.0), self.frame)
                       if extent is None else check_extent(extent, "Preview"))
        u0, u1, w0, w1 = self.extent
        self.spacing = max(u1 - u0, w1 - w0) / max(4, round(16 * density))
        # in the tracer's dtype: the arrow heads sit where the streaks start
        self.seeds = np.asarray(jnp.asarray(seed_grid(self.extent, self.spacing),
                                            jnp.result_type(float)))
        # each streak runs 1.25 seed spacings either way: the field reads as evenly spaced
        self.steps, self.ds = 6, 1.25 * self.spacing / 6
        self.stream = LineCollection([], cmap="viridis", linewidths=1.0, gid="streamlines",
                                     zorder=2)
        ax.add_collection(self.stream)
        self.arrows = None
        self.glyphs: list = []
        ax.set_xlim(u0, u1)
        ax.set_ylim(w0, w1)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(self.frame.labels[0])
        ax.set_ylabel(self.frame.labels[1])
        ax.set_title("streamlines at t = 0 (colour: speed)", fontsize="small")

    def draw_streaks(self, pts: np.ndarray, speed: np.ndarray):
        """The streaks (S, N, 2) as segments coloured by their mean speed (S, N), and an
        arrow head at each seed in the direction of the flow."""
        seg = np.stack([pts[:, :-1], pts[:, 1:]], 2).reshape(-1, 2, 2)
        colour = 0.5 * (speed[:, :-1] + speed[:, 1:]).ravel()
        keep = np.all(np.isfinite(seg), axis=(1, 2))
        self.stream.set_segments(list(seg[keep]))
        self.stream.set_array(colour[keep])
        top = float(np.percentile(colour[keep], 98)) if keep.any() else 1.0
        self.stream.set_clim(0.0, top or 1.0)
        mid = self.steps
        direction = np.nan_to_num(pts[:, mid + 1] - pts[:, mid])
        norm = np.linalg.norm(direction, axis=-1, keepdims=True)
        direction = np.where(norm > 0, direction / np.where(norm > 0, norm, 1.0), 0.0)
        if self.arrows is None:
            self.arrows = self.ax.quiver(
                self.seeds[:, 0], self.seeds[:, 1], direction[:, 0], direction[:, 1],
                angles="xy", scale_units="xy", scale=1.0 / (0.3 * self.spacing), pivot="mid",
                width=0.004, headwidth=4, headlength=5, headaxislength=4.5, color="0.25",
                zorder=3, gid="streamline-arrows")
        else:
            self.arrows.set_UVC(direction[:, 0], direction[:, 1])

    def draw_glyphs(self, flow: Flow):
        """One marker per primitive where it meets the plane (sources, sinks, vortices and
        doublets as in :func:`aerodiff.plot.streamlines`, lighter to draw), and its name."""
        for artist in self.glyphs:
            artist.remove()
        self.glyphs = []
        for point in primitive_points(flow, self.frame, 0.0):
            uv = self.frame.coordinates(point.point)
            if not inside(uv, self.extent):
                continue
            kind = glyph_kind(point.group, point.k, 0.0)
            colour = GLYPH_COLOURS[kind.removeprefix("point-")]
            gid = f"glyph:{kind}:{point.name}:{point.k}"
            self.glyphs += self.ax.plot(*uv, marker=_marker(point, kind, self.frame.normal),
                                        ms=16, color=colour, gid=gid, zorder=6,
                                        linestyle="none")
            self.glyphs.append(self.ax.text(
                uv[0] + 0.4 * self.spacing, uv[1] + 0.4 * self.spacing, glyph_label(point),
                fontsize=7, color=colour, gid=gid, zorder=7, clip_on=True))


def _marker(point, kind: str, normal: np.ndarray) -> str:
    """A mathtext marker: a circular arrow in a vortex's sense, a circled sign for a source
    or a sink, a plus-minus for a doublet, a star otherwise."""
    g = point.group
    if isinstance(g, LineVortex | SpiralVortex):
        ccw = turns_counter_clockwise(g, point.k, 0.0, normal)
        return r"$\circlearrowleft$" if ccw else r"$\circlearrowright$"
    return {"source": r"$\oplus$", "sink": r"$\ominus$",
            "doublet": r"$\pm$"}.get(kind.removeprefix("point-"), "*")


__all__ = ["Preview"]
