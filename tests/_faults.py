"""Stand-ins for ``gcpgp_opt.benchmark.runner.run_task`` that end the worker process running them, for the lost-worker
tests in ``test_hostile_inputs.py``.

They are pickled by reference, so a ``--workers`` pool process or a Dask worker imports this small module (not the
test module). Bind the leading arguments with :func:`functools.partial`; ``protected_pid`` is the test process,
which they refuse to kill.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from gcpgp_opt.benchmark.runner import ScenarioResult, ScenarioTask, run_task


def _end_this_process(protected_pid: int, signum: int) -> None:
    if os.getpid() == protected_pid:
        raise RuntimeError("a fault-injecting task ran in the test process")
    os.kill(os.getpid(), signum)
    time.sleep(60)  # the signal ends the process meanwhile


def die(protected_pid: int, signum: int, task: ScenarioTask) -> list[ScenarioResult]:
    """Every attempt ends its worker with ``signum``."""
    _end_this_process(protected_pid, signum)
    return run_task(task)


def die_once(protected_pid: int, signum: int, marks: str, index: int, task: ScenarioTask) -> list[ScenarioResult]:
    """The first attempt at scenario ``index`` ends its worker with ``signum`` (a file in ``marks`` remembers it);
    every other attempt runs the scenario."""
    mark = Path(marks) / f"attempted-{task.index}"
    if task.index == index and not mark.exists():
        mark.touch()
        _end_this_process(protected_pid, signum)
    return run_task(task)
