"""Run ``usd-core``'s compliance checker (``pxr.UsdUtils.ComplianceChecker``) on a file.

The usd-core wheels ship no ``usdShaders`` resources (``shaderDefs.usda``;
PixarAnimationStudios/OpenUSD#3983), so Sdr knows no ``UsdPreviewSurface`` and the
checker's ShaderPropertyTypeConformanceChecker raises on every shader. That one rule is
then run in a guard and its "has invalid shader node" failures are reported apart
(``shader_rule_blind``); every other rule -- ARKit's included for a .usdz -- must pass.
Where Sdr does know the shaders, nothing is excused.
"""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path
from typing import Any

import pytest


def sdr_knows_preview_surface() -> bool:
    from pxr import Sdr, Tf

    try:
        return Sdr.Registry().GetShaderNodeByIdentifier("UsdPreviewSurface") is not None
    except Tf.ErrorException:
        return False


def check_usd(data: bytes, suffix: str) -> dict[str, Any]:
    """``{errors, failed, warnings, shader_rule_blind}`` of the compliance checker."""
    pxr = pytest.importorskip("pxr")
    from pxr import Tf

    if not hasattr(pxr.UsdUtils, "ComplianceChecker"):  # removed in usd-core 26
        pytest.skip("this usd-core has no UsdUtils.ComplianceChecker (the usd extra pins <26)")
    blind = not sdr_knows_preview_surface()
    checker = pxr.UsdUtils.ComplianceChecker(arkit=suffix == ".usdz")
    for rule in checker._rules:
        if blind and type(rule).__name__ == "ShaderPropertyTypeConformanceChecker":
            check = rule.CheckPrim

            def guarded(prim: Any, check: Any = check) -> None:
                with contextlib.suppress(Tf.ErrorException):
                    check(prim)

            rule.CheckPrim = guarded
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"scene{suffix}"
        path.write_bytes(data)
        checker.CheckCompliance(str(path))
    failed = list(checker.GetFailedChecks())
    excused = [f for f in failed if blind and "ShaderPropertyTypeConformanceChecker" in f
               and "has invalid shader node" in f]
    return {"errors": list(checker.GetErrors()), "warnings": list(checker.GetWarnings()),
            "failed": [f for f in failed if f not in excused], "shader_rule_blind": excused}


def assert_compliant(data: bytes, suffix: str) -> dict[str, Any]:
    report = check_usd(data, suffix)
    assert report["errors"] == [] and report["failed"] == [], report
    return report
