"""One inference worker fed by a bounded queue, micro-batching objects across requests.

Requests (HTTP, zenoh queries, streamed frames) submit their objects as one job and get a
``concurrent.futures.Future``. The worker thread takes the oldest job, then keeps taking jobs
until the batch holds ``max_batch`` objects or the oldest job has waited ``max_wait_s``. Jobs that
are already queued are always taken at once, and the worker waits only while another request is
announced (:meth:`MicroBatcher.announce`: it is being decoded and cropped and will be submitted
soon), so a lone request never waits and under load no more time is spent than it takes the
next request to arrive. A job is
never split: all objects of a request go through the network in one batch (a job larger than
``max_batch`` runs alone). A full queue refuses new jobs (:class:`Overloaded`, 503 + Retry-After)
instead of queueing without bound; jobs past their deadline are answered with
:class:`DeadlineExceeded` without running; cancelled jobs (a caller that gave up) are skipped.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, field

import numpy as np

from shared.inference.errors import DeadlineExceeded, InferenceFailed, NotReady, Overloaded
from shared.inference.metrics import InferenceMetrics
from shared.inference.model import ModelInfo, Prediction, check_prediction
from shared.inference.registry import ModelRegistry

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchOutput:
    """A job's share of one network batch."""

    prediction: Prediction
    model: ModelInfo
    model_ms: float  # forward time of the whole batch
    queue_ms: float  # time from submission to the start of the batch
    batch_objects: int


@dataclass
class _Job:
    points: np.ndarray  # (K, N, 3) float32
    category: np.ndarray  # (K,) int64
    deadline: float  # time.monotonic()
    future: Future[BatchOutput] = field(default_factory=Future)
    enqueued: float = field(default_factory=time.monotonic)

    @property
    def size(self) -> int:
        return len(self.category)


def fit_points(points: np.ndarray, n_points: int, rng: np.random.Generator) -> np.ndarray:
    """Resample (K, N, 3) to (K, n_points, 3). Only needed for a job prepared for the previous model
    when a swap changed the point count; the points are samples of the same crop either way."""
    if points.shape[1] == n_points:
        return points
    idx = rng.choice(points.shape[1], size=n_points, replace=n_points > points.shape[1])
    return points[:, idx]


class MicroBatcher:
    def __init__(self, registry: ModelRegistry, metrics: InferenceMetrics, max_batch: int = 32,
                 max_wait_s: float = 0.002, max_queue: int = 64):
        self._registry = registry
        self._metrics = metrics
        self.max_batch = max_batch
        self.max_wait_s = max_wait_s
        self._queue: queue.Queue[_Job] = queue.Queue(maxsize=max_queue)
        self._carry: _Job | None = None
        self._announced = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._rng = np.random.default_rng(0)
        metrics.watch_queue(self.depth)
        self._thread = threading.Thread(target=self._run, name="fsnet-inference", daemon=True)
        self._thread.start()

    def depth(self) -> int:
        return self._queue.qsize() + (self._carry is not None)

    def announce(self) -> None:
        """A request is on its way: the worker may wait for it (up to ``max_wait_s``). Follow with
        ``submit(..., announced=True)`` or :meth:`withdraw`."""
        with self._lock:
            self._announced += 1

    def withdraw(self) -> None:
        """An announced request will not be submitted (it failed, or has no object to run)."""
        with self._lock:
            self._announced -= 1

    def submit(self, points: np.ndarray, category: np.ndarray, deadline: float,
               announced: bool = False) -> Future[BatchOutput]:
        """Queue one request's objects; raises :class:`Overloaded` when the queue is full."""
        if announced:
            self.withdraw()  # before the put: the worker must not wait for the very job it is about to get
        job = _Job(points, category, deadline)
        try:
            self._queue.put_nowait(job)
        except queue.Full:
            raise Overloaded(f"the inference queue is full ({self._queue.maxsize} requests waiting); "
                             f"retry in {Overloaded.retry_after_s} s") from None
        return job.future

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=30)
        for job in self._drain():
            job.future.cancel()

    def _drain(self) -> list[_Job]:
        jobs = [self._carry] if self._carry else []
        self._carry = None
        while True:
            try:
                jobs.append(self._queue.get_nowait())
            except queue.Empty:
                return jobs

    def _next(self, timeout: float | None) -> _Job | None:
        if self._carry is not None:
            job, self._carry = self._carry, None
            return job
        try:
            return self._queue.get(timeout=timeout) if timeout is None or timeout > 0 else self._queue.get_nowait()
        except queue.Empty:
            return None

    def _collect(self) -> list[_Job]:
        first = self._next(timeout=0.1)
        if first is None:
            return []
        batch, total = [first], first.size
        until = first.enqueued + self.max_wait_s
        while total < self.max_batch:
            job = self._next(timeout=until - time.monotonic() if self._announced > 0 else 0.0)
            if job is None:
                break
            if total + job.size > self.max_batch:
                self._carry = job  # never split a request: it opens the next batch
                break
            batch.append(job)
            total += job.size
        return batch

    def _run(self) -> None:
        while not self._stop.is_set():
            batch = self._collect()
            now = time.monotonic()
            live = []
            for job in batch:
                if not job.future.set_running_or_notify_cancel():
                    continue
                if now > job.deadline:
                    job.future.set_exception(DeadlineExceeded("the request waited past its deadline in the queue"))
                else:
                    live.append(job)
            if live:
                self._run_batch(live, now)

    def _run_batch(self, jobs: list[_Job], started: float) -> None:
        model = self._registry.current  # read once: a swap can only happen between batches
        if model is None:
            for job in jobs:
                job.future.set_exception(NotReady("no model is loaded"))
            return
        n = model.info.n_points
        points = np.concatenate([fit_points(j.points, n, self._rng) for j in jobs])
        category = np.concatenate([j.category for j in jobs])
        t0 = time.perf_counter()
        try:
            prediction = model.predict(points, category)
            check_prediction(prediction, len(category))
        except Exception as e:
            log.exception("model %s failed on a batch of %d objects", model.info.version, len(category))
            for job in jobs:
                job.future.set_exception(InferenceFailed(f"the model failed: {type(e).__name__}: {e}"))
            return
        model_s = time.perf_counter() - t0
        self._metrics.batch_objects.observe(len(category))
        self._metrics.batch_requests.observe(len(jobs))
        self._metrics.batch_seconds.observe(model_s)
        start = 0
        for job in jobs:
            self._metrics.queue_wait_seconds.observe(started - job.enqueued)
            job.future.set_result(BatchOutput(prediction.rows(start, start + job.size), model.info, 1e3 * model_s,
                                              1e3 * (started - job.enqueued), len(category)))
            start += job.size
