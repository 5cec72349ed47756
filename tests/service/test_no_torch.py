"""The API process validates every job kind, stylization included, without torch.

In a fresh interpreter (this test process has torch loaded by other tests): create
the app, build its OpenAPI document and validate neural and cubic stylization bodies
and their job params; ``torch`` must never enter ``sys.modules``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

SCRIPT = """
import sys
from jobs.config import Settings
from jobs.contract import StylizationParams
from service.main import create_app
from service.models import StylizationCreate

app = create_app(Settings(_env_file=None, api_keys="", api_keys_file=None,
                          register_builtin=False, store_url="memory://lineup-no-torch",
                          json_logs=True, log_level="ERROR"))
assert "StylizeParams" in app.openapi()["components"]["schemas"]
neural = StylizationCreate.model_validate(
    {"content": "m_1", "style": "cube", "overrides": {"preset": "paper", "target_faces": 500}})
cubic = StylizationCreate.model_validate(
    {"content": "m_1", "style": "cube", "method": "cubic", "overrides": {"cubeness": 0.4}})
for body in (neural, cubic):
    params = StylizationParams.of("cube", body.method, {"a": "m_1"}, body.overrides)
    StylizationParams.model_validate(params.model_dump(mode="json")).settings()
loaded = sorted(m for m in sys.modules if m == "torch" or m.startswith("torch."))
print("torch modules:", loaded)
sys.exit(1 if loaded else 0)
"""


def test_validating_a_stylization_does_not_import_torch() -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])}
    got = subprocess.run([sys.executable, "-c", SCRIPT], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert got.returncode == 0, got.stdout + got.stderr
