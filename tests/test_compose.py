"""docker-compose.yml: valid for the compose tool, and wired as the queue needs."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from jobs.config import API_KEYS_EXAMPLE, Settings

REPO = Path(__file__).resolve().parents[1]
COMPOSE = REPO / "docker-compose.yml"


def _compose_cmd() -> list[str] | None:
    if shutil.which("docker"):
        ok = subprocess.run(["docker", "compose", "version"], capture_output=True, timeout=30)
        if ok.returncode == 0:
            return ["docker", "compose"]
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return None


def test_compose_config_passes() -> None:
    cmd = _compose_cmd()
    if cmd is None:
        pytest.skip("neither `docker compose` nor docker-compose is installed")
    # LINEUP_API_KEYS is required (${...:?}): compose refuses without it
    env = {**os.environ, "LINEUP_API_KEYS": API_KEYS_EXAMPLE}
    out = subprocess.run([*cmd, "-f", str(COMPOSE), "config", "-q"], capture_output=True,
                         text=True, timeout=60, cwd=REPO, env=env)
    assert out.returncode == 0, out.stderr


def test_compose_wiring() -> None:
    yaml = pytest.importorskip("yaml")
    doc = yaml.safe_load(COMPOSE.read_text())
    svc = doc["services"]
    assert {"redis", "api", "worker", "minio", "createbucket"} <= set(svc)
    assert "--appendonly" in svc["redis"]["command"]
    assert svc["redis"]["command"][svc["redis"]["command"].index("--appendonly") + 1] == "yes"
    assert svc["worker"]["deploy"]["replicas"] >= 2
    assert svc["worker"]["command"][:2] == ["lineup", "worker"]
    assert svc["api"]["command"][:2] == ["lineup", "api"]
    env = svc["worker"]["environment"]
    assert env == svc["api"]["environment"]  # one configuration for both sides
    assert env["LINEUP_STORE_URL"].startswith("s3://")
    assert env["FSSPEC_S3_ENDPOINT_URL"] == "http://minio:9000"
    assert svc["api"]["depends_on"]["createbucket"]["condition"] == (
        "service_completed_successfully"
    )
    # the environment is a valid Settings (visibility timeout above the time limit ...)
    # ${VAR:-default} as compose resolves it with VAR unset
    # (and ${VAR:?message}, a required one, as given: the documented example)
    fields = {
        k[len("LINEUP_"):].lower(): re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", re.sub(
            r"\$\{LINEUP_API_KEYS:\?[^}]*\}", API_KEYS_EXAMPLE, str(v)))
        for k, v in env.items() if k.startswith("LINEUP_")
    }
    s = Settings(**fields)
    assert s.visibility_timeout > s.task_time_limit
