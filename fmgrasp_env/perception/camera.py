"""The wrist depth camera as a sensor: pinhole intrinsics, back-projection, depth noise, a frame.

MuJoCo depth from :class:`mujoco.Renderer` with depth rendering is metric distance along the
optical axis (the camera looks along its −z, image y is down the rows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

__all__ = [
    "SENSORS",
    "DepthNoise",
    "DepthView",
    "backproject",
    "camera_points",
    "intrinsics",
    "noisy_depth",
    "pixel_rays",
    "sensor_model",
]


@dataclass(frozen=True)
class DepthNoise:
    """A depth sensor's errors (all off by default: the ideal sensor).

    Attributes:
        sigma_constant: axial standard deviation independent of distance, m.
        sigma_quadratic: additional axial standard deviation per m² of depth, 1/m: stereo and
            structured-light sensors measure disparity, so a fixed disparity error grows as z².
        quantum: depth quantisation step, m (0 = none).
        lateral_px: standard deviation of the lateral displacement of each depth sample in the
            image, px (the correlation window of stereo / speckle matching blurs edges
            sideways).
        grazing_deg: pixels whose surface is seen at a larger angle of incidence (between the
            viewing ray and the surface normal) return no depth (90 = off).
        edge_jump: a relative depth jump ``|Δz| / z`` to a neighbouring pixel above this marks a
            depth discontinuity (0 = off); its pixels return no depth, or are flying pixels.
        flying_fraction: the share of discontinuity pixels that return a depth between the two
            sides instead of none (flying pixels, m of air between object and background).
        dropout: share of the remaining pixels that return no depth at random.
    """

    sigma_constant: float = 0.0
    sigma_quadratic: float = 0.0
    quantum: float = 0.0
    lateral_px: float = 0.0
    grazing_deg: float = 90.0
    edge_jump: float = 0.0
    flying_fraction: float = 0.0
    dropout: float = 0.0

    @property
    def is_ideal(self) -> bool:
        """No error at all."""
        return self == DepthNoise()

    @property
    def axial_only(self) -> bool:
        """Only axial noise and quantisation (the model before the presets)."""
        return (self.lateral_px, self.grazing_deg, self.edge_jump, self.dropout) == (
            0.0, 90.0, 0.0, 0.0,
        )  # fmt: skip


#: Sensor presets by name (``sensor=``).
#:
#: - ``ideal``: exact depth.
#: - ``kinect``: a structured-light sensor of the Kinect v1 class at 0.3-0.6 m. Axial
#:   σ = 1 mm + 2.5 mm/m² · z² (1.4 mm at 0.4 m; Nguyen, Izadi and Lovell, "Modeling Kinect
#:   sensor noise for improved 3D reconstruction and tracking", 3DIMPVT 2012, fit
#:   σ_z = 1.2 mm + 1.9 mm/m² (z − 0.4 m)² below 60° incidence), 1 mm output quantisation,
#:   lateral σ 0.8 px (their lateral fit at low incidence), no depth beyond 75° incidence
#:   (their noise rises steeply past about 70°), and along depth edges (5 % jumps) a third of
#:   the pixels flying, the rest missing.
#: - ``d435``: an active-stereo sensor of the RealSense D4xx class at the same range. Intel's
#:   data sheet gives the RMS error as z² · subpixel / (focal px · baseline); with its 0.08
#:   subpixel, 50 mm baseline and 447 px focal length (848 px over 87°) that is 0.6 mm at
#:   0.4 m, and measured short-range errors are several times that, so σ = 1.5 mm +
#:   5 mm/m² · z² (2.3 mm at 0.4 m); lateral σ 1 px, no depth beyond 70° incidence, half the
#:   pixels along 3 % depth jumps flying, and 1 % random dropout.
SENSORS: dict[str, DepthNoise] = {
    "ideal": DepthNoise(),
    "kinect": DepthNoise(
        sigma_constant=0.001,
        sigma_quadratic=0.0025,
        quantum=0.001,
        lateral_px=0.8,
        grazing_deg=75.0,
        edge_jump=0.05,
        flying_fraction=1.0 / 3.0,
    ),
    "d435": DepthNoise(
        sigma_constant=0.0015,
        sigma_quadratic=0.005,
        lateral_px=1.0,
        grazing_deg=70.0,
        edge_jump=0.03,
        flying_fraction=0.5,
        dropout=0.01,
    ),
}


def sensor_model(name: str) -> DepthNoise:
    """The :data:`SENSORS` preset ``name``.

    Raises:
        UnknownObjectError: an unknown name (the message lists the presets).
    """
    from fmgrasp_env.errors import UnknownObjectError

    if name not in SENSORS:
        raise UnknownObjectError(f"unknown sensor {name!r}; valid: {', '.join(SENSORS)}")
    return SENSORS[name]


class DepthView(NamedTuple):
    """One wrist-camera frame."""

    depth: np.ndarray
    """(h, w) float32 distance along the optical axis, m."""
    rgb: np.ndarray | None
    """(h, w, 3) uint8 colour image, or None when colour was not rendered."""
    T_world_cam: np.ndarray
    """(4, 4) camera pose (MuJoCo camera frame: looks along −z, x right, y up)."""
    K: np.ndarray
    """(3, 3) pinhole matrix, px (OpenCV convention, rows downward)."""
    q: np.ndarray
    """(7,) arm joint angles of the IK solution used, rad."""


def intrinsics(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """Pinhole matrix of a MuJoCo camera (square pixels, centred principal point).

    Args:
        width: image width, px.
        height: image height, px.
        fovy_deg: vertical field of view, degrees.

    Returns:
        ``K (3, 3)``, px.
    """
    f = 0.5 * height / np.tan(0.5 * np.deg2rad(fovy_deg))
    return np.array([[f, 0.0, 0.5 * width], [0.0, f, 0.5 * height], [0.0, 0.0, 1.0]])


def backproject(
    depth: np.ndarray,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    min_depth: float = 0.0,
    max_depth: float = np.inf,
    stride: int = 1,
) -> np.ndarray:
    """World points of the valid pixels of a depth image.

    Args:
        depth: ``(h, w)`` distance along the optical axis, m.
        K: ``(3, 3)`` pinhole matrix, px.
        T_world_cam: ``(4, 4)`` MuJoCo camera pose (looks along −z, y up).
        min_depth: nearer pixels are dropped, m.
        max_depth: farther pixels (and the far-plane background) are dropped, m.
        stride: use every ``stride``-th pixel in both directions.

    Returns:
        ``(k, 3)`` world points, m, in row-major pixel order.
    """
    h, w = depth.shape
    v, u = np.mgrid[0:h:stride, 0:w:stride]
    z = depth[::stride, ::stride].astype(np.float64)
    ok = np.isfinite(z) & (z > min_depth) & (z < max_depth)
    z, u, v = z[ok], u[ok], v[ok]
    return camera_points(u, v, z, K) @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]


def pixel_rays(K: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """The rays through the pixel centres of an ``(h, w)`` image as slopes: ``x̂ (w,)`` per
    column and ``ŷ (h, 1)`` per row, so the pixel at depth ``z`` is ``(x̂ z, ŷ z, −z)`` in the
    camera frame (:func:`camera_points`, one coordinate plane at a time)."""
    xh = (np.arange(w) + 0.5 - K[0, 2]) / K[0, 0]
    yh = -(np.arange(h)[:, None] + 0.5 - K[1, 2]) / K[1, 1]
    return xh, yh


def camera_points(u: np.ndarray, v: np.ndarray, z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(..., 3)`` camera-frame points of pixels (column ``u``, row ``v``, depth ``z``, m):
    MuJoCo's camera frame (x right, y up, looking along −z); pixel centres at +0.5."""
    x = (u + 0.5 - K[0, 2]) / K[0, 0] * z
    y = -(v + 0.5 - K[1, 2]) / K[1, 1] * z  # rows go down, camera y goes up
    return np.stack([x, y, -z], axis=-1)


def noisy_depth(
    depth: np.ndarray,
    noise: DepthNoise,
    rng: np.random.Generator,
    K: np.ndarray | None = None,
    *,
    max_depth: float = np.inf,
) -> np.ndarray:
    """The depth image a sensor with errors ``noise`` returns for the exact ``depth``.

    In order: the pixels a sensor cannot measure are found on the exact image (incidence beyond
    ``grazing_deg``, needing ``K``; depth discontinuities and random dropout), each sample is
    displaced sideways (``lateral_px``), Gaussian axial noise of σ = a + b z² is added and
    quantised, and unmeasured pixels become NaN, except the flying share of the discontinuity
    pixels, which take a depth drawn between the two sides. With only axial noise and
    quantisation the draws are those of the plain axial model.

    Args:
        depth: ``(h, w)`` distance along the optical axis, m.
        noise: the sensor's errors.
        rng: draws the noise (one generator per capture: every view draws in turn).
        K: ``(3, 3)`` pinhole matrix, px (needed for the incidence test).
        max_depth: pixels at or beyond this are background (no surface), m.

    Returns:
        ``(h, w)`` float32 noisy depth, m (NaN: no depth).
    """
    z = depth.astype(np.float64)
    if noise.axial_only:
        sigma = noise.sigma_constant + noise.sigma_quadratic * z**2
        if np.any(sigma > 0):
            z = z + sigma * rng.standard_normal(z.shape)
        if noise.quantum > 0:
            z = np.round(z / noise.quantum) * noise.quantum
        return z.astype(np.float32)
    surface = np.isfinite(z) & (z < max_depth)
    missing = np.zeros(z.shape, dtype=bool)
    if noise.grazing_deg < 90.0 and K is not None:
        missing |= surface & (_incidence_cos(z, K) < np.cos(np.deg2rad(noise.grazing_deg)))
    # On the image as rendered (float32): the same edges as in float64, at half the time.
    edge, other = _discontinuities(np.asarray(depth), noise.edge_jump)
    # Draws only where they decide something (edge pixels for flying, flying pixels for their
    # mix), and the full-image ones in float32: a third of a view's noise time went to drawing.
    flying = np.zeros(z.shape, dtype=bool)
    at_edge = np.flatnonzero(edge)
    flying.flat[at_edge] = rng.random(len(at_edge)) < noise.flying_fraction
    missing |= edge & ~flying
    if noise.dropout > 0:
        missing |= surface & (rng.random(z.shape, dtype=np.float32) < noise.dropout)
    if noise.lateral_px > 0:
        h, w = z.shape
        v, u = np.arange(h)[:, None], np.arange(w)
        shift = noise.lateral_px * rng.standard_normal((2, h, w), dtype=np.float32)
        dv = np.clip(np.rint(v + shift[0]).astype(np.intp), 0, h - 1)
        du = np.clip(np.rint(u + shift[1]).astype(np.intp), 0, w - 1)
        src = (dv * w + du).ravel()
        z, missing, flying, other = (
            a.ravel()[src].reshape(h, w) for a in (z, missing, flying, other)
        )
    sigma = noise.sigma_constant + noise.sigma_quadratic * np.minimum(z, 10.0) ** 2
    z = z + sigma * rng.standard_normal(z.shape, dtype=np.float32)
    # A flying pixel mixes the two sides of its edge (background capped at max_depth).
    mixed = np.flatnonzero(flying)
    t = rng.random(len(mixed))
    far = other.flat[mixed]
    if np.isfinite(max_depth):
        far = np.minimum(far, max_depth)
    z.flat[mixed] = (1.0 - t) * z.flat[mixed] + t * far
    if noise.quantum > 0:
        z = np.round(z / noise.quantum) * noise.quantum
    z[missing] = np.nan
    return z.astype(np.float32)


def _incidence_cos(z: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``(h, w)`` |cos| of the angle between each pixel's viewing ray and the surface normal
    estimated from the depth image's neighbours (camera frame).

    With ``P = z r`` (``r = (x̂, ŷ, −1)`` the ray through the pixel, ``x̂ = (u + ½ − cx) / fx``,
    ``ŷ = −(v + ½ − cy) / fy``), ``∂P/∂u = z_u r + z r_u`` and ``∂P/∂v = z_v r + z r_v``, whose
    cross product divided by ``z`` is ``n = (−z_u / fy, z_v / fx, −x̂ z_u / fy + ŷ z_v / fx −
    z / (fx fy))`` and ``n · r = z / (fx fy)``. Only the depth's two gradients are taken
    (central differences inside, one-sided at the border), not those of three coordinate
    planes and their cross products: a third of the time.
    """
    fx, fy = K[0, 0], K[1, 1]
    xh, yh = pixel_rays(K, *z.shape)
    zu = np.gradient(z, axis=1) / fy
    zv = np.gradient(z, axis=0) / fx
    zf = z / (fx * fy)
    nz = yh * zv - xh * zu - zf
    with np.errstate(invalid="ignore"):
        cos = np.abs(zf) / np.maximum(
            np.sqrt((zu * zu + zv * zv + nz * nz) * (xh * xh + yh * yh + 1.0)), 1e-30
        )
    return np.where(np.isfinite(cos), cos, 0.0)


def _discontinuities(z: np.ndarray, jump: float) -> tuple[np.ndarray, np.ndarray]:
    """Pixels next to a relative depth jump above ``jump`` (all False when 0), and for each
    pixel the depth across its largest jump (its own depth where there is none).

    The neighbours are taken in the order up, down, left, right; a later one replaces an
    earlier only with a strictly larger jump. The jump between two pixels is symmetric, so it
    is computed once per pair of rows and once per pair of columns.
    """
    other = z.copy()
    if jump <= 0:
        return np.zeros(z.shape, dtype=bool), other
    best = np.zeros(z.shape, dtype=z.dtype)
    with np.errstate(invalid="ignore", divide="ignore"):
        for axis in (0, 1):
            a, b = (z[:-1], z[1:]) if axis == 0 else (z[:, :-1], z[:, 1:])
            rel = np.abs(b - a) / np.maximum(np.minimum(a, b), 1e-9)
            rel = np.where(np.isfinite(rel), rel, 0.0)
            lo = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
            hi = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
            # the neighbour before (its jump sits at ``hi``), then the one after (at ``lo``)
            for dst, nb in ((hi, a), (lo, b)):
                bigger = rel > best[dst]
                best[dst] = np.where(bigger, rel, best[dst])
                other[dst] = np.where(bigger, nb, other[dst])
    return best > jump, other
