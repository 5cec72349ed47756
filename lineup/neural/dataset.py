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
vase        surfaces of revolution of a random smooth profile + text2mesh's vase
quadruped   spot, two cows, camel, elephant
bunny       three Stanford bunny variants
figure      armadillo (two resolutions), knight, cheburashka, fertility
airplane    gpytoolbox's airplane
octopus     libigl's octopus (boundary of the tet mesh)
bathtub     five ModelNet10 bathtubs (multi-component, non-manifold)
car         lineup.cars prototypes and style cars (when the module exists)
=========== =================================================================

Every sample is one source shape under a random **non-rigid deformation** (per-axis
scale, a twist about and a bend along random axes, a smooth random displacement
field), a uniformly random **rotation** in SO(3), **decimation** to
``faces`` (500, as Manifold40) by quadric collapse with a random aggressiveness,
normalisation to the unit sphere and Gaussian **vertex noise**. Meshes that end up
with fewer than ``faces`` triangles are padded with copies of random faces, as the
MeshNet reference does (a copy changes neither the max-pool nor any per-face value).

Train and test samples come from disjoint random streams of the same seed. For the
file-based classes the test shapes are new deformations of the *same* source models,
so test accuracy measures robustness to deformation, pose, noise and remeshing, not
generalisation to unseen instances (see ``docs/neural.md``).

:func:`load_manifold40` reads a user's Manifold40 copy (``<class>/<train|test>/*.obj``).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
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
)

#: file-based classes: class -> paths relative to the shared data directory
FILE_CLASSES: dict[str, tuple[str, ...]] = {
    "quadruped": (
        "common-3d-test-models/spot.obj",
        "common-3d-test-models/cow.obj",
        "libigl-tutorial-data/cow.off",
        "libigl-tutorial-data/camel_b.obj",
        "libigl-tutorial-data/elephant.obj",
    ),
    "bunny": (
        "common-3d-test-models/stanford-bunny.obj",
        "libigl-tutorial-data/bunny.off",
        "gpytoolbox/bunny_oded.obj",
    ),
    "figure": (
        "libigl-tutorial-data/armadillo.obj",
        "meshcnn/T54.obj",
        "libigl-tutorial-data/decimated-knight.off",
        "libigl-tutorial-data/cheburashka.off",
        "libigl-tutorial-data/fertility.off",
    ),
    "airplane": ("gpytoolbox/airplane.obj",),
    "octopus": ("libigl-tutorial-data/octopus-low.mesh",),
    "bathtub": tuple(f"modelnet10_zeaggler/bathtub_000{i}.off" for i in range(1, 6)),
}

#: extra sources of generated classes that exist as files
EXTRA_FILES: dict[str, tuple[str, ...]] = {"vase": ("text2mesh/vase.obj",)}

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
    else:  # pragma: no cover - guarded by the caller
        raise ValueError(cls)
    v, f = np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)
    return resample(v, f, SOURCE_FACES)


def _car_sources() -> list[tuple[np.ndarray, np.ndarray]]:
    try:
        from .. import cars  # another engineer's module; optional here

        meshes = list(cars.prototype_family().values()) + list(cars.style_cars().values())
    except Exception:  # noqa: BLE001 - absent or broken: the class is skipped with a note
        return []
    return [resample(np.array(m.vertices), np.array(m.faces), SOURCE_FACES) for m in meshes]


# ------------------------------------------------------------------------ augmentation

def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Uniform random rotation matrix (Shoemake quaternion method via scipy)."""
    return Rotation.random(random_state=rng).as_matrix()


def deform(v: np.ndarray, rng: np.random.Generator, displacement: float) -> np.ndarray:
    """Random smooth non-rigid deformation of a unit-sphere-normalised shape."""
    v = v * rng.uniform(0.75, 1.3, size=3)
    # twist about a random axis, angle linear in the coordinate along that axis
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t = v @ axis
    ang = rng.uniform(-0.6, 0.6) * t
    v = _rotate_about(v, axis, ang)
    # bend: rotate about a second axis by an angle quadratic along a third direction
    b_axis = np.cross(axis, rng.normal(size=3))
    b_axis /= np.linalg.norm(b_axis)
    s = v @ np.cross(axis, b_axis)
    v = _rotate_about(v, b_axis, rng.uniform(-0.4, 0.4) * s * np.abs(s))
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
    """Deform, rotate, decimate to ``cfg.faces``, normalise, jitter, featurise, pad."""
    v = normalization(v).apply(v)
    v = deform(v, rng, cfg.displacement) @ random_rotation(rng).T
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


def available_sources(cfg: DatasetConfig, data_dir: Path | None = None
                      ) -> tuple[dict[str, list], list[str]]:
    """Source shapes per class (``None`` entries = generated on the fly) and notes."""
    data_dir = data_dir or shared_data_dir()
    notes: list[str] = []
    sources: dict[str, list] = {}

    def wanted(cls: str) -> bool:
        return not cfg.classes or cls in cfg.classes

    for cls in filter(wanted, GENERATED_CLASSES):
        extra = [data_dir / p for p in EXTRA_FILES.get(cls, ())]
        sources[cls] = [None] + [_load_source(p) for p in extra if p.is_file()]
    for cls, rels in FILE_CLASSES.items():
        if not wanted(cls):
            continue
        found = [data_dir / p for p in rels if (data_dir / p).is_file()]
        if len(found) < len(rels):
            notes.append(f"{cls}: {len(rels) - len(found)} of {len(rels)} files missing")
        if found:
            sources[cls] = [_load_source(p) for p in found]
    if cfg.include_cars and wanted("car"):
        cars = _car_sources()
        if cars:
            sources["car"] = cars
        else:
            notes.append("car: lineup.cars not available, class skipped")
    return sources, notes


def build_dataset(
    cfg: DatasetConfig | None = None,
    *,
    data_dir: Path | None = None,
    progress: Progress | None = None,
) -> tuple[MeshDataset, MeshDataset, list[str]]:
    """Make the train and test sets; returns ``(train, test, notes)``."""
    cfg = cfg or DatasetConfig()
    sources, notes = available_sources(cfg, data_dir)
    if len(sources) < 2:
        raise LineupInputError("fewer than two classes have sources", code="no-dataset")
    names = sorted(sources)
    total = len(names) * (cfg.train_per_class + cfg.test_per_class)
    done = 0
    parts = []
    for split, per_class, stream in (("train", cfg.train_per_class, 0),
                                     ("test", cfg.test_per_class, 1)):
        samples, labels = [], []
        for ci, cls in enumerate(names):
            # one independent stream per (split, class): adding a class changes no other
            rng = np.random.default_rng([cfg.seed, stream, ci])
            srcs = sources[cls]
            for j in range(per_class):
                src = srcs[j % len(srcs)]
                v, f = src if src is not None else _random_generated(cls, rng)
                samples.append(make_sample(v, f, rng, cfg))
                labels.append(ci)
                done += 1
                if progress is not None:
                    progress(done / total, f"dataset {split}")
        parts.append(_stack(samples, labels, names))
    return parts[0], parts[1], notes


def cached_dataset(
    cfg: DatasetConfig, cache_dir: Path, *, progress: Progress | None = None
) -> tuple[MeshDataset, MeshDataset, list[str]]:
    """:func:`build_dataset` with an ``.npz`` cache keyed by the config hash."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    tr, te = cache_dir / f"train-{cfg.key()}.npz", cache_dir / f"test-{cfg.key()}.npz"
    notes_path = cache_dir / f"notes-{cfg.key()}.json"
    if tr.is_file() and te.is_file() and notes_path.is_file():
        return MeshDataset.load(tr), MeshDataset.load(te), json.loads(notes_path.read_text())
    train, test, notes = build_dataset(cfg, progress=progress)
    train.save(tr)
    test.save(te)
    notes_path.write_text(json.dumps(notes))
    return train, test, notes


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
