"""Our commands as real processes in tests: a clean environment, the first HTTP answer,
a stop that waits."""

from __future__ import annotations

import os
import signal
import subprocess

import httpx

from tests.waiting import wait_until


def clean_env(**extra: str) -> dict[str, str]:
    """This environment without any ``LINEUP_*`` setting, plus ``extra``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("LINEUP_")}
    env.update(extra)
    return env


def wait_http(url: str, proc: subprocess.Popen, timeout: float = 60.0) -> httpx.Response:
    """The first answer of ``url``; fails at once if ``proc`` exits first."""

    def answer() -> httpx.Response:
        if proc.poll() is not None:
            raise AssertionError(f"process exited with {proc.returncode}")
        return httpx.get(url, timeout=2)

    return wait_until(answer, timeout, interval=0.2, message=f"{url} to answer",
                      ignore=(httpx.HTTPError,))


def stop_process(proc: subprocess.Popen) -> None:
    """SIGINT (what Ctrl-C sends), then a kill after 30 s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
