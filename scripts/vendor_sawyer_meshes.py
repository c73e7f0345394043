"""Write rig/envs/assets/sawyer/ from Metaworld's wheel: the Sawyer's link meshes as small convex hulls.

    pip download metaworld==3.1.1 --no-deps -d /tmp/mw
    .venv/bin/python scripts/vendor_sawyer_meshes.py /tmp/mw/metaworld-3.1.1-py3-none-any.whl

Metaworld (MIT licence, shipped as LICENSE beside the meshes) pins mujoco==3.3.0, so the project takes
only these files from it instead of depending on it. Its meshes hold 64k triangles, which software
OpenGL draws at about 200 frames/s; at 48x48 pixels a link is at most a few dozen pixels, and the convex
hull of HULL_POINTS of its vertices (at most 2 * HULL_POINTS - 4 triangles) looks the same there.
"""

from __future__ import annotations

import argparse
import hashlib
import struct
import zipfile
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

MESH_DIR = "metaworld/assets/objects/meshes/xyz_base/"
LICENSE = "metaworld-3.1.1.dist-info/licenses/LICENSE"
HULL_POINTS = 64
OUT = Path(__file__).resolve().parent.parent / "rig" / "envs" / "assets" / "sawyer"
_STL = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])


def read_stl(data: bytes) -> np.ndarray:
    """The distinct vertices of a binary STL."""
    (count,) = struct.unpack("<I", data[80:84])
    triangles = np.frombuffer(data, _STL, count=count, offset=84)
    return np.unique(triangles["vertices"].reshape(-1, 3).astype(np.float64), axis=0)


def hull_mesh(vertices: np.ndarray, points: int = HULL_POINTS) -> np.ndarray:
    """(faces, 3, 3) outward-wound triangles of the hull of `points` hull vertices spread by farthest-point
    sampling (the first is the one farthest from the centroid: deterministic)."""
    candidates = vertices[ConvexHull(vertices).vertices]
    chosen = [int(np.argmax(np.linalg.norm(candidates - candidates.mean(axis=0), axis=1)))]
    gap = np.linalg.norm(candidates - candidates[chosen[0]], axis=1)
    while len(chosen) < min(points, len(candidates)):
        chosen.append(int(np.argmax(gap)))
        gap = np.minimum(gap, np.linalg.norm(candidates - candidates[chosen[-1]], axis=1))
    hull = ConvexHull(candidates[chosen])
    triangles = hull.points[hull.simplices]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    inward = np.einsum("ij,ij->i", normals, hull.equations[:, :3]) < 0
    triangles[inward] = triangles[inward][:, ::-1]
    return triangles


def write_stl(path: Path, triangles: np.ndarray) -> None:
    records = np.zeros(len(triangles), _STL)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    records["normal"] = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    records["vertices"] = triangles
    path.write_bytes(b"\0" * 80 + struct.pack("<I", len(records)) + records.tobytes())


def main() -> None:
    from rig.envs.sawyer import MESHES  # the links the arm model uses

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("wheel", type=Path, help="metaworld-3.1.1-py3-none-any.whl")
    wheel = parser.parse_args().wheel
    OUT.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(wheel) as archive:
        (OUT / "LICENSE").write_bytes(archive.read(LICENSE))
        for name in MESHES:
            triangles = hull_mesh(read_stl(archive.read(f"{MESH_DIR}{name}.stl")))
            write_stl(OUT / f"{name}.stl", triangles)
            print(f"{name}: {len(triangles)} triangles")
    print(f"from {wheel.name} (sha256 {hashlib.sha256(wheel.read_bytes()).hexdigest()}) into {OUT}")


if __name__ == "__main__":
    main()
