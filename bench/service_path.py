"""The worker's line-up path against the library, in one process (issue 22).

``bench/scale_service.py`` times the whole service (HTTP, Redis, a worker); this
isolates what the worker's ``lineup`` kind does *besides* the library's line-up, on
the built-in family subdivided to ``--size`` (389k or 1.56M vertices), prepared once:

* **library**: :func:`style_lineup` of a new style on the prepared prototypes, and the
  same plus one :func:`write_lineup_glb` (what a library user who wants a file does);
* **worker path, before** (issue 22's baseline, reproduced in the same run): the six
  meshes read from the store by decoding the ``.npz`` bytes, the line-up, the line-up
  GLB (each member's faces written again), then each member's own GLB with its normals
  computed a second time (the faces copied per member: the old writer wrote them
  per member; a no-op for the merged writer, which always does);
* **worker path, now**: the meshes memory-mapped from the local store where the blob
  allows it (:func:`lineup.store.map_mesh`: the uncompressed layout 1; the compact
  layout 2 that :func:`lineup.store.put_mesh` writes now is decoded, its faces once
  per family: :func:`lineup.store.decode_mesh`; before, each blob's on its own),
  the line-up, the line-up GLB, and the members' GLBs reusing each member's normals
  (:attr:`lineup.mesh.Mesh.normals`).

Each path's stages are timed after one warm-up line-up (the first line-up of a process
detects the family's level); the ratio is to the library line-up plus its GLB.

    python bench/service_path.py [--size 400k|1.6M] [--repeat 1]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

LEVELS = {"25k": 1, "100k": 2, "400k": 3, "1.6M": 4}


def main(argv: list[str] | None = None) -> int:
    tmp = Path(tempfile.mkdtemp(prefix="lineup-bench-path-"))
    try:  # the store of a 1.56M family is ~1.5 GB: never left behind
        return run(argv, tmp)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run(argv: list[str] | None, tmp: Path) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", default="400k", choices=tuple(LEVELS))
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args(argv)

    from lineup import cars
    from lineup.gltf import write_lineup_glb, write_mesh_glb
    from lineup.mesh import Mesh
    from lineup.spectral import multilevel
    from lineup.spectral.cache import BasisCache
    from lineup.spectral.lineup import prepare_prototypes, style_lineup
    from lineup.store import LocalStore, get_mesh, put_mesh

    store = LocalStore(tmp / "store")
    level = LEVELS[args.size]

    def fine(mesh: Mesh, name: str) -> Mesh:
        for _ in range(level):
            mesh = multilevel.subdivide(mesh, name=name)
        return mesh

    t0 = time.perf_counter()
    family = {n: fine(m, n) for n, m in cars.prototype_family().items()}
    style = fine(cars.car("rally"), "rally")
    keys = {n: put_mesh(store, m) for n, m in [*family.items(), ("rally", style)]}
    cache = BasisCache(store)
    prepare_prototypes(family, cache=cache)
    print(f"{style.n_vertices} vertices; family built, stored and prepared in "
          f"{time.perf_counter() - t0:.1f} s", flush=True)
    del family, style

    def lineup(meshes: dict[str, Mesh]) -> list:
        s = meshes["rally"]
        protos = {n: m for n, m in meshes.items() if n != "rally"}
        return style_lineup(s, protos, cache=cache)

    def library() -> dict[str, float]:
        meshes = {n: get_mesh(store, k, mmap=False) for n, k in keys.items()}
        for m in meshes.values():
            _ = m.topology_id  # the library user's meshes: in memory, hashed
        t, c = time.perf_counter(), time.process_time()
        members = lineup(meshes)
        t_l, c_l = time.perf_counter() - t, time.process_time() - c
        with open(tmp / "lib.glb", "wb") as fh:
            write_lineup_glb(fh, members)
        return {"line-up": t_l, "line-up + GLB": time.perf_counter() - t,
                "cpu line-up": c_l, "cpu": time.process_time() - c}

    import lineup.store as store_mod

    shared_faces = store_mod._shared_faces

    def worker(before: bool) -> dict[str, float]:
        out: dict[str, float] = {}
        # before: every blob's faces decoded on their own (no family sharing)
        store_mod._shared_faces = ((lambda data, shape, decode: decode()) if before
                                   else shared_faces)
        t, c = time.perf_counter(), time.process_time()
        meshes = {n: get_mesh(store, k, mmap=not before) for n, k in keys.items()}
        store_mod._shared_faces = shared_faces
        out["read 6 meshes"] = time.perf_counter() - t
        t1 = time.perf_counter()
        members = lineup(meshes)
        out["line-up"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        with store.open_write("results/lineup.glb") as fh:
            if before:
                # no shared indices: each member's own face array object, no topology id
                for m in members:
                    m.mesh = Mesh(m.mesh.vertices, m.mesh.faces.copy(), m.mesh.name)
            write_lineup_glb(fh, members)
        out["line-up GLB"] = time.perf_counter() - t1
        t1 = time.perf_counter()
        for m in members:
            named = (Mesh(m.mesh.vertices, m.mesh.faces, m.name) if before  # normals again
                     else m.mesh.with_vertices(m.mesh.vertices, name=m.name))
            with store.open_write(f"results/members/{m.name}.glb") as fh:
                write_mesh_glb(fh, named, extras=m.extras or None)
        out["5 member GLBs"] = time.perf_counter() - t1
        out["total"] = time.perf_counter() - t
        out["cpu"] = time.process_time() - c
        return out

    # warm-up: the first line-up of a process detects the family's level and maps the
    # cached bases; every path below then starts from the same warm process
    lineup({n: get_mesh(store, k) for n, k in keys.items()})
    load0 = os.getloadavg()
    runs: dict[str, list[dict[str, float]]] = {"library": [], "before": [], "now": []}
    paths = {"library": library, "before": lambda: worker(True), "now": lambda: worker(False)}
    order = list(paths)
    for i in range(args.repeat):
        for name in order[i % 3:] + order[: i % 3]:  # each path first once in three
            runs[name].append(paths[name]())
    load1 = os.getloadavg()

    def med(name: str, key: str) -> float:
        return statistics.median(r[key] for r in runs[name])

    ref = med("library", "line-up + GLB")
    print(f"\n{args.size} family; load average before {load0[0]:.1f}, after {load1[0]:.1f} "
          f"(1 min); {os.cpu_count()} cores; median of {args.repeat}\n")
    ref_cpu = med("library", "cpu")
    lib_l, lib_cpu_l = med("library", "line-up"), med("library", "cpu line-up")
    # CPU seconds (this process's user + system): what a loaded machine inflates far
    # less than the wall times, which swing by 2x between runs here
    print("| path | read 6 meshes s | line-up s | line-up GLB s | 5 member GLBs s | total s "
          "| CPU s | ratio to library line-up + GLB (wall / CPU) | to library line-up "
          "(wall / CPU) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| library | - | {lib_l:.2f} | {ref - lib_l:.2f} | - | {ref:.2f} | {ref_cpu:.2f} | "
          f"1.00 / 1.00 | {ref / lib_l:.2f} / {ref_cpu / lib_cpu_l:.2f} |")
    for name, label in (("before", "worker path, before"), ("now", "worker path, now")):
        cells = " | ".join(f"{med(name, k):.2f}" for k in
                           ("read 6 meshes", "line-up", "line-up GLB", "5 member GLBs", "total",
                            "cpu"))
        print(f"| {label} | {cells} | {med(name, 'total') / ref:.2f} / "
              f"{med(name, 'cpu') / ref_cpu:.2f} | {med(name, 'total') / lib_l:.2f} / "
              f"{med(name, 'cpu') / lib_cpu_l:.2f} |")
    print(f"\nlibrary line-up alone: {lib_l:.2f} s wall, {lib_cpu_l:.2f} s CPU")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
