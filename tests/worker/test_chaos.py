"""The bounded chaos test: ``bench/reliability.py --quick`` as the suite runs it.

Its own ``redis-server`` on a free port with AOF, two real workers and the real API,
production timings: jobs run while workers are SIGKILLed (and replaced) and Redis is
``kill -9``-ed and restarted. Nothing may be lost, stuck or completed twice; every
killed job runs again; the API answers nothing 5xx but 503 and drops no keep-alive
connection. (Stopping ``lineup serve`` mid-job: tests/lineup_server/test_embedded.py;
the bench's webhook and fairness cases have their own tests, tests/jobs/test_webhook_fairness.py
and tests/worker/test_fair_scheduling.py, so ``--chaos-only`` leaves them out here.)
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.integration, pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[2]


def test_nothing_is_lost_or_stuck_under_worker_and_redis_kills(tmp_path: Path) -> None:
    out = tmp_path / "reliability.json"
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "reliability.py"), "--quick", "--chaos-only",
         "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=600, check=False,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    r = json.loads(out.read_text())
    print("\n" + proc.stdout)
    assert r["worker_kills"] >= 1 and r["redis_kills"] == 1
    assert (r["succeeded"], r["failed"], r["stuck"], r["missing"]) == (r["jobs"], 0, 0, 0), r
    assert r["not_redelivered"] == 0 and len(r["redelivery_s"]) >= 1
    assert r["duplicate_completions"] == 0
    assert r["jobs_with_more_than_one_result_file"] == 0
    assert r["http_5xx_not_503"] == 0 and r["http_dropped_connections"] == 0, r
    assert r["http_requests"] > 100
    # hostile uploads: 4xx (or 201 for the big, valid OBJ and the 300-instance GLB), API
    # memory within the bound 4 x size + 200 MB -- the 1.82 M-vertex instanced scene too
    # (issue 20: parsed *and finished* in the capped child, the API holds its record
    # only), and a stylization of that scene is refused at submit, not in a worker
    for u in r["uploads"]:
        assert 200 <= u["status"] < 500 and u["within"], u
        if u["case"] == "300-node instancing GLB":
            assert u["status"] == 201 and "stylization 413 job-too-large" in u["code"], u
