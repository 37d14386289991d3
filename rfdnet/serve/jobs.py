"""The server's work queue: one worker thread runs the predictions one at a time, in arrival order.

A CPU has one model and a few cores, so a second prediction alongside the first would only slow
both; a request that arrives while one runs waits in the queue, and knows its place in it. Each job
owns a folder under the queue's work folder: the uploaded scan, then the result files. A job's folder
is removed when the job is dropped (an API answer sent, a page's result pushed out by newer ones, the
server stopped), so nothing is left behind.
"""

from __future__ import annotations

import collections
import ctypes
import ctypes.util
import dataclasses
import functools
import gc
import shutil
import threading
import time
import uuid
from pathlib import Path
from typing import Callable

from rfdnet.errors import InputError, first_line

QUEUED, RUNNING, DONE, FAILED = "queued", "running", "done", "error"
STOPPING = "the server is stopping"  # the error of the jobs still waiting when the queue stops


@dataclasses.dataclass
class Job:
    """One prediction. folder: its own folder (the upload, then `result/`); stage: what it does now,
    for the page; document: detections.json once done; error: the one line of a failed job;
    done: set once it has finished (or failed)."""

    id: str
    folder: Path
    run: Callable[["Job"], dict]
    state: str = QUEUED
    stage: str = "waiting for the model"
    submitted: float = dataclasses.field(default_factory=time.monotonic)
    started: float | None = None
    finished: float | None = None
    document: dict | None = None
    error: str | None = None
    kept: bool = True  # a page's job, its files kept once done; an API answer's is dropped when sent
    cancelled: bool = False  # its client went away while it ran: dropped once the model returns
    done: threading.Event = dataclasses.field(default_factory=threading.Event)

    @property
    def result(self) -> Path:
        return self.folder / "result"

    @property
    def seconds(self) -> float:
        """Seconds it has run (or ran), or waited while queued."""
        if self.started is None:
            return time.monotonic() - self.submitted
        return (self.finished or time.monotonic()) - self.started


class QueueFull(Exception):
    """As many jobs wait or run as the queue takes."""


class JobQueue:
    """Jobs run by one worker thread. keep: finished page jobs kept for the page to fetch their
    files; max_pending: jobs that may wait or run at once (each holds its upload on disk)."""

    def __init__(self, root: Path, keep: int = 8, max_pending: int = 16):
        self.root = root
        self.keep = keep
        self.max_pending = max_pending
        self._jobs: dict[str, Job] = {}
        self._waiting: collections.deque[Job] = collections.deque()
        self._finished: collections.deque[str] = collections.deque()
        self._lock = threading.Condition()
        self._stopping = False
        self._worker = threading.Thread(target=self._work, name="rfdnet-predict", daemon=True)
        self._worker.start()

    def new_folder(self) -> tuple[str, Path]:
        """A fresh job id and its (empty) folder, for the upload to go into before submit."""
        job_id = uuid.uuid4().hex[:12]
        folder = self.root / job_id
        folder.mkdir(parents=True)
        return job_id, folder

    def submit(self, job_id: str, folder: Path, run: Callable[[Job], dict], kept: bool = True) -> Job:
        """Queue `run(job)` (-> the detections document; InputError for bad input) as job `job_id`.
        kept: a page's job (Job.kept). QueueFull (its folder removed) when max_pending are pending;
        RuntimeError once the queue stops."""
        job = Job(job_id, folder, run, kept=kept)
        with self._lock:
            if self._stopping or self._pending() >= self.max_pending:
                shutil.rmtree(folder, ignore_errors=True)
                if self._stopping:
                    raise RuntimeError("the queue is stopping")
                raise QueueFull()
            self._jobs[job_id] = job
            self._waiting.append(job)
            self._lock.notify()
        return job

    def get(self, job_id: str) -> Job | None:
        with self._lock:
            return self._jobs.get(job_id)

    def position(self, job: Job) -> int:
        """How many jobs run or wait before `job`: 0 when it runs or has finished."""
        with self._lock:
            if job.state != QUEUED:
                return 0
            running = any(j.state == RUNNING for j in self._jobs.values())
            return int(running) + next((i for i, j in enumerate(self._waiting) if j is job), 0)

    @property
    def pending(self) -> int:
        """Jobs waiting or running."""
        with self._lock:
            return self._pending()

    @property
    def stopping(self) -> bool:
        return self._stopping

    def _pending(self) -> int:
        return len(self._waiting) + sum(j.state == RUNNING for j in self._jobs.values())

    def cancel(self, job: Job) -> None:
        """Drop a job whose client went away: taken out of the queue if it still waits, its folder
        removed once it has run."""
        with self._lock:
            if job.state == QUEUED:
                self._waiting.remove(job)
                self._drop(job)
            elif job.state == RUNNING:
                job.cancelled = True
            else:
                self._drop(job)

    def drop(self, job: Job) -> None:
        """Forget a finished job and remove its folder (an API answer sent)."""
        with self._lock:
            self._drop(job)

    def stop(self) -> None:
        """Stop the worker after the job it runs (waiting jobs fail with STOPPING), drop
        every job, remove the work folder once the worker has let go of it."""
        with self._lock:
            self._stopping = True
            while self._waiting:
                job = self._waiting.popleft()
                job.state, job.error, job.stage = FAILED, STOPPING, FAILED
                job.done.set()
            self._lock.notify()
        self._worker.join()
        with self._lock:
            for job in list(self._jobs.values()):
                self._drop(job)
        shutil.rmtree(self.root, ignore_errors=True)

    def _drop(self, job: Job) -> None:
        self._jobs.pop(job.id, None)
        if job.id in self._finished:
            self._finished.remove(job.id)
        shutil.rmtree(job.folder, ignore_errors=True)

    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._waiting and not self._stopping:
                    self._lock.wait()
                if self._stopping:
                    return
                job = self._waiting.popleft()
                job.state, job.started, job.stage = RUNNING, time.monotonic(), "starting"
            try:
                document, error = job.run(job), None
            except InputError as exc:
                document, error = None, first_line(exc)
            except Exception as exc:  # the server stays up; the client gets the one line
                document, error = None, f"internal error: {first_line(exc)} ({exc.__class__.__name__})"
            # The scan and meshes of a room are hundreds of MB: hand them back before the next job.
            gc.collect()
            release_free_memory()
            with self._lock:
                job.document, job.error, job.finished = document, error, time.monotonic()
                job.state = FAILED if error is not None else DONE
                job.stage = job.state
                shutil.rmtree(job.folder / "upload", ignore_errors=True)
                if job.cancelled:
                    self._drop(job)
                elif job.kept:
                    self._finished.append(job.id)
                    while len(self._finished) > self.keep:
                        self._drop(self._jobs[self._finished[0]])
            job.done.set()


def release_free_memory() -> None:
    """Return the C heap's free pages to the system (glibc's malloc_trim), so the server's resident
    memory goes back to its idle level after a large request; a no-op elsewhere."""
    trim = _malloc_trim()
    if trim is not None:
        trim(0)


@functools.cache
def _malloc_trim() -> Callable[[int], int] | None:
    name = ctypes.util.find_library("c")  # runs ldconfig: once
    try:
        return None if name is None else ctypes.CDLL(name).malloc_trim
    except (OSError, AttributeError):
        return None
