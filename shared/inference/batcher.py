"""One inference worker fed by a bounded queue, micro-batching objects across requests.

Requests (HTTP, zenoh queries, streamed frames) submit their objects as one job and get a
``concurrent.futures.Future``. The worker fills each network batch (at most ``max_batch``
objects) by taking from the waiting jobs in turn: a job that fits in a batch runs whole, a larger
one is cut into chunks that fill the room left, and a job with objects left goes to the end of
the line after each chunk, so a request that arrives while a large one runs is in the next batch
instead of waiting for all of it. A job is answered once all its chunks have run, every chunk on
the model its first one ran on (a swap mid-job lets the old model finish the job, so no answer
mixes two models; new jobs go to the new model).

Jobs that are already queued are always taken at once, and the worker waits (up to
``max_wait_s``) only while another request is announced (:meth:`MicroBatcher.announce`: it is
being decoded and cropped and will be submitted soon), so a lone request never waits and under
load no more time is spent than it takes the next request to arrive.

No request can take the others down with it. The queue refuses new jobs (:class:`Overloaded`,
503 + Retry-After) above ``max_queue`` requests or ``max_queued_objects`` objects waiting,
instead of queueing without bound. Before every batch, jobs past their deadline are answered with
:class:`DeadlineExceeded` and cancelled jobs (a caller that gave up) are dropped, so neither gets
another chunk of network time. A batch that fails (the model raises, or answers with the wrong
shapes) is run again one job at a time: only the job the model fails on gets
:class:`InferenceFailed`, every other job its poses.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fsnet.shared.inference.errors import DeadlineExceeded, InferenceFailed, InvalidInput, NotReady, Overloaded
from fsnet.shared.inference.metrics import InferenceMetrics
from fsnet.shared.inference.model import ModelInfo, PoseModel, Prediction, check_prediction
from fsnet.shared.inference.registry import ModelRegistry

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchOutput:
    """A job's answer: from one network batch, or from several for a job larger than ``max_batch``."""

    prediction: Prediction  # the job's rows, in the order they were submitted
    model: ModelInfo  # the one model every row came from
    model_ms: float  # forward time of the batches that produced its rows (whole batches, summed)
    queue_ms: float  # time from submission to the start of its first batch
    batch_objects: int  # objects in the batches that produced its rows, summed (one batch: its size)


@dataclass(eq=False)
class _Job:
    points: np.ndarray  # (K, N, 3) float32
    category: np.ndarray  # (K,) int64
    deadline: float  # time.monotonic()
    # Pending until the job is answered (never "running"), so that its caller can cancel it between chunks.
    future: Future[BatchOutput] = field(default_factory=Future)
    enqueued: float = field(default_factory=time.monotonic)
    model: PoseModel | None = None  # set by its first chunk: the rest of the job runs on the same model
    taken: int = 0  # objects handed to the network so far
    parts: list[Prediction] = field(default_factory=list)  # predictions of its chunks, in order
    started: float | None = None  # when its first batch began
    model_s: float = 0.0
    batch_objects: int = 0
    retired: bool = False  # answered (or dropped): no chunk of it runs any more

    @property
    def size(self) -> int:
        return len(self.category)

    @property
    def remaining(self) -> int:
        return self.size - self.taken

    def output(self) -> BatchOutput:
        parts = self.parts
        prediction = parts[0] if len(parts) == 1 else Prediction(
            *(np.concatenate([getattr(p, name) for p in parts]) for name in ("rotation", "translation_m", "size_m")))
        return BatchOutput(prediction, self.model.info, 1e3 * self.model_s, 1e3 * (self.started - self.enqueued),
                           self.batch_objects)


class _Chunk(NamedTuple):
    job: _Job
    start: int
    stop: int

    @property
    def size(self) -> int:
        return self.stop - self.start


def fit_points(points: np.ndarray, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """Resample (K, N, 3) to (K, n_points, 3). Only needed for a job prepared for the previous model
    when a swap changed the point count; the points are samples of the same crop either way."""
    if points.shape[1] == n_points:
        return points
    idx = rng.choice(points.shape[1], size=n_points, replace=n_points > points.shape[1])
    return points[:, idx]


class MicroBatcher:
    """The inference worker and its queue: ``max_batch`` objects per network batch at most,
    ``max_queue`` requests and ``max_queued_objects`` objects waiting at most (see the module)."""

    def __init__(self, registry: ModelRegistry, metrics: InferenceMetrics, max_batch: int = 32,
                 max_wait_s: float = 0.002, max_queue: int = 64, max_queued_objects: int = 512):
        self._registry = registry
        self._metrics = metrics
        self.max_batch = max_batch
        self.max_wait_s = max_wait_s
        self.max_queue = max_queue
        self.max_queued_objects = max_queued_objects
        self._jobs: deque[_Job] = deque()  # waiting for their (next) chunk, in turn
        self._objects = 0  # objects accepted and not yet handed to the network
        self._announced = 0
        self._closed = False
        self._cond = threading.Condition()  # guards all of the above; reentrant (an RLock)
        self._rng = np.random.default_rng(0)
        metrics.watch_queue(self.depth)
        metrics.watch_queued_objects(lambda: self._objects)
        self._thread = threading.Thread(target=self._run, name="fsnet-inference", daemon=True)
        self._thread.start()

    def depth(self) -> int:
        return len(self._jobs)

    def announce(self) -> None:
        """A request is on its way: the worker may wait for it (up to ``max_wait_s``). Follow with
        ``submit(..., announced=True)`` or :meth:`withdraw`."""
        with self._cond:
            self._announced += 1

    def withdraw(self) -> None:
        """An announced request will not be submitted (it failed, or has no object to run)."""
        with self._cond:
            self._announced -= 1
            self._cond.notify_all()  # a worker holding a batch open for it stops waiting

    def submit(self, points: np.ndarray, category: np.ndarray, deadline: float,
               announced: bool = False) -> Future[BatchOutput]:
        """Queue one request's objects. Raises :class:`Overloaded` when the queue is full, and
        :class:`InvalidInput` for more objects than the queue holds at all. The future can be cancelled
        until it is answered: the job's chunks that have not run then never run."""
        if len(category) == 0 or len(points) != len(category):
            raise ValueError(f"a job needs one category per point set and at least one object, got "
                             f"{len(points)} point sets and {len(category)} categories")
        job = _Job(points, category, deadline)
        with self._cond:
            if announced:
                self._announced -= 1  # before the job is queued: the worker must not wait for the very job it gets
            self._admit(job)
            self._jobs.append(job)
            self._objects += job.size
            self._cond.notify_all()
        return job.future

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=30)
        with self._cond:
            for job in self._jobs:
                job.future.cancel()
            self._jobs.clear()

    def _admit(self, job: _Job) -> None:
        """Raise unless the queue has room for the job (lock held)."""
        if job.size > self.max_queued_objects:
            raise InvalidInput(f"{job.size} objects in one request; the inference queue holds at most "
                               f"{self.max_queued_objects}: send fewer objects per request")
        if len(self._jobs) >= self.max_queue:
            raise Overloaded(f"the inference queue is full ({self.max_queue} requests waiting); "
                             f"retry in {Overloaded.retry_after_s} s")
        if self._objects + job.size > self.max_queued_objects:
            raise Overloaded(f"the inference queue is full ({self._objects} objects waiting, at most "
                             f"{self.max_queued_objects}); retry in {Overloaded.retry_after_s} s")

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._jobs or self._closed)
                if self._closed:
                    return
                self._hold_open()
                self._sweep(time.monotonic())
                model, chunks = self._fill()
            if chunks:
                self._run_batch(model, chunks)
                self._settle(chunks)

    def _hold_open(self) -> None:
        """While an announced request is on its way and the waiting objects do not fill a batch, wait
        for it, up to ``max_wait_s`` after the first waiting job arrived (lock held)."""
        until = self._jobs[0].enqueued + self.max_wait_s
        while self._announced > 0 and self._objects < self.max_batch and not self._closed:
            left = until - time.monotonic()
            if left <= 0:
                return
            self._cond.wait(left)

    def _sweep(self, now: float) -> None:
        """Drop the jobs whose caller gave up, answer those past their deadline (lock held)."""
        live: deque[_Job] = deque()
        for job in self._jobs:
            if job.future.cancelled():
                self._retire(job, None, dropped="cancelled")
            elif now > job.deadline:
                where = f"with {job.remaining} of its {job.size} objects not run" if job.taken else "in the queue"
                self._retire(job, DeadlineExceeded(f"the request passed its deadline {where}"), dropped="deadline")
            else:
                live.append(job)
        self._jobs = live

    def _fill(self) -> tuple[PoseModel | None, list[_Chunk]]:
        """Take the next batch's chunks from the waiting jobs in turn, all for one model (lock held).
        A job that fits in a batch is taken whole or waits for the next batch, keeping its turn."""
        current = self._registry.current  # read once: a swap can only happen between batches
        model, chunks, room, skipped = None, [], self.max_batch, []
        while self._jobs and room > 0:
            job = self._jobs.popleft()
            job_model = current if job.model is None else job.model
            if job_model is None:
                self._retire(job, NotReady("no model is loaded"))
                continue
            if model is None:
                model = job_model
            take = min(job.remaining, room)
            if job_model is not model or (take < job.remaining and job.size <= self.max_batch):
                skipped.append(job)
                continue
            chunks.append(_Chunk(job, job.taken, job.taken + take))
            job.model, job.taken = model, job.taken + take
            self._objects -= take
            room -= take
        self._jobs.extendleft(reversed(skipped))
        return model, chunks

    def _run_batch(self, model: PoseModel, chunks: list[_Chunk]) -> None:
        """Run the chunks as one batch; if it fails, run each alone so only the one it fails on fails."""
        started = time.monotonic()
        for chunk in chunks:
            if chunk.job.started is None:
                chunk.job.started = started
                self._metrics.queue_wait_seconds.observe(started - chunk.job.enqueued)
        try:
            self._forward(model, chunks)
        except Exception as e:
            if len(chunks) == 1:
                self._fail(model, chunks[0], e)
            else:
                log.warning("model %s failed on a batch of %d requests (%s: %s); running them one at a time",
                            model.info.version, len(chunks), type(e).__name__, e)
                self._isolate(model, chunks)

    def _isolate(self, model: PoseModel, chunks: list[_Chunk]) -> None:
        self._metrics.batch_isolations.inc()
        for chunk in chunks:
            try:
                self._forward(model, [chunk])
            except Exception as e:
                self._fail(model, chunk, e)

    def _forward(self, model: PoseModel, chunks: list[_Chunk]) -> None:
        """One network pass over the chunks; each job keeps its rows. Raises what the model raised,
        or ValueError for a prediction of the wrong shapes."""
        n = model.info.n_points
        points = np.concatenate([fit_points(c.job.points[c.start:c.stop], n, self._rng) for c in chunks])
        category = np.concatenate([c.job.category[c.start:c.stop] for c in chunks])
        t0 = time.perf_counter()
        prediction = model.predict(points, category)
        check_prediction(prediction, len(category))
        model_s = time.perf_counter() - t0
        self._metrics.batch_objects.observe(len(category))
        self._metrics.batch_requests.observe(len(chunks))
        self._metrics.batch_seconds.observe(model_s)
        start = 0
        for chunk in chunks:
            job = chunk.job
            job.parts.append(prediction.rows(start, start + chunk.size))
            job.model_s += model_s
            job.batch_objects += len(category)
            start += chunk.size

    def _fail(self, model: PoseModel, chunk: _Chunk, error: Exception) -> None:
        log.error("model %s failed on a request of %d objects: %s: %s", model.info.version, chunk.job.size,
                  type(error).__name__, error)
        self._metrics.isolated_failures.inc()
        with self._cond:
            self._retire(chunk.job, InferenceFailed(f"the model failed: {type(error).__name__}: {error}"))

    def _settle(self, chunks: list[_Chunk]) -> None:
        """After a batch: answer the jobs whose last chunk has run; the others go to the end of the line."""
        with self._cond:
            for chunk in chunks:
                job = chunk.job
                if job.retired:
                    continue
                if job.remaining:
                    self._jobs.append(job)
                else:
                    self._retire(job, job.output())

    def _retire(self, job: _Job, outcome: BatchOutput | Exception | None, dropped: str | None = None) -> None:
        """Answer the job (``None``: its caller cancelled it) and release its objects not run (lock held)."""
        job.retired = True
        self._objects -= job.remaining
        if dropped is not None:
            self._metrics.requests_dropped.labels(reason=dropped).inc()
        if not job.future.set_running_or_notify_cancel():
            return  # cancelled: nobody waits for an answer
        if isinstance(outcome, BatchOutput):
            job.future.set_result(outcome)
        else:
            job.future.set_exception(outcome)
