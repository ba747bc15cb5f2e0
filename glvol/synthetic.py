"""Synthetic volumes with known analytic fields (for tests, demos, benchmarks).

All are sampled at the SPEC's cell centres of an ``n^3`` grid.
"""

from __future__ import annotations

import numpy as np

NAMES = ("sphere", "marschner_lobb", "blobs", "scattered", "ct_head")
DEFAULT_SIZE = {"sphere": 64, "marschner_lobb": 41, "blobs": 64, "scattered": 128, "ct_head": 96}

ML_FM = 6.0
ML_ALPHA = 0.25


def cell_centres(n: int) -> np.ndarray:
    """Voxel-centre coordinates ``-n/2 + i + 0.5`` (spacing 1) along one axis."""
    return np.arange(n, dtype=np.float64) - n / 2.0 + 0.5


def sphere_radius(n: int) -> float:
    """Radius, in voxels, of the ``sphere`` volume of size ``n``."""
    return 0.375 * n


def sphere(n: int = 64) -> np.ndarray:
    """Signed distance to a sphere of radius ``0.375 n`` voxels, positive inside (float32)."""
    c = cell_centres(n)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    return (sphere_radius(n) - np.sqrt(x * x + y * y + z * z)).astype(np.float32)


def marschner_lobb_function(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Marschner & Lobb (1994) test signal on [-1, 1]^3 (f_M = 6, alpha = 0.25); range [0, 1]."""
    rho = np.cos(2.0 * np.pi * ML_FM * np.cos(np.pi * np.sqrt(x * x + y * y) / 2.0))
    return (1.0 - np.sin(np.pi * z / 2.0) + ML_ALPHA * (1.0 + rho)) / (2.0 * (1.0 + ML_ALPHA))


def marschner_lobb_gradient(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Analytic gradient of :func:`marschner_lobb_function` w.r.t. (x, y, z), shape (..., 3)."""
    r = np.sqrt(x * x + y * y)
    inner = np.cos(np.pi * r / 2.0)
    # d rho/dr = -sin(2 pi fM cos(pi r/2)) * 2 pi fM * (-(pi/2) sin(pi r/2))
    drho_dr = np.sin(2 * np.pi * ML_FM * inner) * 2 * np.pi * ML_FM * (np.pi / 2) * np.sin(np.pi * r / 2)
    k = ML_ALPHA / (2.0 * (1.0 + ML_ALPHA))
    with np.errstate(invalid="ignore", divide="ignore"):
        gx = np.where(r > 0, k * drho_dr * x / r, 0.0)
        gy = np.where(r > 0, k * drho_dr * y / r, 0.0)
    gz = -np.cos(np.pi * z / 2.0) * (np.pi / 2.0) / (2.0 * (1.0 + ML_ALPHA))
    return np.stack([gx, gy, gz], axis=-1)


def marschner_lobb(n: int = 41) -> np.ndarray:
    """The ML signal at the cell centres of [-1, 1]^3 cut into ``n^3`` cells (float32).

    With spacing 1 the world point ``p`` corresponds to ``p / (n / 2)`` in
    the signal's [-1, 1]^3 domain.
    """
    c = cell_centres(n) / (n / 2.0)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    return marschner_lobb_function(x, y, z).astype(np.float32)


def blobs(n: int = 64, count: int = 12, seed: int = 7) -> np.ndarray:
    """A sum of ``count`` Gaussian blobs at fixed pseudo-random places, range about [0, 1]."""
    rng = np.random.default_rng(seed)
    c = cell_centres(n) / (n / 2.0)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    out = np.zeros_like(x)
    for _ in range(count):
        centre = rng.uniform(-0.6, 0.6, size=3)
        width = rng.uniform(0.08, 0.25)
        weight = rng.uniform(0.4, 1.0)
        d2 = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2
        out += weight * np.exp(-d2 / (2 * width * width))
    return (out / out.max()).astype(np.float32)


def scattered(n: int = 64, count: int | None = None, radius: float = 1.0, seed: int = 11) -> np.ndarray:
    """Many small Gaussian blobs scattered through the box, ~0 elsewhere (float32, range [0, 1]).

    The fragmented sparse case of empty-space skipping: ``count`` (default
    ``n^3 / 40000``, at least 8) blobs of standard deviation ``radius``
    voxels, each written only in a window of +-4 sigma (the field is the max
    of the blobs), so a 256^3 volume builds in well under a second.
    """
    rng = np.random.default_rng(seed)
    count = max(8, n**3 // 40000) if count is None else count
    out = np.zeros((n, n, n), dtype=np.float32)
    reach = int(np.ceil(4 * radius))
    offsets = np.arange(-reach, reach + 1)
    for _ in range(count):
        centre = rng.uniform(reach, n - 1 - reach, size=3)
        base = np.floor(centre).astype(int)
        k, j, i = (base[2] + offsets, base[1] + offsets, base[0] + offsets)
        dz, dy, dx = (k - centre[2], j - centre[1], i - centre[0])
        d2 = dz[:, None, None] ** 2 + dy[None, :, None] ** 2 + dx[None, None, :] ** 2
        blob = (rng.uniform(0.6, 1.0) * np.exp(-d2 / (2 * radius * radius))).astype(np.float32)
        window = out[k[0] : k[-1] + 1, j[0] : j[-1] + 1, i[0] : i[-1] + 1]
        np.maximum(window, blob, out=window)
    return out


def _ellipsoid_depth(x: np.ndarray, y: np.ndarray, z: np.ndarray, radii: tuple[float, float, float]) -> np.ndarray:
    """Approximate signed distance (voxels, positive inside) to an axis-aligned ellipsoid."""
    rx, ry, rz = radii
    q = np.sqrt((x / rx) ** 2 + (y / ry) ** 2 + (z / rz) ** 2)
    return (1.0 - q) * min(radii)


def ct_head(n: int = 96) -> np.ndarray:
    """A CT-like head in Hounsfield units (int16): air, scalp, skull shell, brain, ventricles.

    Air -1000 around an ellipsoidal head (radii 0.42 n, 0.46 n, 0.40 n along
    x, y, z); 4 % of the radius of soft tissue (+40 HU) over a skull shell
    (+1000 HU, 10 % of the radius thick), brain (+30 HU) inside it and two fluid-filled
    ventricles (+5 HU).  Boundaries are blended over one voxel (a partial-volume
    edge, as a scanner's point spread gives), so the field is band-limited
    enough that trilinear sampling converges.
    """
    c = cell_centres(n)
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    outer = (0.42 * n, 0.46 * n, 0.40 * n)
    r = min(outer)

    def inside(depth: np.ndarray) -> np.ndarray:
        return np.clip(depth + 0.5, 0.0, 1.0)

    head = inside(_ellipsoid_depth(x, y, z, outer))
    skull_out = inside(_ellipsoid_depth(x, y, z, outer) - 0.04 * r)
    skull_in = inside(_ellipsoid_depth(x, y, z, outer) - 0.14 * r)
    ventricles = np.zeros_like(x)
    for side in (-1.0, 1.0):
        centre = (side * 0.09 * n, 0.02 * n, 0.05 * n)
        ventricles = np.maximum(ventricles, inside(_ellipsoid_depth(
            x - centre[0], y - centre[1], z - centre[2], (0.05 * n, 0.14 * n, 0.06 * n))))
    hu = -1000.0 + head * 1040.0                 # air -> soft tissue (+40)
    hu += skull_out * (1000.0 - 40.0)            # soft tissue -> bone (+1000)
    hu += skull_in * (30.0 - 1000.0)             # bone -> brain (+30)
    hu += ventricles * skull_in * (5.0 - 30.0)   # brain -> fluid (+5)
    return np.round(hu).astype(np.int16)


def write_sparse_blobs(array, chunk: int, count: int = 6, seed: int = 11, sigma: float = 40.0,
                       reach: int = 160, margin: int = 200) -> int:
    """Write ``count`` uint16 Gaussian blobs (peak 60000, ``sigma`` voxels, centres at least
    ``margin`` voxels inside) into a chunked ``array`` (a zarr array of zeros with cubic chunks
    of ``chunk``), chunk by chunk: only the chunks within ``reach`` voxels of a centre where a
    blob is at least one level are written, so the rest stay absent.  For stores too large to
    hold in memory (``glvol bench bricks``); returns the number of chunk writes."""
    shape = array.shape
    rng = np.random.default_rng(seed)
    written = 0
    for _ in range(count):
        c = np.array([rng.integers(margin, n - margin) for n in shape], dtype=np.float64)
        lo = np.maximum(((c - reach) // chunk).astype(int), 0)
        hi = np.minimum(((c + reach) // chunk).astype(int) + 1, np.array(shape) // chunk)
        for k, j, i in np.ndindex(*(hi - lo)):
            o = (np.array([k, j, i]) + lo) * chunk
            kk, jj, ii = np.ogrid[o[0]:o[0] + chunk, o[1]:o[1] + chunk, o[2]:o[2] + chunk]
            r2 = ((kk - c[0]) ** 2 + (jj - c[1]) ** 2 + (ii - c[2]) ** 2).astype(np.float32)
            block = (60000.0 * np.exp(-r2 / np.float32(2 * sigma * sigma))).astype(np.uint16)
            if block.any():
                region = (slice(o[0], o[0] + chunk), slice(o[1], o[1] + chunk), slice(o[2], o[2] + chunk))
                array[region] = np.maximum(array[region], block)
                written += 1
    return written


def make(name: str, size: int | None = None) -> np.ndarray:
    """Build the synthetic volume ``name`` at ``size^3`` (default per volume)."""
    n = DEFAULT_SIZE[name] if size is None else size
    makers = {"sphere": sphere, "marschner_lobb": marschner_lobb, "blobs": blobs, "scattered": scattered,
              "ct_head": ct_head}
    return makers[name](n)
