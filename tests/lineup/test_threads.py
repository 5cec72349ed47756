"""The thread policy (lineup.threads): cgroup quotas, affinity, the division, applying it."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lineup import threads as th

CGROUP = Path(__file__).parent / "data" / "cgroup"


def _fixture(name: str) -> tuple[Path, str]:
    base = CGROUP / name
    return base / "sys/fs/cgroup", (base / "proc-self-cgroup").read_text()


def test_parse_cpu_max() -> None:
    assert th.parse_cpu_max("200000 100000\n") == 2.0
    assert th.parse_cpu_max("50000 100000") == 0.5
    assert th.parse_cpu_max("max 100000") is None
    assert th.parse_cpu_max("max") is None
    assert th.parse_cpu_max("") is None
    assert th.parse_cpu_max("garbage") is None


def test_parse_cfs_quota() -> None:
    assert th.parse_cfs_quota("300000\n", "100000\n") == 3.0
    assert th.parse_cfs_quota("-1", "100000") is None
    assert th.parse_cfs_quota("x", "100000") is None


def test_cgroup_v2_fixture_own_quota_wins_over_unlimited_parent() -> None:
    root, proc = _fixture("v2")
    assert th.cgroup_cpu_limit(root, proc) == pytest.approx(1.5)


def test_cgroup_v2_max_is_no_limit() -> None:
    root, proc = _fixture("v2-max")
    assert th.cgroup_cpu_limit(root, proc) is None


def test_cgroup_v1_fixture() -> None:
    root, proc = _fixture("v1")
    assert th.cgroup_cpu_limit(root, proc) == pytest.approx(3.0)


def test_no_cgroup_files_is_no_limit(tmp_path: Path) -> None:
    assert th.cgroup_cpu_limit(tmp_path, "0::/\n") is None
    assert th.cgroup_cpu_limit(tmp_path, "") is None


def test_affinity_is_the_mask() -> None:
    assert th.affinity_cores() == len(os.sched_getaffinity(0))


@pytest.mark.skipif(not hasattr(os, "sched_setaffinity"), reason="Linux only")
def test_affinity_of_a_restricted_child() -> None:
    cpu = sorted(os.sched_getaffinity(0))[0]
    code = (f"import os; os.sched_setaffinity(0, {{{cpu}}}); from lineup import threads; "
            "print(threads.plan_threads(1, quota=None).cores)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={**os.environ, "LINEUP_THREADS": ""})
    assert out.stdout.strip() == "1"


def test_usable_cores_quota_rounds_down() -> None:
    assert th.usable_cores(8, None) == 8
    assert th.usable_cores(8, 1.5) == 1
    assert th.usable_cores(8, 0.5) == 1
    assert th.usable_cores(2, 4.0) == 2
    assert th.usable_cores(16, 2.0) == 2


@pytest.mark.parametrize(("cores", "jobs", "expected"), [
    (1, 1, 1), (2, 1, 1), (2, 2, 1), (4, 1, 3), (4, 2, 1), (4, 3, 1),
    (8, 1, 8), (8, 2, 4), (8, 3, 2), (16, 4, 4), (16, 32, 1),
])
def test_division_rule(cores: int, jobs: int, expected: int) -> None:
    assert th.threads_per_job(cores, jobs) == expected
    assert expected * min(jobs, cores) <= cores  # never more threads than cores


def test_plan_override_is_capped_at_the_cores() -> None:
    env: dict[str, str] = {}
    p = th.plan_threads(1, affinity=8, quota=None, environ=env)
    assert (p.threads, p.source) == (8, "policy")
    p = th.plan_threads(1, affinity=8, quota=2.0, environ=env)
    assert (p.cores, p.threads) == (2, 1)
    p = th.plan_threads(1, affinity=8, quota=None, environ={"LINEUP_THREADS": "3"})
    assert (p.threads, p.source) == (3, "override")
    p = th.plan_threads(1, affinity=2, quota=None, environ={"LINEUP_THREADS": "16"})
    assert p.threads == 2
    p = th.plan_threads(4, affinity=8, quota=None, override=1, environ={"LINEUP_THREADS": "3"})
    assert (p.threads, p.source) == (1, "override")
    assert th.plan_threads(1, affinity=8, quota=None,
                           environ={"LINEUP_THREADS": "auto"}).source == "policy"
    with pytest.raises(ValueError, match="LINEUP_THREADS"):
        th.plan_threads(1, affinity=8, quota=None, environ={"LINEUP_THREADS": "many"})


def test_apply_sets_env_and_threadpoolctl_reports_the_limit(monkeypatch: pytest.MonkeyPatch
                                                            ) -> None:
    import numpy as np  # noqa: F401  (OpenBLAS loaded)
    from threadpoolctl import threadpool_info

    for name in (*th.THREAD_ENV_VARS, "LINEUP_THREADS"):
        monkeypatch.delenv(name, raising=False)
    before = th.current_policy()
    try:
        p = th.apply_thread_policy(1, override=1)
        assert p.threads == 1
        assert all(os.environ[n] == "1" for n in th.THREAD_ENV_VARS)
        pools = threadpool_info()
        assert pools and all(i["num_threads"] == 1 for i in pools)
        assert any(i["user_api"] == "blas" for i in pools)
        assert th.current_policy() is p
        d = th.describe()
        assert d["set"] and d["threads"] == 1 and d["source"] == "override"
        assert all(x["num_threads"] == 1 for x in d["pools"])
    finally:
        if th._LIMITER is not None:
            th._LIMITER.restore_original_limits()
        th._CURRENT = before


def test_apply_does_not_import_torch() -> None:
    code = ("import sys; from lineup.threads import apply_thread_policy; "
            "p = apply_thread_policy(2); print('torch' in sys.modules, p.applied['torch'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "None"]


def test_doctor_reports_the_policy_and_a_worker_of_two(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    import json

    from lineup.cli import main

    before = th.current_policy()
    try:
        assert main(["doctor", "--json", "--jobs", "2"]) == 0
        data = json.loads(capsys.readouterr().out)
        t = data["threads"]
        assert t["set"] is True and t["threads"] <= t["cores"]
        assert t["with_jobs"]["jobs_at_once"] == 2
        if t["source"] == "policy":
            assert t["with_jobs"]["threads"] == th.threads_per_job(t["cores"], 2)
        assert main(["doctor"]) == 0
        assert "threads per job" in capsys.readouterr().out
    finally:
        if th._LIMITER is not None:
            th._LIMITER.restore_original_limits()
        th._CURRENT = before


def test_two_cores_concurrency_two_is_one_thread_each() -> None:
    p = th.plan_threads(2, affinity=2, quota=None, environ={})
    assert (p.cores, p.jobs_at_once, p.threads) == (2, 2, 1)
    p = th.plan_threads(2, affinity=16, quota=2.0, environ={})  # the quota binds
    assert (p.cores, p.threads) == (2, 1)


def test_torch_follows_the_policy_applied_before_it_was_imported() -> None:
    code = ("from lineup.threads import apply_thread_policy, torch_follows_policy; "
            "apply_thread_policy(1, override=1); import torch; "
            "t = torch_follows_policy(); print(t['intra_op'], t['inter_op'], "
            "torch.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["1", "1", "1"]
