"""A MeshNet classification set built from what we have (no Manifold40 here).

Classes (:data:`GENERATED_CLASSES` are made in code with random parameters; the
others come from files under ``../shared/data`` and from :mod:`lineup.cars` when it
exists -- a class whose sources are all missing is dropped, with a note):

=========== =================================================================
sphere      icospheres / UV spheres, stretched into random ellipsoids
box         cuboids of random aspect
cylinder    random radius / height
cone        random radius / height
torus       random major / minor radius
capsule     random radius / height
pyramid     square pyramids and tetrahedra of random proportions
vase        surfaces of revolution of a random smooth profile (+ text2mesh's vase,
            held out)
prism       regular 3-, 5-, 6-sided prisms
star        extruded 4- to 8-pointed stars
spring      helical tubes (2-5 turns)
knot        tubes along (2,3), (3,2), (2,5), (3,4) torus knots
table       a top and four legs (separate boxes)
chair       a seat, four legs and a back (separate boxes)
dumbbell    two balls on a bar (surface of revolution)
bowl        a thick hemispherical shell of random depth
quadruped   spot, cow (two files), camel, elephant
bunny       three Stanford bunny variants
figure      armadillo (two resolutions), knight, cheburashka, fertility
airplane    gpytoolbox's airplane
octopus     libigl's octopus (boundary of the tet mesh)
bathtub     five ModelNet10 bathtubs (multi-component, non-manifold)
car         lineup.cars prototypes and style cars (when the module exists)
=========== =================================================================

Every sample is one source shape under a random **non-rigid deformation** (per-axis
scale 0.6-1.5, a taper, a twist about and a bend along random axes, a smooth random
displacement field), a random **rotation** (:data:`ROTATIONS`: uniform in SO(3), one
of the cube's 24 rotations, or none), **remeshing** to ``faces`` (500, as
Manifold40) by quadric collapse with a random aggressiveness, after a random midpoint
subdivision or a first decimation to 2-4x ``faces`` (so one shape reaches 500 faces
through different triangulations), normalisation to the unit sphere and Gaussian
**vertex noise**. Meshes that end up with fewer than ``faces`` triangles are padded
with copies of random faces, as the MeshNet reference does (a copy changes neither
the max-pool nor any per-face value).

Three splits (:func:`build_splits`), each ``(split, class)`` from its own random
stream of one seed: **train**; **test**, new deformations of the training instances
(robustness to deformation, pose, noise and remeshing); **unseen**, instances never
used in training in any form -- generated shapes of a separate stream and the file
models of :data:`HELDOUT_INSTANCES` (Spot and the elephant for the quadrupeds, the
knight, a bathtub, two cars, the text2mesh vase). Single-instance classes (bunny,
airplane, octopus) cannot be in the unseen split.

:func:`load_manifold40` reads a user's Manifold40 copy (``<class>/<train|test>/*.obj``).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..errors import LineupInputError, MeshError
from ..meshio import MeshLimits, face_areas, load_mesh
from ..progress import Progress
from .features import numpy_face_input
from .preprocess import drop_unreferenced, normalization, resample

GENERATED_CLASSES: tuple[str, ...] = (
    "sphere", "box", "cylinder", "cone", "torus", "capsule", "pyramid", "vase",
    "prism", "star", "spring", "knot", "table", "chair", "dumbbell", "bowl",
)

#: file-based classes: class -> instance -> paths relative to the shared data directory.
#: An *instance* is one shape: several files of the same model (the two cows, the three
#: bunnies, the two armadillos) are one instance, so that a held-out instance is never
#: seen in training under another file name.
FILE_CLASSES: dict[str, dict[str, tuple[str, ...]]] = {
    "quadruped": {
        "spot": ("common-3d-test-models/spot.obj",),
        "cow": ("common-3d-test-models/cow.obj", "libigl-tutorial-data/cow.off"),
        "camel": ("libigl-tutorial-data/camel_b.obj",),
        "elephant": ("libigl-tutorial-data/elephant.obj",),
    },
    "bunny": {
        "bunny": ("common-3d-test-models/stanford-bunny.obj",
                  "libigl-tutorial-data/bunny.off", "gpytoolbox/bunny_oded.obj"),
    },
    "figure": {
        "armadillo": ("libigl-tutorial-data/armadillo.obj", "meshcnn/T54.obj"),
        "knight": ("libigl-tutorial-data/decimated-knight.off",),
        "cheburashka": ("libigl-tutorial-data/cheburashka.off",),
        "fertility": ("libigl-tutorial-data/fertility.off",),
    },
    "airplane": {"airplane": ("gpytoolbox/airplane.obj",)},
    "octopus": {"octopus": ("libigl-tutorial-data/octopus-low.mesh",)},
    "bathtub": {f"bathtub_000{i}": (f"modelnet10_zeaggler/bathtub_000{i}.off",)
                for i in range(1, 6)},
}

#: extra sources of generated classes that exist as files (class -> instance -> paths)
EXTRA_FILES: dict[str, dict[str, tuple[str, ...]]] = {
    "vase": {"text2mesh-vase": ("text2mesh/vase.obj",)},
}

#: instances never used for training: the *unseen-instance* split is made of these
#: (plus freshly drawn generated shapes). Classes with a single instance (bunny,
#: airplane, octopus) cannot have one and are absent from that split.
HELDOUT_INSTANCES: dict[str, tuple[str, ...]] = {
    "quadruped": ("spot", "elephant"),
    "figure": ("knight",),
    "bathtub": ("bathtub_0005",),
    "car": ("van", "offroad"),
    "vase": ("text2mesh-vase",),
}

#: the rotation augmentations: ``so3`` uniform in SO(3); ``octahedral`` one of the 24
#: rotations of the cube (keeps an axis-aligned face axis-aligned, so the features can
#: stay sensitive to axis alignment, which the cube style's Gram matrix relies on);
#: ``none`` the source's own orientation
ROTATIONS: tuple[str, ...] = ("so3", "octahedral", "none")

#: sources are pre-decimated once to this many faces before per-sample work
SOURCE_FACES = 3000


def shared_data_dir() -> Path:
    """``$LINEUP_SHARED_DIR/data`` or ``<repo>/../shared/data``."""
    env = os.environ.get("LINEUP_SHARED_DIR")
    root = Path(env) if env else Path(__file__).resolve().parents[3] / "shared"
    return root / "data"


@dataclass
class DatasetConfig:
    """What :func:`build_dataset` makes; its hash names the cache file."""

    faces: int = 500
    train_per_class: int = 40
    test_per_class: int = 16
    seed: int = 0
    noise: float = 0.005
    displacement: float = 0.05
    include_cars: bool = True
    classes: list[str] = field(default_factory=list)  # empty = all available
    #: samples per class of the unseen-instance split (held-out instances only)
    unseen_per_class: int = 16
    # the shipped weights' augmentation: chosen by the cube-style measurement
    # (docs/neural.md "Rotation augmentation and the cube style")
    rotation: str = "octahedral"  # one of ROTATIONS
    #: remeshing variety: random subdivision / two-stage decimation before the last one
    remesh: bool = True

    def __post_init__(self) -> None:
        if self.rotation not in ROTATIONS:
            raise LineupInputError(f"rotation must be one of {ROTATIONS}, got "
                                   f"{self.rotation!r}", code="bad-dataset-config")

    def key(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:12]


@dataclass
class MeshDataset:
    """Stacked MeshNet inputs (faces first) and labels."""

    centers: np.ndarray  # (N, m, 3) float32
    corners: np.ndarray  # (N, m, 9)
    normals: np.ndarray  # (N, m, 3)
    neighbors: np.ndarray  # (N, m, 3) int64
    labels: np.ndarray  # (N,) int64
    class_names: list[str]

    def __len__(self) -> int:
        return int(self.labels.shape[0])

    def save(self, path: Path) -> None:
        np.savez_compressed(
            path, centers=self.centers, corners=self.corners, normals=self.normals,
            neighbors=self.neighbors, labels=self.labels,
            class_names=np.array(self.class_names),
        )

    @classmethod
    def load(cls, path: Path) -> MeshDataset:
        z = np.load(path)
        return cls(z["centers"], z["corners"], z["normals"], z["neighbors"], z["labels"],
                   [str(s) for s in z["class_names"]])


# ----------------------------------------------------------------------------- sources

def _read_medit_surface(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and the ``Triangles`` block of a MEDIT ``.mesh`` file."""
    tokens = path.read_text().split()
    i, V, F = 0, None, None
    while i < len(tokens):
        t = tokens[i]
        if t == "Vertices":
            n = int(tokens[i + 1])
            V = np.array(tokens[i + 2 : i + 2 + 4 * n], float).reshape(n, 4)[:, :3]
            i += 2 + 4 * n
        elif t == "Triangles":
            n = int(tokens[i + 1])
            F = np.array(tokens[i + 2 : i + 2 + 4 * n], np.int64).reshape(n, 4)[:, :3] - 1
            i += 2 + 4 * n
        else:
            i += 1
    if V is None or F is None:
        raise MeshError(f"{path}: no Vertices/Triangles block", code="unparseable-mesh")
    return drop_unreferenced(V, F)


def _load_source(path: Path) -> tuple[np.ndarray, np.ndarray]:
    if path.suffix == ".mesh":
        v, f = _read_medit_surface(path)
    else:
        # raw CAD files (ModelNet) have a few zero-area faces: tolerate, then drop them
        m = load_mesh(path, limits=MeshLimits(degenerate_tolerance=0.5))
        f = np.array(m.faces)
        f = f[face_areas(m.vertices, f) > 1e-12 * m.diagonal**2]
        v, f = drop_unreferenced(np.array(m.vertices), f)
    return resample(v, f, SOURCE_FACES)


# whole: a flat table of the generated classes, one shape per branch and no state shared
# between branches; each branch's draws from ``rng`` (their order is the data set) stay
# next to the shape they parametrise
def _random_generated(cls: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One random member of a generated class, roughly ``SOURCE_FACES`` faces."""
    u = rng.uniform
    if cls == "sphere":
        m = (trimesh.creation.icosphere(subdivisions=4) if rng.random() < 0.5
             else trimesh.creation.uv_sphere(count=[32, 32]))
        m.apply_scale(u(0.6, 1.4, size=3))
    elif cls == "box":
        m = trimesh.creation.box(extents=u(0.3, 1.5, size=3))
    elif cls == "cylinder":
        m = trimesh.creation.cylinder(radius=u(0.2, 0.8), height=u(0.3, 2.0),
                                      sections=int(rng.integers(16, 48)))
    elif cls == "cone":
        m = trimesh.creation.cone(radius=u(0.3, 1.0), height=u(0.5, 2.0),
                                  sections=int(rng.integers(16, 48)))
    elif cls == "torus":
        R = u(0.6, 1.0)
        m = trimesh.creation.torus(major_radius=R, minor_radius=R * u(0.15, 0.5),
                                   major_sections=48, minor_sections=24)
    elif cls == "capsule":
        m = trimesh.creation.capsule(height=u(0.3, 1.5), radius=u(0.2, 0.6),
                                     count=[24, 24])
    elif cls == "pyramid":
        h = u(0.5, 1.5)
        if rng.random() < 0.5:
            a = u(0.5, 1.2)
            pts = np.array([[a, a, 0], [-a, a, 0], [-a, -a, 0], [a, -a, 0], [0, 0, h]])
        else:
            t = 2 * np.pi * np.arange(3) / 3 + u(0, 1)
            pts = np.vstack([np.stack([np.cos(t), np.sin(t), 0 * t], 1), [[0, 0, h]]])
        m = trimesh.convex.convex_hull(pts)
    elif cls == "vase":
        z = np.linspace(0, u(1.0, 2.5), 24)
        k = rng.uniform(0.5, 3.0, size=2)
        r = 0.35 + 0.15 * np.sin(k[0] * z + u(0, 6)) + 0.1 * np.sin(k[1] * z + u(0, 6))
        r = np.clip(r, 0.08, None)
        profile = np.vstack([[0, z[0]], np.stack([r, z], 1), [0, z[-1]]])
        m = trimesh.creation.revolve(profile, sections=40)
    elif cls == "prism":
        # a cylinder with 3, 5 or 6 sections is a regular prism (4 would be a box)
        m = trimesh.creation.cylinder(radius=u(0.3, 0.9), height=u(0.3, 2.0),
                                      sections=int(rng.choice([3, 5, 6])))
    elif cls == "star":
        n = int(rng.integers(4, 9))
        return resample(*_star_prism(n, u(0.3, 0.7), u(0.2, 1.2)), SOURCE_FACES)
    elif cls == "spring":
        turns, R = u(2.0, 5.0), u(0.5, 1.0)
        t = np.linspace(0, 2 * np.pi * turns, int(64 * turns))
        path = np.stack([R * np.cos(t), R * np.sin(t), u(0.15, 0.5) * t], 1)
        return resample(*_tube(path, R * u(0.08, 0.25), closed=False), SOURCE_FACES)
    elif cls == "knot":
        p, q = ((2, 3), (3, 2), (2, 5), (3, 4))[int(rng.integers(4))]
        R, r = u(0.8, 1.2), u(0.3, 0.5)
        t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
        rad = R + r * np.cos(q * t)
        path = np.stack([rad * np.cos(p * t), rad * np.sin(p * t), r * np.sin(q * t)], 1)
        return resample(*_tube(path, u(0.08, 0.16), closed=True), SOURCE_FACES)
    elif cls in ("table", "chair"):
        return resample(*_furniture(cls, rng), SOURCE_FACES)
    elif cls == "dumbbell":
        L, rb, rh = u(0.8, 1.5), u(0.25, 0.5), u(0.06, 0.18)
        z = np.linspace(-L, L, 64)
        r = np.full_like(z, rh)
        for zc in (-L + rb, L - rb):
            inside = np.abs(z - zc) < rb
            r[inside] = np.maximum(r[inside], np.sqrt(rb**2 - (z[inside] - zc) ** 2))
        profile = np.vstack([[0, -L], np.stack([r, z], 1)[1:-1], [0, L]])
        m = trimesh.creation.revolve(profile, sections=40)
    elif cls == "bowl":
        R, th, depth = u(0.6, 1.0), u(0.04, 0.12), u(0.4, 1.0)
        a = np.linspace(0, np.pi / 2, 20)
        outer = np.stack([R * np.sin(a), -depth * R * np.cos(a)], 1)
        inner = np.stack([(R - th) * np.sin(a), -depth * R * np.cos(a) + th], 1)[::-1]
        profile = np.vstack([outer, inner])  # both ends on the axis (r = 0)
        m = trimesh.creation.revolve(profile, sections=40)
    else:  # pragma: no cover - guarded by the caller
        raise ValueError(cls)
    v, f = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    return resample(v, f, SOURCE_FACES)


def _outward(v: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flip all faces of a closed mesh whose signed volume is negative."""
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    vol = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
    return (v, f[:, ::-1].copy()) if vol < 0 else (v, f)


def _tube(path: np.ndarray, radius: float, *, closed: bool, sections: int = 12
          ) -> tuple[np.ndarray, np.ndarray]:
    """A circular tube of ``radius`` around a polyline (capped when open).

    The ring frames are parallel-transported along the path (each normal is the
    previous one projected onto the plane orthogonal to the tangent), so the rings do
    not twist; a closed path can keep a small seam twist, harmless for a dataset.
    """
    n = path.shape[0]
    T = (np.roll(path, -1, 0) - np.roll(path, 1, 0)) if closed else np.gradient(path, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    N = np.zeros_like(path)
    a = np.eye(3)[int(np.argmin(np.abs(T[0])))]
    N[0] = np.cross(T[0], a) / np.linalg.norm(np.cross(T[0], a))
    for i in range(1, n):
        w = N[i - 1] - (N[i - 1] @ T[i]) * T[i]
        N[i] = w / np.linalg.norm(w)
    B = np.cross(T, N)
    th = 2 * np.pi * np.arange(sections) / sections
    ring = np.cos(th)[None, :, None] * N[:, None] + np.sin(th)[None, :, None] * B[:, None]
    v = (path[:, None] + radius * ring).reshape(-1, 3)
    i = np.arange(n if closed else n - 1)[:, None]
    k = np.arange(sections)[None, :]
    a0, a1 = i * sections + k, i * sections + (k + 1) % sections
    b0, b1 = ((i + 1) % n) * sections + k, ((i + 1) % n) * sections + (k + 1) % sections
    f = np.concatenate([np.stack([a0, b0, b1], -1).reshape(-1, 3),
                        np.stack([a0, b1, a1], -1).reshape(-1, 3)])
    if not closed:
        c0, c1 = len(v), len(v) + 1
        v = np.vstack([v, path[0], path[-1]])
        kk = np.arange(sections)
        last = (n - 1) * sections
        f = np.concatenate([f, np.stack([np.full(sections, c0), (kk + 1) % sections, kk], 1),
                            np.stack([np.full(sections, c1), last + kk,
                                      last + (kk + 1) % sections], 1)])
    return _outward(v, f.astype(np.int64))


def _star_prism(n: int, inner: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """An extruded ``n``-pointed star (outer radius 1): star-shaped about its centre,
    so fans from the two cap centres triangulate the caps."""
    th = np.pi * np.arange(2 * n) / n
    r = np.where(np.arange(2 * n) % 2 == 0, 1.0, inner)
    ring = np.stack([r * np.cos(th), r * np.sin(th)], 1)
    k = 2 * n
    v = np.vstack([np.c_[ring, np.zeros(k)], np.c_[ring, np.full(k, height)],
                   [[0, 0, 0], [0, 0, height]]])
    j = np.arange(k)
    jn = (j + 1) % k
    f = np.concatenate([np.stack([j, jn, k + jn], 1), np.stack([j, k + jn, k + j], 1),
                        np.stack([np.full(k, 2 * k), jn, j], 1),
                        np.stack([np.full(k, 2 * k + 1), k + j, k + jn], 1)])
    return _outward(v, f.astype(np.int64))


def _furniture(cls: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A table (top + 4 legs) or a chair (seat + 4 legs + back) of axis-aligned boxes,
    as separate components (like CAD furniture)."""
    u = rng.uniform
    w, d = u(0.6, 1.6), u(0.5, 1.2)
    h, t, leg = u(0.4, 1.2), u(0.04, 0.12), u(0.04, 0.12)
    parts = [((w, d, t), (0, 0, h + t / 2))]
    for sx in (-1, 1):
        for sy in (-1, 1):
            parts.append(((leg, leg, h), (sx * (w - leg) / 2, sy * (d - leg) / 2, h / 2)))
    if cls == "chair":
        bh = u(0.4, 1.0)
        parts.append(((w, t, bh), (0, (d - t) / 2, h + t + bh / 2)))
    vs, fs, off = [], [], 0
    for ext, c in parts:
        b = trimesh.creation.box(extents=ext)
        vs.append(np.asarray(b.vertices) + np.asarray(c))
        fs.append(np.asarray(b.faces) + off)
        off += len(b.vertices)
    return np.vstack(vs), np.vstack(fs).astype(np.int64)


def _car_sources() -> list[tuple[str, tuple[np.ndarray, np.ndarray]]]:
    try:
        from .. import cars  # another engineer's module; optional here

        meshes = {**cars.prototype_family(), **cars.style_cars()}
    except Exception:  # noqa: BLE001 - absent or broken: the class is skipped with a note
        return []
    return [(name, resample(np.array(m.vertices), np.array(m.faces), SOURCE_FACES))
            for name, m in meshes.items()]


# ------------------------------------------------------------------------ augmentation

def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation matrix (Shoemake quaternion method via scipy)."""
    return Rotation.random(random_state=rng).as_matrix()


def octahedral_rotation(rng: np.random.Generator) -> np.ndarray:
    """One of the 24 rotations of the cube, uniformly: a signed permutation matrix of
    determinant +1 (axis-aligned faces stay axis-aligned)."""
    P = np.eye(3)[rng.permutation(3)]
    signs = rng.choice([-1.0, 1.0], size=3)
    # det(diag(s) P) = s0 s1 s2 det(P): the third sign makes it +1, and the 6 x 4
    # choices of (P, s0, s1) are the 24 rotations, each equally likely
    signs[2] = np.linalg.det(P) * signs[0] * signs[1]
    return P * signs[:, None]


def rotation_for(kind: str, rng: np.random.Generator) -> np.ndarray:
    """The augmentation rotation of :data:`ROTATIONS` ``kind``."""
    if kind == "so3":
        return random_rotation(rng)
    if kind == "octahedral":
        return octahedral_rotation(rng)
    return np.eye(3)


def deform(v: np.ndarray, rng: np.random.Generator, displacement: float) -> np.ndarray:
    """Random smooth non-rigid deformation of a unit-sphere-normalised shape.

    Per-axis scale, a taper, a twist, a bend and smooth Fourier displacement, each of
    random strength (a random subset is near identity, so mild samples remain).
    """
    v = v * rng.uniform(0.6, 1.5, size=3)
    # taper: the two coordinates across a random axis scale linearly along it
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = v @ axis
    scale = 1.0 + rng.uniform(-0.35, 0.35) * t
    v = (v - np.outer(t, axis)) * scale[:, None] + np.outer(t, axis)
    # twist about a random axis, angle linear in the coordinate along that axis
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = v @ axis
    ang = rng.uniform(-0.8, 0.8) * t
    v = _rotate_about(v, axis, ang)
    # bend: rotate about a second axis by an angle quadratic along a third direction
    b_axis = np.cross(axis, rng.normal(size=3))
    b_axis /= np.linalg.norm(b_axis)
    s = v @ np.cross(axis, b_axis)
    v = _rotate_about(v, b_axis, rng.uniform(-0.5, 0.5) * s * np.abs(s))
    # smooth displacement: three random Fourier modes
    for _ in range(3):
        k = rng.normal(size=3) * rng.uniform(1.0, 4.0)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        v = v + displacement * rng.uniform(0.3, 1.0) * np.sin(v @ k + rng.uniform(0, 6.3))[
            :, None] * d
    return v


def _rotate_about(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of each row of ``v`` about ``axis`` by its own ``angle``."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    k = axis[None, :]
    return v * c + np.cross(k, v) * s + k * (v @ axis)[:, None] * (1 - c)


def make_sample(
    v: np.ndarray, f: np.ndarray, rng: np.random.Generator, cfg: DatasetConfig
) -> dict[str, np.ndarray]:
    """Deform, rotate, remesh to ``cfg.faces``, normalise, jitter, featurise, pad."""
    v = normalization(v).apply(v)
    v = deform(v, rng, cfg.displacement) @ rotation_for(cfg.rotation, rng).T
    if cfg.remesh:
        # remeshing variety: the same shape reaches 500 faces by different collapse
        # orders (a midpoint subdivision first, or a two-stage decimation)
        mode = int(rng.integers(3))
        if mode == 1:
            v, f = trimesh.remesh.subdivide(v, f)
        elif mode == 2:
            mid = int(rng.integers(2 * cfg.faces, 4 * cfg.faces))
            v, f = resample(v, f, mid, agg=float(rng.uniform(2.0, 5.0)), slack=0.0)
    v, f = resample(v, f, cfg.faces, agg=float(rng.uniform(5.0, 8.0)), slack=0.0)
    if f.shape[0] > cfg.faces:
        # collapse can stall on many small components (ModelNet CAD): drop the
        # smallest faces so every sample has exactly cfg.faces
        keep = np.sort(np.argsort(-face_areas(v, f))[: cfg.faces])
        v, f = drop_unreferenced(v, f[keep])
    v = normalization(v).apply(v)
    v = v + np.clip(rng.normal(scale=cfg.noise, size=v.shape), -5 * cfg.noise, 5 * cfg.noise)
    feat = numpy_face_input(v, f)
    m = f.shape[0]
    if m < cfg.faces:
        pad = rng.integers(0, m, size=cfg.faces - m)
        feat = {k: np.concatenate([a, a[pad]]) for k, a in feat.items()}
    return feat


def _stack(samples: list[dict[str, np.ndarray]], labels: list[int], names: list[str]
           ) -> MeshDataset:
    return MeshDataset(
        np.stack([s["centers"] for s in samples]),
        np.stack([s["corners"] for s in samples]),
        np.stack([s["normals"] for s in samples]),
        np.stack([s["neighbors"] for s in samples]).astype(np.int64),
        np.asarray(labels, dtype=np.int64),
        names,
    )


@dataclass
class ClassSources:
    """Source shapes of one class: ``None`` = a generated class (shapes drawn per
    instance); ``train`` / ``heldout`` list ``(instance name, (V, F))`` pairs."""

    generated: bool
    train: list[tuple[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=list)
    heldout: list[tuple[str, tuple[np.ndarray, np.ndarray]]] = field(default_factory=list)


def available_sources(cfg: DatasetConfig, data_dir: Path | None = None
                      ) -> tuple[dict[str, ClassSources], list[str]]:
    """File sources per class, split into training and held-out instances, and notes."""
    data_dir = data_dir or shared_data_dir()
    notes: list[str] = []
    sources: dict[str, ClassSources] = {}

    def wanted(cls: str) -> bool:
        return not cfg.classes or cls in cfg.classes

    for cls in filter(wanted, GENERATED_CLASSES):
        cs = ClassSources(generated=True)
        _load_instances(cs, cls, EXTRA_FILES.get(cls, {}), data_dir)
        sources[cls] = cs
    for cls, instances in FILE_CLASSES.items():
        if wanted(cls):
            cs = _file_class(cls, instances, data_dir, notes)
            if cs.train:
                sources[cls] = cs
    if cfg.include_cars and wanted("car"):
        cars = _car_sources()
        if cars:
            cs = ClassSources(generated=False)
            for inst, shape in cars:
                _add_instance(cs, "car", inst, shape)
            sources["car"] = cs
        else:
            notes.append("car: lineup.cars not available, class skipped")
    return sources, notes


def _add_instance(cs: ClassSources, cls: str, inst: str, shape: tuple) -> None:
    """``shape`` as a training instance of ``cls``, or held out (:data:`HELDOUT_INSTANCES`)."""
    (cs.heldout if inst in HELDOUT_INSTANCES.get(cls, ()) else cs.train).append((inst, shape))


def _load_instances(
    cs: ClassSources, cls: str, instances: dict[str, tuple[str, ...]], data_dir: Path
) -> int:
    """Load every file of ``instances`` (paths relative to ``data_dir``) into ``cs``;
    returns how many files are missing."""
    missing = 0
    for inst, rels in instances.items():
        for p in (data_dir / r for r in rels):
            if p.is_file():
                _add_instance(cs, cls, inst, _load_source(p))
            else:
                missing += 1
    return missing


def _file_class(
    cls: str, instances: dict[str, tuple[str, ...]], data_dir: Path, notes: list[str]
) -> ClassSources:
    """The sources of a file class; what is missing goes to ``notes``."""
    cs = ClassSources(generated=False)
    missing = _load_instances(cs, cls, instances, data_dir)
    if missing:
        notes.append(f"{cls}: {missing} files missing")
    if not cs.train and cs.heldout:
        # a class needs training shapes: use the held-out ones, and say so
        notes.append(f"{cls}: only held-out instances found; trained on them")
        cs.train, cs.heldout = cs.heldout, []
    return cs


def build_splits(
    cfg: DatasetConfig | None = None,
    *,
    data_dir: Path | None = None,
    progress: Progress | None = None,
) -> tuple[MeshDataset, MeshDataset, MeshDataset, list[str]]:
    """Make the train, in-distribution test and unseen-instance test sets.

    * **train**: random deformations of the training instances. For a generated
      class every sample is a new instance (its own random parameters); for a file
      class the training instances are cycled.
    * **test** (in-distribution): *new* deformations of the *training* instances
      (for a generated class: of the first ``test_per_class`` training instances) --
      robustness to deformation, pose, noise and remeshing.
    * **unseen**: deformations of instances never used in training in any form:
      generated shapes of a separate random stream, and the file instances of
      :data:`HELDOUT_INSTANCES`. Classes with no held-out instance are absent.

    Returns ``(train, test, unseen, notes)``. Every ``(split, class)`` has its own
    random stream of ``cfg.seed``: adding a class or a split changes no other.
    """
    cfg = cfg or DatasetConfig()
    sources, notes = available_sources(cfg, data_dir)
    if len(sources) < 2:
        raise LineupInputError("fewer than two classes have sources", code="no-dataset")
    names = sorted(sources)
    no_unseen = [c for c in names if not sources[c].generated and not sources[c].heldout]
    if no_unseen and cfg.unseen_per_class:
        notes.append("unseen split: no held-out instance for " + ", ".join(no_unseen))
    total = len(names) * (cfg.train_per_class + cfg.test_per_class + cfg.unseen_per_class)
    done = 0

    def tick(split: str) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done / total, f"dataset {split}")

    parts = [_split(split, per_class, stream, names, sources, cfg, tick)
             for split, per_class, stream in (("train", cfg.train_per_class, 0),
                                              ("test", cfg.test_per_class, 1),
                                              ("unseen", cfg.unseen_per_class, 2))]
    return parts[0], parts[1], parts[2], notes


def _split(
    split: str,
    per_class: int,
    stream: int,
    names: list[str],
    sources: dict[str, ClassSources],
    cfg: DatasetConfig,
    tick: Callable[[str], None],
) -> MeshDataset:
    """``per_class`` samples of every class for one split (see :func:`build_splits`).

    Each class draws its deformations from the stream ``(seed, stream, class index)``
    and its generated instances from ``(seed, 10, class index)`` (train and test:
    the same instances) or ``(seed, 11, class index)`` (unseen). ``tick(split)`` is
    called once per sample.
    """
    samples, labels = [], []
    for ci, cls in enumerate(names):
        cs = sources[cls]
        rng = np.random.default_rng([cfg.seed, stream, ci])
        # generated instances: training ones from stream 10, held-out from 11;
        # regenerated identically for the train and the test split
        inst_rng = np.random.default_rng([cfg.seed, 11 if split == "unseen" else 10, ci])
        files = cs.heldout if split == "unseen" else cs.train
        if split == "unseen" and not files and not cs.generated:
            continue
        for j in range(per_class):
            if cs.generated and (not files or j % 4 != 3):
                # one in four generated samples uses a file instance when there is one
                v, f = _random_generated(cls, inst_rng)
            else:
                v, f = files[j % len(files)][1]
            samples.append(make_sample(v, f, rng, cfg))
            labels.append(ci)
            tick(split)
    return _stack(samples, labels, names) if samples else _empty(cfg, names)


def _empty(cfg: DatasetConfig, names: list[str]) -> MeshDataset:
    m = cfg.faces
    z = np.zeros((0, m, 3), np.float32)
    return MeshDataset(z, np.zeros((0, m, 9), np.float32), z.copy(),
                       np.zeros((0, m, 3), np.int64), np.zeros(0, np.int64), names)


def build_dataset(
    cfg: DatasetConfig | None = None,
    *,
    data_dir: Path | None = None,
    progress: Progress | None = None,
) -> tuple[MeshDataset, MeshDataset, list[str]]:
    """Make the train and in-distribution test sets; returns ``(train, test, notes)``.

    :func:`build_splits` also makes the unseen-instance split.
    """
    # the unseen split has its own random stream: skipping it changes neither other split
    cfg = replace(cfg or DatasetConfig(), unseen_per_class=0)
    tr, te, _, notes = build_splits(cfg, data_dir=data_dir, progress=progress)
    return tr, te, notes


def cached_dataset(
    cfg: DatasetConfig, cache_dir: Path, *, progress: Progress | None = None
) -> tuple[MeshDataset, MeshDataset, MeshDataset, list[str]]:
    """:func:`build_splits` with an ``.npz`` cache keyed by the config hash."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    key = cfg.key()
    paths = [cache_dir / f"{split}-{key}.npz" for split in ("train", "test", "unseen")]
    notes_path = cache_dir / f"notes-{key}.json"
    if all(p.is_file() for p in paths) and notes_path.is_file():
        return (*(MeshDataset.load(p) for p in paths), json.loads(notes_path.read_text()))
    *sets, notes = build_splits(cfg, progress=progress)
    for ds, p in zip(sets, paths, strict=True):
        ds.save(p)
    notes_path.write_text(json.dumps(notes))
    return (*sets, notes)


def load_manifold40(
    root: Path, faces: int = 500, *, progress: Progress | None = None
) -> tuple[MeshDataset, MeshDataset]:
    """Read ``root/<class>/<train|test>/*.obj`` (Manifold40 layout) into datasets.

    Meshes are centred, scaled to the unit sphere and resampled to ``faces`` if they
    are not at that count already (Manifold40 meshes have exactly 500).
    """
    root = Path(root)
    names = sorted(p.name for p in root.iterdir() if (p / "train").is_dir())
    if not names:
        raise LineupInputError(f"{root}: no <class>/train folders", code="no-dataset")
    paths = [(split, ci, p) for split in ("train", "test") for ci, c in enumerate(names)
             for p in sorted((root / c / split).glob("*.obj"))]
    out: dict[str, tuple[list, list]] = {"train": ([], []), "test": ([], [])}
    rng = np.random.default_rng(0)
    for i, (split, ci, p) in enumerate(paths):
        m = load_mesh(p)
        v, f = drop_unreferenced(np.array(m.vertices), np.array(m.faces))
        if f.shape[0] != faces:
            v, f = resample(v, f, faces)
        v = normalization(v).apply(v)
        feat = numpy_face_input(v, f[:faces])
        n = feat["centers"].shape[0]
        if n < faces:
            pad = rng.integers(0, n, size=faces - n)
            feat = {k: np.concatenate([a, a[pad]]) for k, a in feat.items()}
        out[split][0].append(feat)
        out[split][1].append(ci)
        if progress is not None:
            progress((i + 1) / len(paths), "manifold40")
    return (_stack(*out["train"], names), _stack(*out["test"], names))
