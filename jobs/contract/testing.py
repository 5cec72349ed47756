"""The test-only ``sleep`` kind: a contract only a test deployment registers.

It exists where ``enable_test_tasks`` is set (:func:`jobs.contract.job_kinds`): never
in :data:`jobs.contract.JobKind`, the public schema or ``openapi/openapi.json``.
"""

from __future__ import annotations

from typing import Literal

from pydantic import ConfigDict, Field

from jobs.contract.base import ContractModel


class SleepParams(ContractModel):
    """Sleeps in steps; can crash or fail on demand (the queue's reliability tests).

    Extra keys are allowed and ignored: tests vary them to get distinct cache keys.
    """

    model_config = ConfigDict(extra="allow")

    seconds: float = Field(1.0, ge=0, description="Total time asleep.")
    crash: bool = Field(False, description="SIGKILL its own process: a poison job.")
    fail: Literal["input", "internal"] | None = Field(None, description="Fail this way.")
    ignore_soft_limit: bool = Field(False, description="Swallow the soft time limit.")
    block: bool = Field(False, description="One uninterruptible sleep, no progress reports.")
    hold_gil: int | None = Field(
        None, ge=0, description="Compute 7 ** hold_gil: holds the GIL that long.")


class SleepResult(ContractModel):
    slept: float
    pid: int
    json_key: str = Field(alias="json", description="Store key of the params as JSON.")


#: ``kind -> params`` of the test kinds, registered by ``enable_test_tasks``
TEST_PARAMS_OF_KIND: dict[str, type[ContractModel]] = {"sleep": SleepParams}
