"""Run the Khronos glTF validator (npm ``gltf-validator``) from Python tests.

The validator is the reference implementation of the glTF 2.0 spec; every GLB the
project writes must pass it with zero errors. It runs under node via
``tests/tools/validate_gltf.mjs``. Tests that need it call :func:`require_validator`,
which skips with a clear reason only when node or ``node_modules`` is missing (CI
installs it with ``npm ci``).

Usage::

    from tests.gltf_validator import validate_glb, assert_valid_glb   # or importlib
    report = validate_glb(glb_bytes)
    assert report["issues"]["numErrors"] == 0
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "tests" / "tools" / "validate_gltf.mjs"
VALIDATOR_DIR = REPO / "node_modules" / "gltf-validator"


def validator_missing_reason() -> str | None:
    """Why the validator cannot run here, or ``None`` when it can."""
    if shutil.which("node") is None:
        return "node is not installed (needed for the Khronos glTF validator)"
    if not VALIDATOR_DIR.is_dir():
        return f"{VALIDATOR_DIR} is missing: run `npm ci` in {REPO}"
    return None


def require_validator() -> None:
    """Skip the calling test when the validator is unavailable (with the reason)."""
    reason = validator_missing_reason()
    if reason is not None:
        pytest.skip(reason)


def validate_files(paths: Sequence[str | Path], timeout: float = 120.0) -> list[dict[str, Any]]:
    """Validate files in one node process; returns the validator's reports in order."""
    if not paths:
        return []
    reason = validator_missing_reason()
    if reason is not None:
        raise RuntimeError(reason)
    proc = subprocess.run(
        ["node", str(SCRIPT), *map(str, paths)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"validator failed (rc={proc.returncode}): {proc.stderr[-2000:]}")
    return json.loads(proc.stdout)


def validate_many(blobs: Sequence[bytes], suffix: str = ".glb") -> list[dict[str, Any]]:
    """Validate several in-memory files with a single node start-up (faster)."""
    with tempfile.TemporaryDirectory(prefix="gltfval-") as tmp:
        paths = []
        for i, blob in enumerate(blobs):
            p = Path(tmp) / f"asset{i}{suffix}"
            p.write_bytes(blob)
            paths.append(p)
        return validate_files(paths)


def validate_glb(data: bytes | str | Path) -> dict[str, Any]:
    """Validate one GLB (bytes or a path) and return the validator's report."""
    if isinstance(data, str | Path):
        return validate_files([data])[0]
    return validate_many([data])[0]


def errors_of(report: dict[str, Any]) -> list[dict[str, Any]]:
    """The error-severity messages (severity 0) of a report."""
    return [m for m in report["issues"]["messages"] if m.get("severity") == 0]


def assert_valid_glb(data: bytes | str | Path, *, allow_warnings: bool = True) -> dict[str, Any]:
    """Assert zero validator errors (and optionally zero warnings); return the report."""
    require_validator()
    report = validate_glb(data)
    issues = report["issues"]
    assert issues["numErrors"] == 0, f"glTF validator errors: {errors_of(report)}"
    if not allow_warnings:
        assert issues["numWarnings"] == 0, f"glTF validator warnings: {issues['messages']}"
    return report
