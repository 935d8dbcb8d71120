"""``coverage.png``: the target region seen along its mean normal, coloured by coverage, with the
holes marked (matplotlib, Agg backend, imported on first use; no display needed).

The picture is an orthographic view along the target's area-weighted mean normal (straight down
on a polar cap or on faces that look up). Each pixel shows the coverage sample nearest to it
(within 1.5 sample spacings; farther: background; ``_splat``): sampled area in greens by the density of
qualified points of its cell (pale to dark, the 5th to the 95th percentile), unsampled area in
``HOLE``. Over it: the path's passes, a circle (the hole's width) and a number at each listed
hole, the waypoints nearest to the largest hole and the unreachable ones.

The raster is drawn one image pixel to one PNG pixel; where it lies in the PNG and how world
points map onto it is written into the PNG's text chunk ``allscan:raster`` (JSON), so that tests
and other tools can find a point of the part in the picture (:class:`Raster`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .pipeline import Run
from .planning import WaypointStatus
from .report import share

HOLE = (214, 39, 40)  # unsampled area
BACKGROUND = (255, 255, 255)
GREENS = np.array([[199, 233, 192], [116, 196, 118], [35, 139, 69], [0, 68, 27]], dtype=float)
PATH = "#1f4e9c"
PIXELS = 900  # raster size along its longer side
MARGIN = (70, 200, 70, 60)  # left, right, top, bottom (PNG pixels): title, colour bar, legend
FILL = 1.5  # a pixel shows the nearest sample within 1.5 sample spacings
METADATA_KEY = "allscan:raster"


@dataclass(frozen=True)
class Raster:
    """The view: world points p map to picture coordinates (u, v) = ((p - origin) . e1,
    (p - origin) . e2); raster pixel (row, col) (row 0 at the top) covers u in
    [u0 + col px, u0 + (col + 1) px) and v downwards from v1; in the PNG it is pixel
    (left + col, top + row)."""

    origin: np.ndarray  # (3,)
    e1: np.ndarray  # (3,) picture right
    e2: np.ndarray  # (3,) picture up
    u0: float
    v1: float
    pixel: float  # m per pixel
    width: int
    height: int
    left: int
    top: int

    def uv(self, points: np.ndarray) -> np.ndarray:
        d = np.asarray(points, dtype=float) - self.origin
        return np.stack([d @ self.e1, d @ self.e2], axis=-1)

    def png_pixels(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) integer (x, y) PNG pixel of world points (N, 3), y from the top."""
        uv = self.uv(points)
        col = np.floor((uv[:, 0] - self.u0) / self.pixel).astype(int)
        row = np.floor((self.v1 - uv[:, 1]) / self.pixel).astype(int)
        return np.stack([self.left + col, self.top + row], axis=1)

    def to_json(self) -> str:
        return json.dumps(
            {
                "origin": self.origin.tolist(),
                "e1": self.e1.tolist(),
                "e2": self.e2.tolist(),
                **{k: getattr(self, k) for k in ("u0", "v1", "pixel", "width", "height", "left", "top")},
            }
        )

    @classmethod
    def from_json(cls, text: str) -> Raster:
        d = json.loads(text)
        return cls(**{**d, **{k: np.array(d[k]) for k in ("origin", "e1", "e2")}})


def view_axes(normals: np.ndarray, areas: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(view normal, right, up) unit vectors: the area-weighted mean of ``normals`` (N, 3) and
    the world x (or y, where x is too close to the normal) projected across it."""
    n = (normals * areas[:, None]).sum(axis=0)
    n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-12 else np.array([0.0, 0.0, 1.0])
    seed = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = seed - (seed @ n) * n
    e1 /= np.linalg.norm(e1)
    return n, e1, np.cross(n, e1)


def colormap(values: np.ndarray, low: float, high: float, anchors: np.ndarray) -> np.ndarray:
    """uint8 RGB (N, 3) of ``values`` mapped linearly from [low, high] onto ``anchors``."""
    span = max(high - low, 1e-12)
    t = np.clip((np.asarray(values, dtype=float) - low) / span, 0.0, 1.0) * (len(anchors) - 1)
    i = np.minimum(t.astype(int), len(anchors) - 2)
    f = (t - i)[..., None]
    return ((1 - f) * anchors[i] + f * anchors[i + 1]).astype(np.uint8)


def cell_density(run: Run) -> np.ndarray:
    """Qualified points per mm² of each target cell (M,)."""
    return run.qualified_per_cell / (run.job.target.areas * 1e6)


def raster(run: Run) -> tuple[np.ndarray, Raster, tuple[float, float]]:
    """The coverage image (H, W, 3) uint8, its :class:`Raster` and the density range (low,
    high) per mm² of its greens."""
    samples, target = run.job.samples, run.job.target
    _, e1, e2 = view_axes(target.normals, target.areas)
    origin = (
        (target.centers * target.areas[:, None]).sum(axis=0) / target.area if len(target) else np.zeros(3)
    )
    spacing = samples.spacing
    if len(samples):
        d = samples.points - origin
        uv = np.stack([d @ e1, d @ e2], axis=1)
        low_uv, high_uv = uv.min(axis=0) - 4 * spacing, uv.max(axis=0) + 4 * spacing
    else:
        uv, low_uv, high_uv = np.zeros((0, 2)), np.full(2, -0.05), np.full(2, 0.05)
    extent = high_uv - low_uv
    pixel = float(extent.max()) / PIXELS
    width, height = (np.ceil(extent / pixel).astype(int)).tolist()
    left, _, top, _ = MARGIN
    view = Raster(origin, e1, e2, float(low_uv[0]), float(high_uv[1]), pixel, width, height, left, top)
    image = np.empty((height, width, 3), dtype=np.uint8)
    image[:] = BACKGROUND
    density = cell_density(run)
    covered = run.cell_fraction > 0
    low, high = np.percentile(density[covered], [5, 95]) if covered.any() else (0.0, 1.0)
    if len(samples):
        which = _splat(uv, view, FILL * spacing)
        shown = which >= 0
        which = which[shown]
        colours = np.where(
            run.sampled[which][:, None],
            colormap(density[samples.cells[which]], float(low), float(high), GREENS),
            np.array(HOLE, dtype=np.uint8),
        )
        image[shown] = colours
    return image, view, (float(low), float(high))


def _splat(uv: np.ndarray, view: Raster, reach: float) -> np.ndarray:
    """(H, W) the sample shown by each pixel (-1: none): each sample marks the pixel it falls in
    (the one nearest the pixel's centre wins), then empty pixels take a marked neighbour's, one
    ring of pixels at a time, out to ``reach`` (m) from the samples."""
    col = np.floor((uv[:, 0] - view.u0) / view.pixel).astype(int)
    row = np.floor((view.v1 - uv[:, 1]) / view.pixel).astype(int)
    off = np.hypot(
        uv[:, 0] - (view.u0 + (col + 0.5) * view.pixel), view.v1 - (row + 0.5) * view.pixel - uv[:, 1]
    )
    order = np.argsort(-off, kind="stable")  # nearest last: it is the one that stays
    shown = np.full((view.height, view.width), -1, dtype=np.int64)
    shown[row[order], col[order]] = order
    for _ in range(int(np.ceil(reach / view.pixel))):
        empty = shown < 0
        if not empty.any():
            break
        grown = shown.copy()
        for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            source = shown[max(dr, 0) : view.height + min(dr, 0), max(dc, 0) : view.width + min(dc, 0)]
            target = grown[max(-dr, 0) : view.height + min(-dr, 0), max(-dc, 0) : view.width + min(-dc, 0)]
            fill = (target < 0) & (source >= 0)
            target[fill] = source[fill]
        shown = grown
    return shown


def _axis_name(axis: np.ndarray) -> str:
    """'world x' (or -x, y, ...) where ``axis`` is within 1° of a world axis, else its components."""
    k = int(np.argmax(np.abs(axis)))
    if abs(axis[k]) > np.cos(np.radians(1.0)):
        return f"world {'-' if axis[k] < 0 else ''}{'xyz'[k]}"
    return "along (" + ", ".join(f"{c:.2f}" for c in axis) + ")"


def write_png(path: Path, run: Run) -> None:
    """Write ``coverage.png`` of ``run`` to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LinearSegmentedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch

    image, view, (low, high) = raster(run)
    left, right, top, bottom = MARGIN
    fig_w, fig_h = view.width + left + right, view.height + top + bottom
    dpi = 100
    fig = plt.figure(figsize=(fig_w / dpi, fig_h / dpi), dpi=dpi)
    ax = fig.add_axes((left / fig_w, bottom / fig_h, view.width / fig_w, view.height / fig_h))
    u1 = view.u0 + view.width * view.pixel
    v0 = view.v1 - view.height * view.pixel
    mm = 1e3  # axes in mm
    ax.imshow(
        image,
        extent=(view.u0 * mm, u1 * mm, v0 * mm, view.v1 * mm),
        origin="upper",
        interpolation="nearest",
        resample=False,
    )
    ax.set_xlim(view.u0 * mm, u1 * mm)
    ax.set_ylim(v0 * mm, view.v1 * mm)
    ax.set_xlabel(f"{_axis_name(view.e1)} (mm, from the target's centre)", fontsize=8)
    ax.set_ylabel(f"{_axis_name(view.e2)} (mm)", fontsize=8)
    ax.tick_params(labelsize=7)

    # The path's passes (the side facing the viewer).
    wp = run.waypoints
    normal = np.cross(view.e1, view.e2)
    if len(wp):
        uv = view.uv(wp.points) * mm
        front = wp.normals @ normal > 0
        breaks = np.flatnonzero(np.diff(wp.pass_index) != 0) + 1
        for part, seen in zip(np.split(uv, breaks), np.split(front, breaks), strict=True):
            ax.plot(*np.where(seen[:, None], part, np.nan).T, color=PATH, lw=0.6, alpha=0.55)

    # The holes: the largest and the listed ones, numbered; the largest's nearest waypoints.
    holes = run.metrics.holes
    named = ([holes.largest] if holes.largest is not None else []) + list(holes.listed[1:])
    for i, hole in enumerate(named):
        centre = view.uv(np.array(hole.center["position_mm"]) * 1e-3)[None][0] * mm
        radius = max(0.5 * hole.width_mm, 3 * view.pixel * mm)
        ax.add_patch(Circle(tuple(centre), radius, fill=False, ec="black", lw=1.0))
        ax.annotate(
            str(i + 1),
            tuple(centre + radius * np.array([0.72, 0.72])),
            fontsize=8,
            fontweight="bold",
            ha="left",
            va="bottom",
        )
    unreachable = np.flatnonzero(run.outcome.status == WaypointStatus.UNREACHABLE)
    if len(unreachable):
        points = view.uv(wp.points[unreachable]) * mm
        ax.plot(*points.T, "o", color="#c51b8a", ms=3, label="unreachable waypoint")
    if holes.largest is not None and holes.largest.nearest_waypoints:
        near = np.array([w.waypoint for w in holes.largest.nearest_waypoints])
        points = view.uv(wp.points[near]) * mm
        ax.plot(*points.T, "kx", ms=5, mew=1.2)

    m = run.metrics
    title = f"{run.job.name}: coverage {share(m.coverage, 2)} of {m.target_area_mm2 / 1e6:.3f} m²"
    if holes.count:
        title += f", {holes.count} hole{'s' if holes.count > 1 else ''}, largest {holes.largest_mm2:,.0f} mm²"
    fig.text(left / fig_w, 1 - 22 / fig_h, title, fontsize=11, fontweight="bold", va="top")
    fig.text(
        left / fig_w,
        1 - 44 / fig_h,
        f"covered: within {m.coverage_samples.max_gap_mm:g} mm of a qualified point "
        f"({m.qualified.points:,} of {m.points:,} points qualified); seen from outside along the "
        f"target's mean normal ({', '.join(f'{c + 0.0:.2f}' for c in np.cross(view.e1, view.e2).round(2))})",
        fontsize=8,
        va="top",
    )
    greens = LinearSegmentedColormap.from_list("greens", GREENS / 255.0)
    bar = fig.add_axes(((left + view.width + 30) / fig_w, (bottom + 0.45 * view.height) / fig_h,
                        14 / fig_w, 0.5 * view.height / fig_h))  # fmt: skip
    bar.imshow(np.linspace(1, 0, 256)[:, None], aspect="auto", cmap=greens, extent=(0, 1, low, high))
    bar.set_xticks([])
    bar.yaxis.tick_right()
    bar.tick_params(labelsize=7)
    bar.set_title("qualified\npoints/mm²", fontsize=7, loc="left")
    legend = [
        Patch(
            color="#{:02x}{:02x}{:02x}".format(*HOLE),
            label=f"hole (nothing within {m.coverage_samples.max_gap_mm:g} mm)",
        ),
        Line2D([], [], color=PATH, lw=0.8, label="path"),
        Line2D([], [], color="black", marker="o", mfc="none", ls="", label="hole: width, number"),
        Line2D([], [], color="black", marker="x", ls="", label="nearest waypoints"),
        Line2D([], [], color="#c51b8a", marker="o", ms=3, ls="", label="unreachable waypoint"),
    ]
    fig.legend(
        handles=legend,
        loc="lower left",
        bbox_to_anchor=((left + view.width + 12) / fig_w, bottom / fig_h),
        fontsize=7,
        frameon=False,
    )
    fig.savefig(
        path, dpi=dpi, metadata={METADATA_KEY: view.to_json()}, format="png", pil_kwargs={"compress_level": 3}
    )
    plt.close(fig)
