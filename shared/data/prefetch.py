"""Collated batches made ahead of the training step, on a background thread.

Extraction (crop, relabel) costs about a millisecond per object on the CPU; a prefetcher overlaps it
with the model step, which matters when the step runs on a GPU. One worker thread draws from the
replay buffer with its own generator, so the batch sequence is a function of the seed and of what
the buffer holds when each batch is drawn. Errors in the worker reach the consumer on ``next``.
"""

from __future__ import annotations

import queue
import threading

import numpy as np
import torch

from fsnet.shared.data.collate import collate
from fsnet.shared.data.replay import ReplayBuffer


class BatchPrefetcher:
    """Keeps up to ``depth`` collated batches of ``batch_objects`` samples ready.

    Use as a context manager, or call :meth:`close`::

        with BatchPrefetcher(buffer, 32, np.random.default_rng(seed)) as batches:
            batch = batches.next(timeout_s=60)

    Args:
        buffer: the replay buffer to draw from (fill it first, see ``ReplayBuffer.wait_for_frames``).
        batch_objects: samples per batch.
        rng: the worker's generator (only the worker uses it from then on).
        depth: batches kept ready (bounded, so the worker never runs ahead without limit).
        pin_memory: page-lock batches for asynchronous copies to CUDA (ignored without CUDA).
    """

    def __init__(self, buffer: ReplayBuffer, batch_objects: int, rng: np.random.Generator, depth: int = 2,
                 pin_memory: bool = False) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1, got {depth}")
        self._buffer, self._batch_objects, self._rng = buffer, batch_objects, rng
        self._pin_memory = pin_memory
        self._ready: queue.Queue[dict[str, torch.Tensor] | BaseException] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._worker = threading.Thread(target=self._run, name="batch-prefetch", daemon=True)
        self._worker.start()

    def next(self, timeout_s: float | None = None) -> dict[str, torch.Tensor]:
        """The next batch; re-raises an error of the worker.

        Raises:
            TimeoutError: when no batch is ready within ``timeout_s`` seconds.
        """
        try:
            item = self._ready.get(timeout=timeout_s)
        except queue.Empty:
            raise TimeoutError(f"no batch ready after {timeout_s:g} s") from None
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        """Stop the worker and wait for it."""
        self._stop.set()
        self._worker.join()

    def __enter__(self) -> BatchPrefetcher:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                item: dict[str, torch.Tensor] | BaseException = collate(
                    self._buffer.sample(self._batch_objects, self._rng), pin_memory=self._pin_memory)
            except Exception as error:  # handed to the consumer, who decides
                item = error
            if not self._put(item) or isinstance(item, BaseException):
                return

    def _put(self, item: dict[str, torch.Tensor] | BaseException) -> bool:
        """Queue ``item``, checking for ``close`` while the queue is full; False once closed."""
        while not self._stop.is_set():
            try:
                self._ready.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False
