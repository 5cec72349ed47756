"""Large families end to end through the real service (issue 13).

``bench/scale.py`` times the library; this times what an integration does over HTTP,
on the real stack -- the API under uvicorn (a subprocess on 127.0.0.1), one Celery
worker (started fresh per size, so its peak memory is that size's), the Redis at
``--redis`` under a fresh namespace, production settings otherwise -- for the built-in
cars midpoint-subdivided 2, 3 and 4 times (97k, 389k, 1.56M vertices):

1. upload the five prototypes and the style (binary PLY, the compact format that keeps
   vertex order; parsed by the API in its memory-capped child);
2. ``POST /v1/prototype-sets``: its job computes the bases once (on the detected
   coarse level);
3. ``POST /v1/lineups`` with a style the set has never seen, paper bands, default
   solver: submit -> succeeded;
4. ``GET /v1/jobs/{id}/result.glb``: the five members as one GLB;
5. ``POST /v1/meshes/{style}/basis {"k": 3000}``: the style's modes for the preview
   (the paper's style band ends at 3000; a coarse-level basis, computed once);
6. ``POST /v1/preview``, content = a prototype, the new style: a band-edge move (a new
   ``style_band`` upper end per request, so no cached mix answers) and a gain move,
   median of ``--previews`` requests, client time and the server's ``Server-Timing``.

Peak RSS is ``VmHWM`` of the worker's processes (main + pool child) and of the API.
Baseline in the same run: ``GET /healthz`` (the HTTP stack itself) and the library
call of each style's line-up in this process (what the service adds to it; each
job's ratio is against its own style's, whose filter costs differ), and the same
line-up as a file by the ``lineup lineup`` CLI in a fresh process (the library user's
whole path: reading the meshes, the line-up on a prepared cache, the GLB). Prints one
table per size.

``--lineup-only`` stops after the download (no preview basis, no previews) and runs
four line-ups: the first right after the set's job on the same worker (what a user
does next: that worker has read the family for the set), then on a worker restarted
after it (it has read nothing: the
meshes come from their blobs), then with another new style (the family decoded in the
worker, :mod:`lineup.mesh_cache`: the steady state), then the first style with another
gain; the worker logs at INFO and its ``line-up stages`` lines (read, line-up, line-up
GLB, member GLBs) join the table.

    python bench/scale_service.py [--sizes 100k,400k,1.6M] [--previews 11] [--lineup-only]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import httpx

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from bench.service import _wait as _wait_up  # noqa: E402  (the API's start-up wait)
from lineup_server.embedded import free_port  # noqa: E402

KEY = "bench-key-0123456789"
HEAD = {"Authorization": f"Bearer {KEY}"}
LEVELS = {"25k": 1, "100k": 2, "400k": 3, "1.6M": 4}


def _wait_job(client: httpx.Client, job_id: str, timeout: float = 1800) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        j = client.get(f"/v1/jobs/{job_id}").json()
        if j["status"] in ("succeeded", "failed", "canceled"):
            if j["status"] != "succeeded":
                raise SystemExit(f"job {job_id} ended {j['status']}: {j.get('error')}")
            return j
        time.sleep(0.1)
    raise SystemExit(f"job {job_id} did not finish in {timeout:.0f} s")


def _job(client: httpx.Client, path: str, body: dict) -> tuple[dict, float]:
    t0 = time.perf_counter()
    r = client.post(path, json=body)
    if r.status_code != 202:
        raise SystemExit(f"POST {path}: {r.status_code} {r.text[:500]}")
    payload = r.json()
    job = payload.get("job", payload)
    done = _wait_job(client, job["id"])
    # the estimate is in the 202 answer (a finished job's view no longer carries it)
    done.setdefault("estimated_seconds", job.get("estimated_seconds"))
    if done.get("estimated_seconds") is None:
        done["estimated_seconds"] = job.get("estimated_seconds")
    return done, time.perf_counter() - t0


def _estimated(job: dict) -> str:
    """The job's ``estimated_seconds`` (issue 20: estimates within 2x of the actual)."""
    est = job.get("estimated_seconds")
    return "no estimate" if est is None else f"estimated {est:.2f} s"


def _find(tree: object, key: str) -> dict | None:
    """The first dict value under ``key`` anywhere in a JSON answer."""
    if isinstance(tree, dict):
        if isinstance(tree.get(key), dict):
            return tree[key]
        tree = list(tree.values())
    if isinstance(tree, list):
        for item in tree:
            if (got := _find(item, key)) is not None:
                return got
    return None


def _hwm_bytes(pids: list[int]) -> int:
    """Largest ``VmHWM`` (peak resident set) among ``pids``."""
    best = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/status") as fh:
                for line in fh:
                    if line.startswith("VmHWM:"):
                        best = max(best, int(line.split()[1]) * 1024)
        except OSError:
            continue
    return best


def _group_pids(pgid: int) -> list[int]:
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.getpgid(int(d)) == pgid:
                    out.append(int(d))
            except OSError:
                continue
    return out


def _server_ms(header: str) -> float:
    """``mix;dur=1.23, total;dur=4.56`` -> 4.56 (the whole request inside the server)."""
    for part in header.split(","):
        name, _, dur = part.strip().partition(";dur=")
        if name == "total":
            return float(dur)
    return float("nan")


def _previews(client: httpx.Client, content: str, style: str, n: int, move: str
              ) -> tuple[list[float], list[float]]:
    """``n`` previews; ``move`` = ``band`` (a new style-band end each time) or ``gain``."""
    client_ms, server_ms = [], []
    for i in range(n):
        weights: dict = {"content_band": [0, 100], "style_band": [100, 3000]}
        if move == "band":
            weights["style_band"] = [100, 2000 + 50 * i]
        else:
            weights["style_gain"] = 1.0 + 0.05 * (i + 1)
        body = {"content": content, "style": style, "weights": weights, "displacement": False}
        t0 = time.perf_counter()
        r = client.post("/v1/preview", json=body,
                        headers={"Accept": "application/octet-stream"})
        client_ms.append((time.perf_counter() - t0) * 1000.0)
        if r.status_code != 200:
            raise SystemExit(f"preview: {r.status_code} {r.text[:300]}")
        server_ms.append(_server_ms(r.headers.get("Server-Timing", "")))
    return client_ms, server_ms


def _stage_lines(log: Path) -> list[str]:
    """The worker's ``line-up stages: ...`` messages (INFO, JSON or text lines)."""
    import json

    out = []
    for line in log.read_text(errors="replace").splitlines() if log.is_file() else []:
        if "line-up stages" not in line:
            continue
        try:
            out.append(str(json.loads(line)["msg"]).split(": ", 1)[1])
        except (ValueError, KeyError, IndexError):
            out.append(line.split("line-up stages: ", 1)[-1])
    return out


def _lineup_row(client: httpx.Client, rows: list[tuple], style_id: str, set_name: str,
                weights: dict | None, label_note: str, sname: str) -> float:
    """One line-up job (submit -> succeeded) and its download, as two table rows;
    returns the job's seconds."""
    body: dict = {"style": style_id, "prototype_set": set_name}
    if weights:  # another job (no cached result), the same family and style
        body["weights"] = weights
    job, dt = _job(client, "/v1/lineups", body)
    info = _find(job, "route") or {}
    note = ", ".join(f"{k} {info[k]}" for k in ("route", "filter", "degree",
                                                "error_estimate", "level") if k in info)
    rows.append((f"{sname}'s line-up (5 members){label_note}", f"{dt:.2f} s",
                 f"submit -> succeeded (load {os.getloadavg()[0]:.1f}); "
                 f"{_estimated(job)}; {note}"))
    t0 = time.perf_counter()
    glb = client.get(f"/v1/jobs/{job['id']}/result.glb")
    glb.raise_for_status()
    rows.append(("GET result.glb", f"{time.perf_counter() - t0:.2f} s",
                 f"{len(glb.content) / 2**20:.0f} MiB"))
    return dt


def run_size(label: str, base: str, s: object, tmp: Path, previews: int,
             lineup_only: bool = False) -> list[tuple]:
    from lineup import cars
    from lineup.meshio import export_mesh
    from lineup.spectral import multilevel
    from lineup.spectral.lineup import style_lineup
    from lineup_server.embedded import start_worker, stop_worker, wait_for_workers

    level = LEVELS[label]

    def fine(mesh: object, name: str) -> object:
        for _ in range(level):
            mesh = multilevel.subdivide(mesh, name=name)  # type: ignore[arg-type]
        return mesh

    rows: list[tuple] = []
    done: list[tuple[str, str, float]] = []  # (which line-up, style, job seconds)
    t0 = time.perf_counter()
    family = {n: fine(m, n) for n, m in cars.prototype_family().items()}
    style = fine(cars.car("rally"), "rally")
    # a second new style (--lineup-only): the steady state, a warm worker that has the
    # family decoded (lineup.mesh_cache) and a style it has never read
    styles = [("rally", style)] + ([(n, fine(cars.car(n), n)) for n in ("gt", "luxury")]
                                   if lineup_only else [])
    n_v = style.n_vertices  # type: ignore[attr-defined]
    rows.append(("build the family (subdivide)", f"{time.perf_counter() - t0:.2f} s",
                 f"{n_v} vertices, {style.n_faces} faces each"))  # type: ignore[attr-defined]
    worker = start_worker(s, log_path=tmp / f"worker-{label}.log", concurrency=1)  # type: ignore[arg-type]
    try:
        wait_for_workers(s, [worker], timeout=120)  # type: ignore[arg-type]
        with httpx.Client(base_url=base, headers=HEAD, timeout=600) as client:
            ids, sent, t0 = {}, 0, time.perf_counter()
            for name, mesh in [*family.items(), *styles]:
                data = export_mesh(mesh, "ply")  # type: ignore[arg-type]
                sent += len(data)
                r = client.post("/v1/meshes", files={"file": (f"{name}-{label}.ply", data)})
                if r.status_code not in (200, 201):
                    raise SystemExit(f"upload {name}: {r.status_code} {r.text[:300]}")
                ids[name] = r.json()["id"]
            rows.append((f"upload {len(ids)} meshes (PLY)", f"{time.perf_counter() - t0:.2f} s",
                         f"{sent / 2**20:.0f} MiB in all"))
            set_name = f"fam-{label.replace('.', '_')}-{uuid.uuid4().hex[:6]}"
            pjob, dt = _job(client, "/v1/prototype-sets",
                            {"name": set_name, "meshes": [ids[n] for n in family]})
            rows.append(("prototype set (bases once)", f"{dt:.2f} s",
                         f"submit -> succeeded; {_estimated(pjob)}"))
            if lineup_only:  # what a user does next: a line-up on the worker of the set
                done.append(("first after the set, same worker", "luxury", _lineup_row(
                    client, rows, ids["luxury"], set_name, None,
                    ", first after the set, same worker", "luxury")))
                # the first line-up on a worker that has read nothing yet
                stop_worker(worker, timeout=30)
                worker = start_worker(s, log_path=tmp / f"worker-{label}.log",  # type: ignore[arg-type]
                                      concurrency=1)
                wait_for_workers(s, [worker], timeout=120)  # type: ignore[arg-type]
            runs = [("rally", None, "")]
            if lineup_only:
                runs = [("rally", None, ", cold worker (restarted after the set)"),
                        ("gt", None, ", warm worker, another new style"),
                        ("rally", {"style_gain": 1.1}, ", warm worker, same style, other gain")]
            for sname, weights, label_note in runs:
                done.append((label_note.strip(", ") or "line-up", sname, _lineup_row(
                    client, rows, ids[sname], set_name, weights, label_note, sname)))
            if lineup_only:
                for k, line in enumerate(_stage_lines(tmp / f"worker-{label}.log")):
                    rows.append((f"worker's stages, line-up {k + 1}", "-", line))
                raise _LineupOnly
            _, dt = _job(client, f"/v1/meshes/{ids['rally']}/basis", {"k": 3000})
            rows.append(("style basis k=3000 for the preview (once)", f"{dt:.2f} s",
                         "on the coarse level"))
            first = family and next(iter(family))
            for move in ("band", "gain"):
                c_ms, s_ms = _previews(client, ids[first], ids["rally"], previews, move)
                rows.append((f"preview, {move} move (median of {previews})",
                             f"{statistics.median(c_ms):.1f} ms",
                             f"server {statistics.median(s_ms):.1f} ms, "
                             f"p90 client {sorted(c_ms)[int(0.9 * (len(c_ms) - 1))]:.1f} ms"))
    except _LineupOnly:
        pass
    finally:
        rows.append(("peak RSS, worker (main + pool child)",
                     f"{_hwm_bytes(_group_pids(worker.pid)) / 2**30:.2f} GB", ""))
        stop_worker(worker, timeout=30)
    # baseline: the same line-up by the library in this process, from a fresh cache
    from lineup.spectral.cache import BasisCache
    from lineup.store import LocalStore

    cache = BasisCache(LocalStore(tmp / f"lib-{label}"))
    from lineup.spectral.lineup import prepare_prototypes

    prepare_prototypes(family, cache=cache)
    lib: dict[str, float] = {}
    for sname, smesh in styles:  # each style's own: their filters differ in cost
        t0 = time.perf_counter()
        members = style_lineup(smesh, family, cache=cache)
        lib[sname] = time.perf_counter() - t0
        info = members[0].extras or {}
        note = ", ".join(f"{k} {info[k]}" for k in ("route", "filter", "degree",
                                                    "error_estimate") if k in info)
        rows.append((f"baseline: {sname}'s line-up, library, in process",
                     f"{lib[sname]:.2f} s", f"prepared prototypes, fresh style; {note}"))
    for what, sname, dt in done:
        rows.append((f"job / library, {what}", f"{dt / lib[sname]:.2f}",
                     f"{sname}: {dt:.2f} s / {lib[sname]:.2f} s"))
    rows.append(_cli_baseline(family, style, tmp / f"cli-{label}"))
    return rows


def _cli_baseline(family: dict, style: object, work: Path) -> tuple:
    """The same line-up as a library user gets it as a file: ``lineup lineup STYLE
    PROTOS -o out.glb`` in a fresh process (reading the six PLY files, the line-up on
    the prototypes' cached bases, the GLB), after one run with another style has
    prepared the cache."""
    from lineup import cars
    from lineup.meshio import export_mesh
    from lineup.spectral import multilevel

    work.mkdir(parents=True, exist_ok=True)
    protos = []
    for name, mesh in family.items():
        protos.append(str(work / f"{name}.ply"))
        Path(protos[-1]).write_bytes(export_mesh(mesh, "ply"))
    other = cars.car("gt")
    while other.n_vertices < style.n_vertices:  # type: ignore[attr-defined]
        other = multilevel.subdivide(other, name="gt")
    (work / "gt.ply").write_bytes(export_mesh(other, "ply"))
    (work / "style.ply").write_bytes(export_mesh(style, "ply"))  # type: ignore[arg-type]
    exe = Path(sys.executable).with_name("lineup")
    cmd = [str(exe), "lineup", "STYLE", *protos, "-o", str(work / "out.glb"),
           "--cache", str(work / "cache"), "-q"]
    subprocess.run([*cmd[:2], str(work / "gt.ply"), *cmd[3:]], check=True)
    t0 = time.perf_counter()
    subprocess.run([*cmd[:2], str(work / "style.ply"), *cmd[3:]], check=True)
    dt = time.perf_counter() - t0
    return ("baseline: the same line-up, `lineup lineup` CLI, fresh process", f"{dt:.2f} s",
            f"reads the 6 PLYs, prepared cache, writes the GLB "
            f"({(work / 'out.glb').stat().st_size / 2**20:.0f} MiB)")


class _LineupOnly(Exception):  # noqa: N818 - control flow of --lineup-only, not an error
    """The end of the steps of ``--lineup-only``."""


def _one_size(label: str, args: argparse.Namespace) -> list[tuple]:
    """A fresh API, store and namespace per size: no size reuses another's cached bases
    (the subdivided families share their 6k base level)."""
    from jobs.config import Settings, env_for_subprocess
    from jobs.runtime import get_job_store

    tmp = Path(tempfile.mkdtemp(prefix=f"lineup-scale-service-{label}-"))
    s = Settings(_env_file=None, redis_url=args.redis, cache_dir=tmp / "store",  # type: ignore[call-arg]
                 namespace=f"lineup-bench-{uuid.uuid4().hex[:8]}", api_keys=f"{KEY}=bench",
                 register_builtin=False,
                 log_level="INFO" if args.lineup_only else "WARNING")
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    api = subprocess.Popen(  # noqa: S603
        [sys.executable, "-m", "uvicorn", "--factory", "service.main:create_app", "--host",
         "127.0.0.1", "--port", str(port), "--log-level", "warning", "--no-access-log"],
        env=env_for_subprocess(s), cwd=tmp, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        _wait_up(f"{base}/healthz", api)
        with httpx.Client(base_url=base) as c:
            c.get("/healthz")
            t0 = time.perf_counter()
            for _ in range(50):
                c.get("/healthz")
            healthz_ms = (time.perf_counter() - t0) * 1000.0 / 50
        rows = run_size(label, base, s, tmp, args.previews, args.lineup_only)
        rows.append(("peak RSS, API process", f"{_hwm_bytes([api.pid]) / 2**30:.2f} GB", ""))
        rows.append(("baseline: GET /healthz", f"{healthz_ms:.1f} ms", "mean of 50, keep-alive"))
        return rows
    finally:
        api.terminate()
        api.wait(20)
        get_job_store(s).purge_namespace()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/0")
    ap.add_argument("--sizes", default="100k,400k,1.6M", help=f"of {', '.join(LEVELS)}")
    ap.add_argument("--previews", type=int, default=11)
    ap.add_argument("--lineup-only", action="store_true",
                    help="stop after the line-up (twice) and its download; worker stages")
    args = ap.parse_args(argv)

    for label in args.sizes.split(","):
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
        rows = _one_size(label.strip(), args)
        print(f"\n**{label}** through the service — load average {load} "
              f"({os.cpu_count()} cores)\n")
        print("| step | time / size | notes |")
        print("|---|---:|---|")
        for what, val, note in rows:
            print(f"| {what} | {val} | {note} |")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
