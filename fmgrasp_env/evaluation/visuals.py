"""Pictures of meshes: shaded, part-coloured renders and the dataset contact sheet (matplotlib)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = [
    "PART_COLOURS",
    "draw_mesh",
    "position_colours",
    "render_contact_sheet",
    "render_correspondence",
    "video_strip",
]

#: Categorical colours for part labels (tab10 without grey).
PART_COLOURS = np.array(
    [
        [0.12, 0.47, 0.71],
        [1.00, 0.50, 0.05],
        [0.17, 0.63, 0.17],
        [0.84, 0.15, 0.16],
        [0.58, 0.40, 0.74],
        [0.55, 0.34, 0.29],
        [0.89, 0.47, 0.76],
        [0.74, 0.74, 0.13],
        [0.09, 0.75, 0.81],
    ]
)


#: Camera (elevation, azimuth) in degrees per family for the contact sheet.
_VIEWS = {
    "cable": (70.0, -90.0),
    "teddy": (20.0, -20.0),
    "pipe": (50.0, -60.0),
    "pliers": (70.0, -90.0),
}


def draw_mesh(
    ax,
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_colours: np.ndarray,
    *,
    elev: float = 35.0,
    azim: float = -60.0,
) -> None:
    """Draw a Lambert-shaded mesh on a 3-D matplotlib axis with equal aspect.

    Args:
        ax: a ``projection="3d"`` axis.
        vertices: ``(n, 3)`` m.
        faces: ``(m, 3)``.
        vertex_colours: ``(n, 3)`` RGB in [0, 1]; faces take their vertices' mean.
    """
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tri = vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-15)
    e, a = np.deg2rad(elev), np.deg2rad(azim)
    view = np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    light = view + np.array([0.0, 0.0, 0.6])
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(normal @ light, 0.0, 1.0)
    colour = vertex_colours[faces].mean(axis=1) * shade[:, None]
    # Painter's order: far faces first.
    depth = tri.mean(axis=1) @ view
    order = np.argsort(depth)
    coll = Poly3DCollection(tri[order], facecolors=np.clip(colour[order], 0, 1), linewidths=0)
    ax.add_collection3d(coll)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()


def render_contact_sheet(
    objects: Sequence[Sequence], out_png: str | os.PathLike[str], *, dpi: int = 110
) -> None:
    """Families as rows, configurations as columns, parts coloured; a legend per row.

    Args:
        objects: rows of :class:`~fmgrasp_env.assets.dataset.ObjectConfig` (or objects with
            ``family``, ``mesh``, ``labels``, ``part_names`` and a ``title``).
        out_png: destination PNG.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    n_rows, n_cols = len(objects), max(len(r) for r in objects)
    fig = plt.figure(figsize=(3.0 * n_cols + 1.6, 3.0 * n_rows))
    for i, row in enumerate(objects):
        for j, obj in enumerate(row):
            ax = fig.add_subplot(n_rows, n_cols, i * n_cols + j + 1, projection="3d")
            colours = PART_COLOURS[obj.labels % len(PART_COLOURS)]
            elev, azim = _VIEWS.get(obj.family, (35.0, -60.0))
            draw_mesh(ax, obj.mesh.vertices, obj.mesh.faces, colours, elev=elev, azim=azim)
            title = getattr(obj, "title", None)
            if title is None:
                dist = obj.distortion.get("mean", 0.0)
                title = f"{obj.family} C{obj.config}  m={obj.magnitude:.2f}\nedge distortion {100 * dist:.1f}%"
            ax.set_title(title, fontsize=9)
        handles = [
            Patch(color=PART_COLOURS[k % len(PART_COLOURS)], label=name)
            for k, name in enumerate(row[0].part_names)
        ]
        fig.legend(
            handles=handles,
            loc="center left",
            bbox_to_anchor=(n_cols / (n_cols + 0.55), 1 - (i + 0.5) / n_rows),
            fontsize=8,
            frameon=False,
        )
    fig.subplots_adjust(left=0.0, right=n_cols / (n_cols + 0.55), top=0.95, bottom=0.02, wspace=0.0)
    fig.savefig(out_png, dpi=dpi)
    plt.close(fig)


def position_colours(vertices: np.ndarray) -> np.ndarray:
    """``(n, 3)`` RGB from each vertex's position normalised to the bounding box."""
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return 0.15 + 0.85 * (vertices - lo) / np.maximum(hi - lo, 1e-12)


def render_correspondence(
    source: tuple[np.ndarray, np.ndarray],
    target: tuple[np.ndarray, np.ndarray],
    target_to_source: np.ndarray,
    out_png: str | os.PathLike[str],
    *,
    ground_truth: np.ndarray | None = None,
    title: str = "",
) -> None:
    """Colour transfer: the source coloured by position, the target by its matched source colour.

    Args:
        source: source ``(vertices, faces)``.
        target: target ``(vertices, faces)``.
        target_to_source: ``(n_target,)`` matched source vertex of each target vertex.
        out_png: destination.
        ground_truth: optional ``(n_target,)`` true map, drawn as a third panel.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = position_colours(source[0])
    panels = [
        ("source X", source, colours),
        ("target Y, matched colours", target, colours[target_to_source]),
    ]
    if ground_truth is not None:
        panels.append(("target Y, true colours", target, colours[ground_truth]))
    fig = plt.figure(figsize=(4.2 * len(panels), 4.2))
    for i, (name, (v, f), c) in enumerate(panels):
        ax = fig.add_subplot(1, len(panels), i + 1, projection="3d")
        draw_mesh(ax, v, f, c, elev=25.0, azim=-60.0)
        ax.set_title(name, fontsize=10)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)


def video_strip(video: str | os.PathLike[str], out_png: str | os.PathLike[str], n: int = 6) -> int:
    """``n`` evenly spaced frames of an MP4 side by side in one PNG; returns the frame count."""
    import imageio.v2 as imageio

    reader: Any = imageio.get_reader(str(video))
    frames = [np.asarray(f) for f in reader]
    reader.close()
    if not frames:
        return 0
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    strip = np.concatenate([frames[i][::2, ::2] for i in idx], axis=1)
    imageio.imwrite(str(out_png), strip)
    return len(frames)
