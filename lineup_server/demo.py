"""The README demo: a real client run against a running service.

``lineup serve --demo [DIR]`` starts the embedded stack and then, from a thread, plays a
designer's first session through the public API with :class:`lineup_client.LineupClient`:
upload a built-in style car, ask for its line-up over the built-in prototype family,
follow the job's progress, download the line-up GLB (and each member) into ``DIR``.
The service keeps running afterwards (``--exit-after-demo`` stops it, for scripts).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import httpx

from lineup.cars import style_cars
from lineup.meshio import export_mesh
from lineup_client import LineupClient

DEMO_STYLE = "gt"


def wait_until_up(base_url: str, timeout: float = 60.0) -> None:
    """Poll ``/healthz`` until the API answers (uvicorn starts in another thread)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(f"{base_url}/healthz", timeout=2.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError(f"the API at {base_url} did not come up in {timeout:.0f} s")
        time.sleep(0.2)


def run_demo(
    base_url: str, api_key: str, out_dir: Path, *, say: Callable[[str], None] = print
) -> Path:
    """Upload a style car, build its line-up on the built-in family, download the GLB.

    Returns the path of the line-up GLB.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wait_until_up(base_url)
    style = style_cars()[DEMO_STYLE]
    with LineupClient(base_url, api_key, timeout=60.0) as client:
        mesh = client.upload_mesh(export_mesh(style, "obj"), filename=f"{DEMO_STYLE}.obj",
                                  name=f"style-{DEMO_STYLE}")
        say(f"demo: uploaded style car '{DEMO_STYLE}' as mesh {mesh['id']} "
            f"({mesh['n_vertices']} vertices, topology {mesh['topology_id']})")
        job = client.create_lineup(mesh["id"], prototype_set="builtin")
        say(f"demo: line-up job {job['id']} queued; following its progress "
            "(the first run also computes the built-in prototypes' bases once)")
        job = client.wait(job, progress=True, timeout=1800)
        glb = client.download_result(job)
        path = out_dir / "lineup.glb"
        path.write_bytes(glb)
        for name in job.get("result", {}).get("members", {}):
            (out_dir / f"{name}.glb").write_bytes(client.download_result(job, member=name))
        say(f"demo: wrote {path} ({len(glb) // 1024} KiB, "
            f"{len(job.get('result', {}).get('members', {}))} members) — open it in any glTF "
            f"viewer, or look at it in the studio")
    return path
