"""Medical orientations (NRRD, NIfTI, DICOM) brought to glvol's axis-aligned,
centred box: :func:`orient`."""

from __future__ import annotations

import numpy as np

from ..errors import VolumeError

#
# World axes for medical formats are RAS+ (x to the patient's right... more
# precisely x increases towards Right, y towards Anterior, z towards
# Superior), the NIfTI convention; NRRD files in an LPS/LAS space and DICOM
# (always LPS) are converted.  The volume box is axis-aligned and centred
# (SPEC), so a file's orientation is applied by flipping and transposing
# the voxel array until index i runs along +x, j along +y and k along +z;
# the file's origin is dropped.  An *oblique* orientation (an index axis
# more than OBLIQUE_DEGREES from every world axis) cannot be represented
# that way: it is an error unless the scene says ``[volume] oblique =
# "nearest"``, which renders it in the nearest axis-aligned orientation
# (the rotation is dropped, the voxel sizes kept).

OBLIQUE_DEGREES = 0.01
OBLIQUE_POLICIES = ("error", "nearest")
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])
NRRD_SPACES = {  # NRRD space -> matrix taking its coordinates to RAS
    "right-anterior-superior": np.eye(3), "ras": np.eye(3),
    "left-anterior-superior": np.diag([-1.0, 1.0, 1.0]), "las": np.diag([-1.0, 1.0, 1.0]),
    "left-posterior-superior": LPS_TO_RAS, "lps": LPS_TO_RAS,
    "scanner-xyz": np.eye(3), "3d-right-handed": np.eye(3),
}


def orient(
    data_ijk: np.ndarray, axes: np.ndarray, where: str, oblique: str = "error"
) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Bring a volume indexed ``[i, j, k]`` to glvol's ``data[z, y, x]``.

    Parameters
    ----------
    data_ijk : (ni, nj, nk) array
        Voxels in the file's index order.
    axes : (3, 3) array
        Column ``n`` is the world (RAS) vector of one step along index ``n``
        (the affine's 3x3 part); its length is the voxel size.
    oblique : {"error", "nearest"}
        What to do when an axis is more than :data:`OBLIQUE_DEGREES` off
        the nearest world axis.

    Returns ``(data[z, y, x], (sx, sy, sz))``.
    """
    axes = np.asarray(axes, dtype=np.float64)
    if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
        raise VolumeError(f"{where}: orientation must be a finite 3x3 matrix, got {axes.tolist()}")
    sizes = np.linalg.norm(axes, axis=0)
    if not np.all(sizes > 0):
        raise VolumeError(f"{where}: voxel size 0 along index axis {int(np.argmin(sizes))} (axes {axes.tolist()})")
    unit = axes / sizes
    # Nearest world axis of each index axis: largest |component| first.
    world_of = [-1, -1, -1]
    free_w, free_n = [0, 1, 2], [0, 1, 2]
    for _ in range(3):
        w, n = max(((w, n) for w in free_w for n in free_n), key=lambda wn: abs(unit[wn[0], wn[1]]))
        world_of[n] = w
        free_w.remove(w)
        free_n.remove(n)
    cosines = np.array([abs(unit[world_of[n], n]) for n in range(3)])
    degrees = float(np.degrees(np.arccos(np.clip(cosines.min(), -1.0, 1.0))))
    if degrees > OBLIQUE_DEGREES and oblique != "nearest":
        n = int(np.argmin(cosines))
        raise VolumeError(
            f"{where}: oblique orientation: index axis {n} is {degrees:.3g} degrees from the nearest "
            "world axis; set [volume] oblique = \"nearest\" to render it axis-aligned (rotation dropped)"
        )
    data = data_ijk
    for n in range(3):
        if unit[world_of[n], n] < 0:
            data = np.flip(data, axis=n)
    index_of = [world_of.index(w) for w in range(3)]  # index axis along world x, y, z
    data = np.transpose(data, (index_of[2], index_of[1], index_of[0]))  # -> [z, y, x]
    spacing = tuple(float(sizes[index_of[w]]) for w in range(3))
    return np.ascontiguousarray(data), spacing  # type: ignore[return-value]
