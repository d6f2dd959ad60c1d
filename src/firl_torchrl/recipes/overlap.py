r"""Overlapped collection: worker processes collect batch ``k + 1`` while the learner updates on ``k``.

:class:`OverlapCollector` is the recipes' collector for ``collector.sync=false``. Each worker
process runs one TorchRL :class:`~torchrl.collectors.Collector` (its env copy and an actor
copy) and collects on request; the learner asks for batch ``k + 1`` right after it receives
batch ``k``, with the actor's weights of that moment, and then updates on batch ``k``:

.. code-block:: text

    learner   | update on batch k (weights w_k -> w_k+1) | update on batch k+1 ...
    worker    | collect batch k+1 with w_k               | collect batch k+2 with w_k+1

so batch ``k`` is collected with the weights before the previous update (a policy lag of one
update; the first batch of a run with the initial weights). PPO's ratio is taken against the
behaviour log-probabilities recorded in the batch (``"action_log_prob"``), so the clipped
objective stays the one of the policy that acted, as in asynchronous PPO (APPO; Cleanba's
"policy lag one" schedule). On two cores the collection then costs the learner only the wait
for whatever of it the update did not cover.

Why not TorchRL's ``MultiAsyncCollector`` (``Collector(num_collectors=1, sync=False)``):
its workers read the policy weights from shared memory, so an ``update_policy_weights_()``
during a batch switches the policy in the middle of it, at a point set by timing
(a batch can hold two policies; docs/notes/2026-12-23_house.md); the run is then neither a fixed
lag nor reproducible. Here the weights travel with the request (a flat copy of the actor's
parameters), so batch ``k`` is a function of the requests alone: a run is bit-reproducible
on one machine, and a checkpoint records the weights of the batch in flight
(:meth:`OverlapCollector.pending`) so that ``resume`` continues exactly.

Seeding: a request may carry a segment seed ``s``; worker ``w`` then seeds torch with
``s + TORCH_SEED_STRIDE * w`` (the policy's sampling), re-seeds its env with ``s`` plus the
index of its first sim (so sim ``i`` of the whole batch gets ``s + i``, as in one
collector) and resets before collecting.

SIGINT: the workers ignore it (a terminal's Ctrl-C reaches the whole process group); the
learner stops at its next iteration boundary (:mod:`firl_torchrl.recipes.train`, "Ctrl-C"),
writes its checkpoint and shuts the workers down (:meth:`OverlapCollector.shutdown`).

Examples:
    >>> import torch
    >>> from firl_torchrl.recipes import compose, graph
    >>> from firl_torchrl.recipes.train import build_modules
    >>> cfg = compose(["task=SlopedHopper-12", "task.num_envs=2", "hidden=[8]"])
    >>> actor = build_modules(cfg, 0)[0]
    >>> col = OverlapCollector([graph.make_env_factory(cfg, 0)], actor, frames_per_batch=8)
    >>> col.send(0, flat_parameters(actor), seed=0)
    >>> col.receive().batch_size
    torch.Size([2, 4])
    >>> col.shutdown()
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn

__all__ = ["OverlapCollector", "TORCH_SEED_STRIDE", "flat_parameters"]

#: worker ``w`` seeds torch with ``segment_seed + TORCH_SEED_STRIDE * w``
TORCH_SEED_STRIDE = 104_729
#: seconds a worker may take to finish its batch and exit before it is terminated
SHUTDOWN_TIMEOUT = 60.0


def flat_parameters(module: nn.Module) -> torch.Tensor:
    """The parameters of ``module`` as one detached 1-D tensor (``parameters_to_vector``)."""
    return torch.nn.utils.parameters_to_vector(module.parameters()).detach().clone()


def _worker(
    conn: Any,
    stop: Any,
    env_fn: Callable[[], Any],
    actor: nn.Module,
    frames_per_batch: int,
    device: str,
    torch_threads: int,
) -> None:
    """A collection worker: ``("collect", weights, env_seed, torch_seed)`` -> one batch.

    The first batch goes back as a shared-memory TensorDict; later batches are written into
    it in place and announced with ``("ready", None, cpu)`` (``cpu``: the worker's CPU
    seconds for the batch). The worker exits when ``stop`` (an
    ``Event``) is set, after the batch it is collecting (no message needed: a learner
    interrupted in the middle of a pipe transfer can still stop it).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the learner handles Ctrl-C
    torch.set_num_threads(torch_threads)
    collector = None
    try:
        from torchrl.collectors import Collector

        collector = Collector(
            env_fn,
            actor,
            frames_per_batch=frames_per_batch,
            total_frames=-1,
            device=device,
            auto_register_policy_transforms=False,
        )
        stream = iter(collector)
        params = list(actor.parameters())
        buf: TensorDictBase | None = None
        while True:
            while not conn.poll(0.05):
                if stop.is_set():
                    return
            if stop.is_set():
                return
            _, weights, env_seed, torch_seed = conn.recv()
            cpu = time.process_time()
            with torch.no_grad():
                torch.nn.utils.vector_to_parameters(torch.from_numpy(weights), params)
            if env_seed is not None:
                torch.manual_seed(torch_seed)
                collector.set_seed(env_seed)
                collector.reset()
            data = next(stream)
            if buf is None:
                buf = data.clone().share_memory_()
                conn.send(("batch", buf, time.process_time() - cpu))
            else:
                buf.update_(data)
                conn.send(("ready", None, time.process_time() - cpu))
    except (EOFError, BrokenPipeError):  # the learner went away
        pass
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc()))
        except (EOFError, BrokenPipeError, OSError):
            pass
    finally:
        if collector is not None:
            collector.shutdown()
        conn.close()


class OverlapCollector:
    """Collection in ``len(env_fns)`` worker processes, one request ahead of the learner.

    Args:
        env_fns: one env factory per worker (picklable; a worker's env holds its share of
            the sims).
        actor: the policy; each worker gets a copy (its weights then come with each request).
        frames_per_batch: frames of one batch, all workers together (split evenly).
        envs_per_worker: sims per worker (the env seed offset of worker ``w`` is
            ``w * envs_per_worker``).
        device: the collectors' device.
        torch_threads: torch threads of each worker.

    A batch is the workers' parts concatenated along the env dimension
    (``[num_envs, frames_per_batch / num_envs]``, like one collector's).
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], Any]],
        actor: nn.Module,
        frames_per_batch: int,
        *,
        envs_per_worker: int = 1,
        device: str = "cpu",
        torch_threads: int = 1,
    ) -> None:
        if not env_fns:
            raise ValueError("env_fns must name at least one env factory (one per worker).")
        n = len(env_fns)
        if frames_per_batch % n:
            raise ValueError(
                f"frames_per_batch={frames_per_batch} must be a multiple of the number of "
                f"workers ({n})."
            )
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self.num_workers = n
        self.envs_per_worker = int(envs_per_worker)
        self._conns, self._procs = [], []
        self._bufs: list[TensorDictBase | None] = [None] * n
        self._pending: tuple[int, torch.Tensor] | None = None
        self._closed = False
        self.last_cpu_s = 0.0
        for fn in env_fns:
            parent, child = ctx.Pipe()
            proc = ctx.Process(
                target=_worker,
                args=(
                    child,
                    self._stop,
                    fn,
                    actor,
                    frames_per_batch // n,
                    str(device),
                    int(torch_threads),
                ),
                daemon=True,
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)

    def send(self, index: int, weights: torch.Tensor, seed: int | None = None) -> None:
        """Request batch ``index``, collected with the actor parameters ``weights``
        (:func:`flat_parameters`); ``seed``: re-seed and reset the envs first."""
        if self._pending is not None:
            raise RuntimeError(
                f"batch {self._pending[0]} is still in flight: receive() it before sending "
                "another request."
            )
        w = weights.detach().to("cpu", torch.float32).contiguous().clone()
        arr = w.numpy()
        for k, conn in enumerate(self._conns):
            if seed is None:
                conn.send(("collect", arr, None, None))
            else:
                conn.send(
                    (
                        "collect",
                        arr,
                        int(seed) + k * self.envs_per_worker,
                        int(seed) + TORCH_SEED_STRIDE * k,
                    )
                )
        self._pending = (int(index), w)

    def pending(self) -> tuple[int, torch.Tensor] | None:
        """``(index, weights)`` of the batch in flight, or ``None``."""
        return self._pending

    def _recv(self, k: int) -> tuple[str, Any]:
        conn, proc = self._conns[k], self._procs[k]
        while not conn.poll(1.0):
            if not proc.is_alive():
                raise RuntimeError(
                    f"collector worker {k} (pid {proc.pid}) exited with code {proc.exitcode} "
                    "without sending its batch."
                )
        try:
            msg = conn.recv()
        except EOFError:
            raise RuntimeError(f"collector worker {k} (pid {proc.pid}) closed its pipe.") from None
        if msg[0] == "error":
            raise RuntimeError(f"collector worker {k} failed:\n{msg[1]}")
        return msg

    def receive(self) -> TensorDictBase:
        """The batch in flight (waits for it), as a TensorDict of the learner's own;
        ``last_cpu_s`` then holds the workers' CPU seconds for it (summed)."""
        if self._pending is None:
            raise RuntimeError("no batch in flight: send() a request first.")
        parts, cpu = [], 0.0
        for k in range(self.num_workers):
            kind, buf, seconds = self._recv(k)
            if kind == "batch":
                self._bufs[k] = buf
            parts.append(self._bufs[k].clone())
            cpu += seconds
        self._pending = None
        self.last_cpu_s = cpu
        return parts[0] if len(parts) == 1 else torch.cat(parts, 0)

    def shutdown(self) -> None:
        """Stop the workers: each exits after the batch it is collecting (it is terminated
        after :data:`SHUTDOWN_TIMEOUT` seconds)."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        for conn, proc in zip(self._conns, self._procs):
            proc.join(SHUTDOWN_TIMEOUT)
            if proc.is_alive():
                proc.terminate()
                proc.join(5.0)
            conn.close()
        self._pending = None
        self._bufs = [None] * self.num_workers

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            self.shutdown()
