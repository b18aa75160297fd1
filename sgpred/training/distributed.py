"""Data-parallel training on several processes (torch.distributed DDP): ranks, their meeting points,
and the launcher behind ``sgpred train --nproc N``.

Two ways to get ranks, one code path once they exist:

- ``torchrun --nproc-per-node N [--nnodes ...] -m sgpred train ...``: torchrun starts the processes
  and sets RANK, WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE, MASTER_ADDR/PORT; each one runs the ordinary
  ``sgpred train``, which joins the process group (``env://``) in ``on_ranks``.
- ``sgpred train --nproc N`` (``api.train(nproc=N)``): ``launch`` runs rank 0 in the calling process
  (its progress bars, Ctrl-C and one-line errors are the ordinary ones, its result is the command's) and
  spawns ranks 1..N-1 as processes that call the same stage function; they meet through a TCP store on
  127.0.0.1 that rank 0 opens on a free port.

Backends: gloo on the CPU; with CUDA the default group is ``cpu:gloo,cuda:nccl`` (the gradients of a
model on GPU ``LOCAL_RANK`` go through NCCL); the meeting points and the metric sums always use a gloo
group (``Group.control``), whatever the device.

The loop (sgpred.training.loop) asks ``current()`` for the group; None means one process, whose path
is untouched. With a group: every rank draws the same permutation and trains on its slice of each global
batch (``sampler.rank_share``); the loss of a slice is its summed L1 over the global batch's target node
count (``target_counts``), and DDP *sums* the gradients (``_sum_hook``), so a step is the one-process
step of the global batch up to float rounding. Validation sums are reduced, so the scheduler and early
stopping agree on every rank; rank 0 alone writes the run folder and reports progress.

Errors: before and after the epochs the ranks meet at ``Group.settle`` (set-up, start decision, the
finished run); an error on any rank is carried there, rank 0 raises it (another rank's as ``RankFailed``
"rank k (host): ...") and the others stop quietly (``RankStopped``, a SystemExit: no second line). During
the epochs a failing rank raises its own error; the ranks that lose contact with it stop quietly (rank 0
says "lost contact" when it has nothing better); the launcher of ``--nproc`` replaces that by the
failing rank's own line.
"""

from __future__ import annotations

import logging
import os
import pickle
import queue as queue_mod
import signal
import socket
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, TypeVar

import torch

from sgpred.errors import OptionError, SgpredError, UsageError
from sgpred.options import check_int
from sgpred.training.devices import MAX_AUTO_THREADS, available_cores, pick_device
from sgpred.workspace import own_processes

HOST = "127.0.0.1"  # where the ranks of --nproc meet
READY_POLL_S = 0.2
CHILD_REPORT_WAIT_S = 5.0  # how long rank 0 waits for a failed child's message


class RankFailed(SgpredError):
    """Another rank's error, as rank 0 reports it (its exit code is the failing rank's)."""

    def __init__(self, message: str, exit_code: int = 1):
        super().__init__(message)
        self.exit_code = exit_code


class PeerLost(RankFailed):
    """Rank 0 lost contact with another rank during the epochs (it stopped, or its machine is gone)."""


class RankStopped(SystemExit):
    """A rank other than 0 stops because the run failed; rank 0 says why, so this one prints nothing."""


def env_world() -> int:
    """WORLD_SIZE as torchrun sets it (1 without torchrun)."""
    return int(os.environ.get("WORLD_SIZE", "1") or 1)


@dataclass
class Group:
    """This process's place among the ranks, and the collective steps the loop needs."""

    rank: int
    world: int
    local_rank: int
    local_world: int
    control: Any = None  # the gloo group of the meeting points and sums (None: the default group)
    owned: bool = False  # this module initialised the process group (and destroys it)
    in_epochs: bool = False  # between the set-up's and the finish's meeting points: no settle possible
    agreed: bool = False  # an error was settled (raised on every rank)
    hosts: list[str] = field(default_factory=list)

    @property
    def writes(self) -> bool:
        return self.rank == 0

    def settle(self, value: Any = None, error: BaseException | None = None) -> Any:
        """Meet the other ranks: each brings its error (or None), rank 0 a value; returns rank 0's value.

        If any rank brought an error, rank 0 raises its own, else the first other rank's (itself when
        it could travel, else a RankFailed with its line), and the others raise RankStopped."""
        import torch.distributed as dist

        mine = None if error is None else _transportable(error)
        gathered: list[Any] = [None] * self.world
        dist.all_gather_object(gathered, (mine, value if self.rank == 0 else None), group=self.control)
        failures = [(r, e) for r, (e, _) in enumerate(gathered) if e is not None]
        if not failures:
            return gathered[0][1]
        self.agreed = True
        if self.rank != 0:
            raise RankStopped(failures[0][1][0])
        if error is not None:
            raise error
        rank, (code, text, exc) = failures[0]
        if exc is not None:
            raise exc
        raise RankFailed(f"rank {rank}{self._host(rank)}: {text}", code)

    def _host(self, rank: int) -> str:
        return f" ({self.hosts[rank]})" if len(set(self.hosts)) > 1 else ""

    def sum(self, values: list[float]) -> list[float]:
        """Each value summed over the ranks (float64, the same result on every rank)."""
        import torch.distributed as dist

        t = torch.tensor(values, dtype=torch.float64)
        dist.all_reduce(t, group=self.control)
        return t.tolist()

    def share(self, n: int) -> torch.Tensor:
        """This rank's contiguous block of ``range(n)`` (validation samples)."""
        return torch.tensor_split(torch.arange(n), self.world)[self.rank]

    def device(self, name: str) -> torch.device:
        """The rank's device: the CPU, or GPU ``LOCAL_RANK`` (one GPU per local rank)."""
        device = pick_device(name)
        if device.type != "cuda":
            return device
        if self.local_rank >= torch.cuda.device_count():
            raise OptionError(
                "device",
                f"cuda: {self.local_world} ranks on this machine need one GPU each; torch sees "
                f"{torch.cuda.device_count()}",
            )
        torch.cuda.set_device(self.local_rank)
        return torch.device("cuda", self.local_rank)

    def threads(self, batch_size: int | None) -> int:
        """The default CPU threads of a rank: the cores over the ranks of this machine (at most 4)."""
        if batch_size == 1:
            return 1
        return max(1, min(available_cores() // self.local_world, MAX_AUTO_THREADS))

    def wrap(self, model: torch.nn.Module) -> torch.nn.Module:
        """``model`` in DDP, its gradients summed over the ranks (not averaged: see the module doc).

        Parameters are broadcast from rank 0 once (they are equal: same seed, or the same last.pt);
        buffers (the normalisation) are fitted on the same data by every rank, so they are not sent
        every step."""
        from torch.nn.parallel import DistributedDataParallel

        quiet = {"forward_sync_buffers": False} if _has_forward_sync() else {"broadcast_buffers": False}
        ddp = DistributedDataParallel(model, **quiet)
        ddp.register_comm_hook(None, _sum_hook)
        return ddp


def _has_forward_sync() -> bool:
    """Whether DDP takes ``forward_sync_buffers`` (newer torch; ``broadcast_buffers`` is deprecated)."""
    import inspect

    from torch.nn.parallel import DistributedDataParallel

    return "forward_sync_buffers" in inspect.signature(DistributedDataParallel.__init__).parameters


def _sum_hook(state, bucket):  # no annotations: DDP checks them against its own types
    """DDP communication hook: all-reduce (sum) a gradient bucket, without DDP's division by the world."""
    import torch.distributed as dist

    work = dist.all_reduce(bucket.buffer(), async_op=True)
    return work.get_future().then(lambda fut: fut.value()[0])


def target_counts(samples: Any) -> torch.Tensor:
    """(S,) labelled target nodes of each sample's last frame: the nodes its loss averages over, so a
    global batch's count is known on every rank without communication."""
    flat = samples.flat
    last = samples.seq[:, -1]
    cum = torch.cat(
        [torch.zeros(1, dtype=torch.int64, device=last.device), samples.target_mask.long().cumsum(0)]
    )
    return cum[flat.node_ptr[last + 1]] - cum[flat.node_ptr[last]]


def ddp_step(
    ddp: torch.nn.Module, batch: Any, opt: torch.optim.Optimizer, clip: float, nodes: int, weight: float
) -> tuple[float, int]:
    """One step on this rank's slice of a global batch of ``nodes`` target nodes -> (summed L1, nodes)
    of the slice; ``weight`` 0 for a rank whose slice is empty (it trains on a stand-in, times zero)."""
    err = (ddp(batch) - batch.y).abs()[batch.target]
    total = err.sum()
    loss = total * (weight / nodes)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(ddp.parameters(), clip)
    opt.step()
    return float(total.detach()) * weight, int(err.numel()) * int(weight)


_GROUP: Group | None = None


def current() -> Group | None:
    """The group of the rank this process is (inside ``on_ranks``), None for a one-process run."""
    return _GROUP


Result = TypeVar("Result")


def on_ranks(
    nproc: int, fn: Callable[..., Result], *args: Any, progress: Any = None, **kwargs: Any
) -> Result:
    """``fn(*args, progress=..., **kwargs)`` on this process alone (nproc 1, no torchrun), as this
    torchrun rank, or on ``nproc`` local ranks (``launch``); rank 0's result."""
    check_int("nproc", nproc, minimum=1)
    if env_world() > 1 or _initialised():
        if nproc > 1:
            raise OptionError(
                "nproc", "starts its own ranks; under torchrun, leave it out (torchrun's --nproc-per-node)"
            )
        group = _join_env()
        return _as_rank(group, fn, args, {**kwargs, "progress": progress if group.rank == 0 else None})
    if nproc == 1:
        return fn(*args, progress=progress, **kwargs)
    return launch(nproc, fn, args, kwargs, progress)


def _initialised() -> bool:
    import torch.distributed as dist

    return dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1


def _backend() -> str:
    import torch.distributed as dist

    if torch.cuda.is_available() and dist.is_nccl_available():
        return "cpu:gloo,cuda:nccl"
    return "gloo"


def _check_available() -> None:
    import torch.distributed as dist

    if not dist.is_available() or not dist.is_gloo_available():
        raise UsageError("this torch has no torch.distributed with gloo; train with one process")


def _join_env() -> Group:
    """The group of a torchrun rank (initialised here from the environment unless the caller did)."""
    import torch.distributed as dist

    _check_available()
    owned = not dist.is_initialized()
    if owned:
        dist.init_process_group(_backend(), init_method="env://")
    local_world = int(os.environ.get("LOCAL_WORLD_SIZE", dist.get_world_size()))
    local_rank = int(os.environ.get("LOCAL_RANK", dist.get_rank() % local_world))
    return _group(dist.get_rank(), dist.get_world_size(), local_rank, local_world, owned=owned)


def _group(rank: int, world: int, local_rank: int, local_world: int, *, owned: bool) -> Group:
    import torch.distributed as dist

    control = None if dist.get_backend() == "gloo" else dist.new_group(backend="gloo")
    hosts: list[Any] = [None] * world
    dist.all_gather_object(hosts, socket.gethostname(), group=control)
    return Group(rank, world, local_rank, local_world, control=control, owned=owned, hosts=hosts)


def _as_rank(group: Group, fn: Callable[..., Any], args: tuple, kwargs: dict) -> Any:
    """Run ``fn`` as ``group``'s rank: quiet unless rank 0, errors settled (see the module doc); the
    StageResult gains ``info["rank"]`` and ``info["world_size"]``."""
    global _GROUP
    logger = logging.getLogger("sgpred")
    level = logger.level
    _GROUP = group
    if group.rank != 0:
        logger.setLevel(logging.ERROR)  # warnings are rank 0's to show
    try:
        result = fn(*args, **kwargs)
    except Exception as exc:
        raise _settled(group, exc) from None
    except KeyboardInterrupt:
        if group.rank != 0:
            raise RankStopped(130) from None
        raise
    finally:
        _GROUP = None
        logger.setLevel(level)
        _leave(group)
    if hasattr(result, "info") and hasattr(result, "stage"):
        result = replace(result, info={**result.info, "rank": group.rank, "world_size": group.world})
    return result


def _settled(group: Group, exc: BaseException) -> BaseException:
    """What a rank raises for ``exc``: outside the epochs the error agreed with the others (settle
    raises it), inside them its own error, or a quiet stop / "lost contact" when a peer went away."""
    if not group.agreed and not group.in_epochs:
        try:
            group.settle(error=exc)
        except BaseException as agreed:  # noqa: B036 - settle raises the agreed error on every rank
            if not _lost_peer(agreed):
                return agreed
            exc = agreed
    if group.agreed or not _lost_peer(exc):
        return exc
    if group.rank != 0:
        return RankStopped(1)
    return PeerLost(f"lost contact with another rank ({_first_line(exc)})")


def _leave(group: Group) -> None:
    import torch.distributed as dist

    if group.owned and dist.is_initialized():
        dist.destroy_process_group()


def _lost_peer(exc: BaseException) -> bool:
    """Whether ``exc`` is a collective that failed because another rank went away."""
    import torch.distributed as dist

    text = str(exc)
    return isinstance(exc, dist.DistError) or (
        isinstance(exc, RuntimeError)
        and any(s in text for s in ("Connection closed by peer", "Connection reset by peer", "Broken pipe"))
    )


def _first_line(exc: BaseException) -> str:
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0] if lines else ''}"


def _transportable(exc: BaseException) -> tuple[int, str, BaseException | None]:
    """(exit code, one line, the exception itself when it is a picklable sgpred error)."""
    code = int(getattr(exc, "exit_code", 1) or 1)
    if isinstance(exc, SgpredError):
        try:
            pickle.dumps(exc)
            return code, str(exc), exc
        except Exception:  # an unpicklable attribute: the line is enough
            return code, str(exc), None
    return code, _first_line(exc), None


# --- the launcher of --nproc ---


def launch(nproc: int, fn: Callable[..., Any], args: tuple, kwargs: dict, progress: Any) -> Any:
    """Rank 0 here, ranks 1..nproc-1 spawned; rank 0's result. A failing child's error is the one
    line raised here; Ctrl-C (or any error) here ends the children."""
    import multiprocessing as mp

    import torch.distributed as dist

    _check_available()
    ctx = mp.get_context("spawn")
    store = dist.TCPStore(HOST, 0, nproc, is_master=True, wait_for_workers=False)
    reports = ctx.Queue()
    children = [
        ctx.Process(
            target=_child, args=(rank, nproc, store.port, fn, args, kwargs, reports), name=f"rank {rank}"
        )
        for rank in range(1, nproc)
    ]
    for child in children:
        child.start()
    own_processes(child.pid for child in children if child.pid is not None)
    try:
        _wait_ready(children, reports)
        dist.init_process_group(_backend(), store=store, rank=0, world_size=nproc)
        group = _group(0, nproc, 0, nproc, owned=True)
        result = _as_rank(group, fn, args, {**kwargs, "progress": progress})
    except Exception as exc:
        cause = None  # a child's own error, when this rank only saw it go away
        if isinstance(exc, PeerLost) or not isinstance(exc, SgpredError):
            cause = _child_error(children, reports, CHILD_REPORT_WAIT_S)
        _stop(children, wait_s=0)
        if cause is not None:
            raise cause from None
        raise
    except BaseException:
        _stop(children, wait_s=0)
        raise
    _stop(children, wait_s=60)  # they are past the last meeting point: leaving
    return result


def _child(
    rank: int, world: int, port: int, fn: Callable[..., Any], args: tuple, kwargs: dict, reports: Any
) -> None:
    """A spawned rank: quiet (no warnings; Ctrl-C is rank 0's), its outcome reported to rank 0."""
    import torch.distributed as dist

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    warnings.simplefilter("ignore")
    logging.getLogger("sgpred").setLevel(logging.ERROR)  # e.g. no "waiting for" a lock rank 0 holds
    reports.put(("ready", rank, None))
    try:
        store = dist.TCPStore(HOST, port, world, is_master=False)
        dist.init_process_group(_backend(), store=store, rank=rank, world_size=world)
        group = _group(rank, world, rank, world, owned=True)
        _as_rank(group, fn, args, {**kwargs, "progress": None})
        reports.put(("done", rank, None))
    except RankStopped as exc:
        reports.put(("stopped", rank, None))
        raise SystemExit(exc.code) from None
    except BaseException as exc:  # noqa: B036 - every outcome goes to rank 0, which prints it
        reports.put(("error", rank, _transportable(exc)))
        raise SystemExit(getattr(exc, "exit_code", 1)) from None


def _wait_ready(children: list[Any], reports: Any) -> None:
    """Until every child has started (imported sgpred); one that died first is a RankFailed."""
    waiting = {child.name for child in children}
    while waiting:
        try:
            kind, rank, _ = reports.get(timeout=READY_POLL_S)
            if kind == "ready":
                waiting.discard(f"rank {rank}")
        except queue_mod.Empty:
            pass
        for child in children:
            if child.exitcode is not None and child.name in waiting:
                raise RankFailed(f"{child.name} did not start (exit code {child.exitcode})")


def _child_error(children: list[Any], reports: Any, wait_s: float) -> BaseException | None:
    """The first error a child reported (waiting up to ``wait_s`` for the children to end), or one
    naming a child that ended without a word (killed); None when none failed of itself."""
    deadline = time.monotonic() + wait_s
    quiet: set[str] = set()  # children that stopped because this rank failed
    while time.monotonic() < deadline:
        try:
            kind, rank, what = reports.get(timeout=READY_POLL_S)
        except queue_mod.Empty:
            kind = ""
        if kind == "error":
            code, text, exc = what
            return exc if exc is not None else RankFailed(f"rank {rank}: {text}", code)
        if kind in ("stopped", "done"):
            quiet.add(f"rank {rank}")
        if all(child.exitcode is not None for child in children) and reports.empty():
            for child in children:
                if child.exitcode != 0 and child.name not in quiet:
                    code = child.exitcode
                    how = f"signal {-code}" if code < 0 else f"exit code {code}"
                    return RankFailed(f"{child.name} stopped ({how}) without a message")
            return None
    return None


def _stop(children: list[Any], wait_s: float) -> None:
    """Give the children ``wait_s`` seconds to end, then end the ones left (they are joined)."""
    deadline = time.monotonic() + wait_s
    for child in children:
        child.join(timeout=max(0.0, deadline - time.monotonic()))
    for child in children:
        if child.is_alive():
            child.terminate()
            child.join(timeout=5)
        if child.is_alive():
            child.kill()
            child.join()
