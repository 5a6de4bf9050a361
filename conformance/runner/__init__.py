"""Running the suite: every (scene, renderer) pair -> a verdict, streamed to results.jsonl.

- :mod:`~conformance.runner.record`: the result record and the results-file reader;
- :mod:`~conformance.runner.worker`: a renderer in its own child process;
- :mod:`~conformance.runner.loop`: the run loop (references, pairs, results, run.json);
- :mod:`~conformance.runner.executors`: pairs on a dask.distributed executor;
- :mod:`~conformance.runner.progress`: the progress line.

Judging a frame is :mod:`conformance.judging.judge`.
"""

from conformance.judging.judge import check_frame, judge, reference
from conformance.runner.executors import ExecutorError, open_executor, release_workers, remote_pair
from conformance.runner.loop import (
    OutputLocked,
    ResumeError,
    git_commit,
    locked,
    run,
    run_config,
    run_metadata,
    run_pair,
    safe_name,
    save_frame,
    scene_hash,
    worker_info,
)
from conformance.runner.record import VERDICTS, Result, Verdict, exit_failing, load_results
from conformance.runner.worker import DEFAULT_TIMEOUT_S, STARTUP_TIMEOUT_S, Worker

__all__ = ["DEFAULT_TIMEOUT_S", "STARTUP_TIMEOUT_S", "VERDICTS", "ExecutorError", "OutputLocked",
           "Result", "ResumeError", "Verdict", "Worker", "check_frame", "exit_failing", "git_commit", "judge",
           "load_results", "locked", "open_executor", "reference", "release_workers", "remote_pair", "run",
           "run_config", "run_metadata", "run_pair", "safe_name", "save_frame", "scene_hash", "worker_info"]
