"""Reading pictures back: artists by the gids the plot functions give them, and renders."""

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg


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
