"""End-to-end test of Lineup Studio: headless Chromium against the real service.

Starts the real API (``uvicorn --factory service.main:create_app`` on a free port) and a
real Celery worker (``celery -A worker.celery_app worker``) on the real Redis
(``tests.queue_fixtures.REDIS_URL``), under a unique ``LINEUP_NAMESPACE`` so nothing is
shared with other runs, then runs ``tests/studio/e2e.mjs`` (playwright-core driving
Debian's ``/usr/bin/chromium``): sign in, upload a built-in style car as OBJ, start a
line-up, see five labelled members in the three.js scene graph, move a slider and see
the preview rewrite the vertex buffer in place, toggle the heat-map, download the
line-up GLB; keyboard only on that path, no console errors, screenshots at 1280x800 and 390x844.

The screenshots go to a temporary folder (``LINEUP_SCREENSHOT_DIR`` when set), so a test
run leaves the tree as it was; ``scripts/refresh_screenshots.sh`` runs this test with
that variable set and copies them into ``docs/img/``.

Here the downloaded GLB is checked independently of the browser: it passes the Khronos
validator (when installed) and its JSON names the five member nodes the page showed.

Skips with the reason when Chromium, node or ``node_modules`` (three, playwright-core)
is missing, or Redis is not reachable; CI installs all of them.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

import pytest

from lineup_server.embedded import free_port
from tests.queue_fixtures import REDIS_URL
from tests.waiting import wait_until

REPO = Path(__file__).resolve().parents[2]
NODE_MODULES = REPO / "node_modules"
CHROMIUM = Path("/usr/bin/chromium")
SCRIPT = Path(__file__).with_name("e2e.mjs")
API_KEY = "studio-e2e-key-0123456789"
#: modes of the prototype bases in this test (the sliders then reach 30, the paper's 100
#: needs ~10x the eigensolver time, see below)
BASIS_K = 30

pytestmark = [pytest.mark.browser, pytest.mark.integration, pytest.mark.slow]


def _missing() -> str | None:
    if not CHROMIUM.exists():
        return f"{CHROMIUM} is missing: apt-get install -y chromium chromium-driver"
    if shutil.which("node") is None:
        return "node is not installed"
    for pkg in ("three", "playwright-core"):
        if not (NODE_MODULES / pkg / "package.json").is_file():
            return f"{NODE_MODULES / pkg} is missing: run `npm ci` in {REPO}"
    return None


def _spawn(args: list[str], env: dict[str, str], out: IO[bytes]) -> subprocess.Popen:
    """``python -m <args>`` from the repository root, stdout and stderr into ``out``."""
    return subprocess.Popen(
        [sys.executable, "-m", *args], cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT
    )


def _png_size(path: Path) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk (bytes 16-24)."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", head[16:24])


def _glb_json(data: bytes) -> dict:
    """The JSON chunk of a GLB, read by hand (header, then chunk 0 = JSON)."""
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    chunk_len, chunk_type = struct.unpack_from("<II", data, 12)
    assert chunk_type == 0x4E4F534A
    return json.loads(data[20 : 20 + chunk_len])


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)


@pytest.fixture()
def live_service(redis_up: None, tmp_path: Path) -> Iterator[dict]:
    """The real API + one real worker on a private namespace; yields url, env, log paths."""
    reason = _missing()
    if reason:
        pytest.skip(reason)
    import redis

    namespace = f"studio-e2e-{uuid.uuid4().hex[:10]}"
    data = tmp_path / "data"
    data.mkdir()
    env = dict(os.environ)
    env.update(
        LINEUP_NAMESPACE=namespace,
        LINEUP_REDIS_URL=REDIS_URL,
        LINEUP_API_KEYS=f"{API_KEY}=studio-tenant",
        LINEUP_CACHE_DIR=str(data),
        LINEUP_STORE_URL=str(data / "store"),
        LINEUP_JSON_LOGS="false",
        LINEUP_LOG_LEVEL="WARNING",
        # The flow is the same with any k; 30 modes keep the six eigensolves (five
        # prototypes, one style car) to seconds on a busy 2-core box. Measured here under
        # load, one car: k = 20 / 40 / 100 -> 0.7 / 3.4 / 33 s (shift-invert eigsh).
        LINEUP_PROTOTYPE_BASIS_K=str(BASIS_K),
        PYTHONPATH=str(REPO) + os.pathsep + env.get("PYTHONPATH", ""),
    )
    port = free_port()
    logs = {"api": tmp_path / "api.log", "worker": tmp_path / "worker.log"}
    outs = {k: p.open("wb") for k, p in logs.items()}
    queues = f"{namespace}.spectral,{namespace}.neural"
    worker = _spawn(
        [
            "celery",
            "-A",
            "worker.celery_app",
            "worker",
            "-Q",
            queues,
            "-c",
            "1",
            "--pool",
            "prefork",
            "-n",
            f"{namespace}@%h",
            "--without-gossip",
            "--without-mingle",
            "--without-heartbeat",
            "-l",
            "WARNING",
        ],
        env,
        outs["worker"],
    )
    api = _spawn(
        [
            "uvicorn",
            "--factory",
            "service.main:create_app",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        env,
        outs["api"],
    )
    r = redis.Redis.from_url(REDIS_URL)
    base = f"http://127.0.0.1:{port}"
    try:
        import httpx

        up = {"api": False, "worker": False}

        def both_up() -> bool:
            for name, proc in (("api", api), ("worker", worker)):
                if proc.poll() is not None:
                    pytest.fail(f"{name} exited early:\n{logs[name].read_text()[-3000:]}")
            if not up["api"]:
                try:
                    up["api"] = httpx.get(f"{base}/healthz", timeout=1.0).status_code == 200
                except httpx.HTTPError:
                    up["api"] = False
            if not up["worker"]:
                up["worker"] = any(True for _ in r.scan_iter(f"{namespace}:worker:*", count=100))
            return up["api"] and up["worker"]

        def not_up() -> str:
            return "the API and the worker to come up: " + "\n".join(
                f"the {k} did not:\n{logs[k].read_text()[-3000:]}"
                for k, ok in up.items() if not ok)

        wait_until(both_up, 40, interval=0.2, message=not_up)
        page = httpx.get(f"{base}/studio/", timeout=5.0)
        assert page.status_code == 200 and "importmap" in page.text, (
            "create_app() does not mount the studio (service.studio_mount.mount_studio)"
        )
        yield {"url": f"{base}/studio/", "base": base, "env": env, "logs": logs}
    finally:
        _stop(api)
        _stop(worker)
        for f in outs.values():
            f.close()
        for key in r.scan_iter(f"{namespace}:*", count=1000):
            r.delete(key)
        r.close()



def _script_env(live_service: dict[str, Any], tmp_path: Path, shots: Path,
                **extra: str) -> dict[str, str]:
    """The environment of a browser script: the service's, its URL and key, where the
    screenshots go, a fresh browser working folder, and the script's own ``extra``."""
    work = tmp_path / "browser"
    work.mkdir()
    env = dict(live_service["env"])
    env.update(STUDIO_URL=live_service["url"], STUDIO_API_KEY=API_KEY,
               STUDIO_SHOTS=str(shots), STUDIO_WORK=str(work), **extra)
    return env


def _run_browser_script(
    script: Path, env: dict[str, str], timeout: float, label: str, live_service: dict[str, Any]
) -> dict[str, Any]:
    """Run a node/Chromium script; its last JSON line is the summary, which must say ok
    (else the failure, the page, the script's stderr and the service's logs)."""
    # a machine under heavy load (other test runs) may need longer: the factor stretches
    # the limit, never the checks
    timeout *= float(os.environ.get("STUDIO_TIMEOUT_FACTOR", "1"))
    try:
        proc = subprocess.run(
            ["node", str(script)],
            cwd=REPO,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:  # say which step it got to
        err = exc.stderr.decode() if isinstance(exc.stderr, bytes) else exc.stderr or ""
        pytest.fail(f"{label}: no end within {timeout:.0f} s; its last steps:\n{err[-3000:]}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    summary: dict[str, Any] = json.loads(lines[-1]) if lines else {}
    logs = "\n".join(
        f"--- {k} log ---\n{p.read_text()[-2500:]}" for k, p in live_service["logs"].items()
    )
    assert proc.returncode == 0 and summary.get("ok"), (
        f"{label} failed: {summary.get('error')}\npage: {summary.get('page')}\n"
        f"--- {label} stderr ---\n{proc.stderr[-4000:]}\n{logs}"
    )
    return summary

def test_studio_end_to_end(live_service: dict, tmp_path: Path) -> None:
    # never docs/img/ directly: a test run must not rewrite committed files
    shots = Path(os.environ.get("LINEUP_SCREENSHOT_DIR") or tmp_path / "shots")
    from lineup.cars import style_cars
    from lineup.meshio import save_mesh

    name, car = next(iter(style_cars().items()))
    style = tmp_path / f"style-{name}.obj"
    save_mesh(car, style)
    env = _script_env(live_service, tmp_path, shots, STUDIO_STYLE=str(style),
                      STUDIO_ROUTE=os.environ.get("STUDIO_ROUTE", "exact"),
                      STUDIO_BASIS_K=str(BASIS_K))
    # 96 s measured at load 4-8 with the tuned line-up and reload steps of issue 21
    summary = _run_browser_script(SCRIPT, env, 180, "e2e", live_service)
    assert summary["consoleErrors"] == []
    assert summary["routeField"] == "route"
    # step timings, shown with `pytest -rP` (the job time dominates: bases + line-up)
    print(json.dumps([(st["name"], st["t"]) for st in summary["steps"]]), summary.get("neural"))

    # the downloaded GLB, checked without the browser: five named member nodes, all
    # with the vertex count of the car family
    glb = Path(summary["glb"]).read_bytes()
    doc = _glb_json(glb)
    node_names = sorted(n["name"] for n in doc["nodes"] if "mesh" in n)
    assert node_names == sorted(summary["members"])
    assert len(node_names) == 5
    counts = {
        doc["accessors"][p["attributes"]["POSITION"]]["count"]
        for m in doc["meshes"]
        for p in m["primitives"]
    }
    assert counts == {car.n_vertices}
    # one member on its own: a GLB with one mesh node of that member (the service names
    # it "<member>-<style>") and the family's vertex count
    member = Path(summary["memberGlb"]["path"]).read_bytes()
    mdoc = _glb_json(member)
    (node,) = [n["name"] for n in mdoc["nodes"] if "mesh" in n]
    assert node.startswith(summary["memberGlb"]["name"])
    (prim,) = mdoc["meshes"][0]["primitives"]
    assert mdoc["accessors"][prim["attributes"]["POSITION"]]["count"] == car.n_vertices
    from tests.gltf_validator import assert_valid_glb, validator_missing_reason

    if validator_missing_reason() is None:
        assert_valid_glb(glb)
        assert_valid_glb(member)

    assert summary["preview"]["maxDiff"] > 1e-5
    # the long stylization drew its curve live (>= 3 points before it was canceled), and
    # the short one was computed by this fresh service, not answered from a cache
    assert summary["neural"]["livePoints"] >= 3
    assert summary["neural"]["cached"] is False
    assert _png_size(shots / "studio-lineup.png") == (1280, 800)
    assert _png_size(shots / "studio-mobile.png") == (390, 844)


FIT_SCRIPT = Path(__file__).with_name("fit_e2e.mjs")


def test_studio_fits_a_car_of_another_connectivity(live_service: dict, tmp_path: Path) -> None:
    """Any car in, in the browser: a built-in car re-meshed to another connectivity
    (subdivided, decimated, vertex order shuffled, Z-up, millimetres: lineup.fit.synthetic)
    shows as "will be fitted"; invalid landmarks are refused in the page; a fit with a
    wrong up axis is refused and re-fitted with the axis detected; the Fit button's job
    is shown as the fitted mesh over the original with the job's report; the line-up then
    uses the fitted mesh; a re-fit with another template member keeps the fit in use in
    view while it runs, then gives a new fitted mesh that the next line-up uses; a refused
    re-fit keeps the fit in use; the defaults again give the first (older) fitted mesh,
    which the line-up then uses; a sphere's fit is refused with its report (fit_e2e.mjs)."""
    import trimesh

    from lineup import cars
    from lineup.fit import synthetic
    from lineup.mesh import Mesh
    from lineup.meshio import save_mesh

    case = synthetic.remesh(cars.car("rally"), "subdivide,decimate:0.3,shuffle,zup_mm")
    foreign = tmp_path / "rally-cad.obj"
    save_mesh(case.mesh, foreign)
    s = trimesh.creation.icosphere(3, radius=2.0)
    ball = tmp_path / "ball.obj"
    save_mesh(Mesh(s.vertices, s.faces, "ball"), ball)
    shots = Path(os.environ.get("LINEUP_SCREENSHOT_DIR") or tmp_path / "shots")
    env = _script_env(live_service, tmp_path, shots, STUDIO_FOREIGN=str(foreign),
                      STUDIO_BALL=str(ball), STUDIO_N_FAMILY=str(cars.N_VERTICES))
    summary = _run_browser_script(FIT_SCRIPT, env, 280, "fit e2e", live_service)
    print(json.dumps([(st["name"], st["t"]) for st in summary["steps"]]))
    # known from the construction of the input: Z-up millimetres, rendered as the panel
    # shows them (3 decimals of a percentage)
    report = summary["report"]
    assert report["unit"] == "mm" and report["up_axis"] == "z" and report["passed"]
    assert abs(summary["shown"]["chamfer"] - 100 * report["chamfer"]) <= 5e-4 + 1e-12
    assert _png_size(shots / "studio-fit.png") == (1280, 800)
    assert _png_size(shots / "studio-refit-refused.png") == (1280, 800)


INTERIOR_SCRIPT = Path(__file__).with_name("interior_e2e.mjs")


def _assembly(path: Path) -> dict[str, Any]:
    """A CAD-like GLB assembly written to ``path``: the built-in sedan's shell cut into
    two bodies (front and rear half of its faces, each its own node and material) with an
    engine block (``lineup.meshio.messy.interior_parts``, a box shrunk until it is inside
    the shell) as a third node between them; and what a fit of it must report and the
    studio draw, known from that construction.

    The sedan's every face is seen from outside (tests/lineup/fit/test_outer.py) and the
    engine lies wholly inside the closed shell, so the outer skin sets aside exactly the
    engine's faces: one ``[start, stop)`` range at the engine body's run, in the face
    order the service reads the file in (the same reader: ``lineup.meshio.load_mesh``).
    The bodies wear materials (paint, metal, paint), as a CAD export's do."""
    import trimesh
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    from lineup import cars
    from lineup.meshio import load_mesh, messy

    car = cars.car("sedan")
    engine = messy.interior_parts(car, ("engine",))
    half = car.n_faces // 2

    def node(V: Any, F: Any, material: str, rgba: list[int]) -> trimesh.Trimesh:
        t = trimesh.Trimesh(V, F, process=False)
        t.visual = TextureVisuals(material=PBRMaterial(name=material, baseColorFactor=rgba))
        return t

    scene = trimesh.Scene()
    scene.add_geometry(node(car.vertices, car.faces[:half], "paint", [200, 30, 30, 255]),
                       node_name="shell-front", geom_name="front")
    scene.add_geometry(node(engine.vertices, engine.faces, "metal", [90, 90, 90, 255]),
                       node_name="engine-block", geom_name="block")
    scene.add_geometry(node(car.vertices, car.faces[half:], "paint", [200, 30, 30, 255]),
                       node_name="shell-rear", geom_name="rear")
    path.write_bytes(scene.export(file_type="glb"))

    read = load_mesh(path)
    runs = read.metadata["bodies"]
    assert [r["name"] for r in runs][1] == "engine-block", runs  # the middle of three
    start = sum(r["faces"] for r in runs[:1])
    n = read.n_faces
    assert n == car.n_faces + engine.n_faces
    stop = start + engine.n_faces
    # the groups ghost.js must draw (index units, 3 per triangle): skin, interior, skin
    groups = [[0, 3 * start, 0], [3 * start, 3 * engine.n_faces, 1], [3 * stop, 3 * (n - stop), 0]]
    area = trimesh.Trimesh(car.vertices, car.faces, process=False).area
    area_engine = trimesh.Trimesh(engine.vertices, engine.faces, process=False).area
    lo, hi = car.bounds
    return {
        "faces": n,
        "interiorFaces": engine.n_faces,
        "interiorRanges": [[start, stop]],
        "groups": groups,
        "areaFraction": area_engine / (area + area_engine),
        "interiorBox": [list(map(float, b)) for b in engine.bounds],
        "skinBox": [list(map(float, lo)), list(map(float, hi))],
        "diagonal": float(((hi - lo) ** 2).sum() ** 0.5),
        "bodies": [{"body": r["name"], "faces": r["faces"],
                    "interior_faces": engine.n_faces if r["name"] == "engine-block" else 0}
                   for r in runs],
    }


def test_studio_dims_the_interior_a_fit_set_aside(live_service: dict, tmp_path: Path) -> None:
    """Interior parts set aside, in the browser: a GLB assembly (the sedan's shell in two
    bodies, an engine block between them) is uploaded and fitted with the Fit button; the
    job's report sets aside the engine's faces (one range, known from the construction,
    see :func:`_assembly`); the view's original is drawn with exactly those faces in the
    dimmed group and material of ghost.js (the triangles there are the engine's: their
    box is its box), as many dimmed triangles as the report's interior faces; the panel's
    "Interior set aside" row and the caption say it; "Show the fit" (the fitted mesh's
    record) draws the same (interior_e2e.mjs)."""
    expect = _assembly(tmp_path / "sedan-assembly.glb")
    shots = Path(os.environ.get("LINEUP_SCREENSHOT_DIR") or tmp_path / "shots")
    env = _script_env(live_service, tmp_path, shots,
                      STUDIO_ASSEMBLY=str(tmp_path / "sedan-assembly.glb"),
                      STUDIO_EXPECT=json.dumps(expect))
    summary = _run_browser_script(INTERIOR_SCRIPT, env, 150, "interior e2e", live_service)
    print(json.dumps(summary["steps"]), summary["panel"])
    interior = summary["report"]["interior"]
    assert interior["interior_ranges"] == expect["interiorRanges"]
    assert {b["body"]: b["interior_faces"] for b in interior["bodies"]} == {
        b["body"]: b["interior_faces"] for b in expect["bodies"]}
    assert _png_size(shots / "studio-fit-interior.png") == (1280, 800)
