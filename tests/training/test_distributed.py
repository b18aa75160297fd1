"""Training on several ranks (torch.distributed DDP, gloo): two local processes give the one-process
losses for the same global batch, only rank 0 writes, resume works, ``sgpred train --nproc 2`` and
``torchrun ... -m sgpred train`` run end to end, and a rank that dies ends the run with one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

dist = pytest.importorskip("torch.distributed")
if not dist.is_available() or not dist.is_gloo_available():
    pytest.skip("torch.distributed with gloo is not available", allow_module_level=True)

from sgpred import api  # noqa: E402
from sgpred.synth.graphs import make_graphs_folder  # noqa: E402
from sgpred.training import distributed  # noqa: E402
from sgpred.training.config import build_config  # noqa: E402
from sgpred.training.loop import prepare, samples_for, train  # noqa: E402
from sgpred.training.sampler import rank_share  # noqa: E402

# 4 scenes of 30 frames: 40 single-step training samples, so batch 13 leaves a last batch of one
# sample (rank 1's slice of it is empty: the weight-0 stand-in); 20 validation samples.
BATCH = {"single": 13, "recurrent": 10}
OPTIONS = dict(epochs=2, seed=7, device="cpu", threads=1)


@pytest.fixture(scope="module")
def graphs(tmp_path_factory) -> Path:
    return make_graphs_folder(tmp_path_factory.mktemp("g") / "graphs", scenes=4, frames=30, seed=3)


def _rows(run: Path) -> list[dict]:
    rows = json.loads((run / "metrics.json").read_text())["epochs"]
    return [{k: r[k] for k in ("epoch", "train_l1", "val_l1", "lr")} for r in rows]


def _close(a: list[dict], b: list[dict], rel: float = 1e-5) -> bool:
    return len(a) == len(b) and all(
        x["epoch"] == y["epoch"]
        and x["lr"] == y["lr"]
        and all(x[k] == pytest.approx(y[k], rel=rel) for k in ("train_l1", "val_l1"))
        for x, y in zip(a, b, strict=True)
    )


def _files(run: Path) -> set[str]:
    return {p.name for p in run.iterdir()}


@pytest.fixture(scope="module")
def pair(graphs, tmp_path_factory) -> dict:
    """One process and two ranks, single step (and recurrent), the same global batch."""
    out: dict = {}
    for model in ("single", "recurrent"):
        ws = tmp_path_factory.mktemp(model)
        kw = dict(OPTIONS, model=model, batch_size=BATCH[model])
        one = api.train(workspace=ws, graphs=graphs, name="one", **kw)
        two = api.train(workspace=ws, graphs=graphs, name="two", nproc=2, **kw)
        out[model] = (one, two)
    return out


@pytest.mark.parametrize("model", ["single", "recurrent"])
def test_two_ranks_give_the_one_process_losses(pair, model):
    one, two = pair[model]
    assert _close(_rows(one.output), _rows(two.output))
    w1 = torch.load(one.output / "best.pt", weights_only=True)["model"]
    w2 = torch.load(two.output / "best.pt", weights_only=True)["model"]
    assert w1.keys() == w2.keys() and all(torch.allclose(w1[k], w2[k], atol=1e-5) for k in w1)
    assert two.counts["world_size"] == 2 and "world_size" not in one.counts
    assert two.info["rank"] == 0 and two.info["world_size"] == 2
    config = json.loads((two.output / "config.json").read_text())
    assert config["runtime"]["world_size"] == 2 and config["runtime"]["threads"] == 1
    assert "world_size" not in json.loads((one.output / "config.json").read_text())["runtime"]
    # rank 0 wrote the folder as one process does, and nothing else lies beside it
    assert _files(two.output) == _files(one.output)
    assert sorted(p.name for p in two.output.parent.iterdir() if not p.name.startswith(".")) == ["one", "two"]


def test_a_rank_other_than_0_writes_nothing(graphs, tmp_path):
    """The whole loop as rank 1 of 2, its collectives stubbed: the runs folder stays empty."""

    class Rank1(distributed.Group):
        def settle(self, value=None, error=None):
            return ("new", 0) if value is None and not self.in_epochs else None

        def sum(self, values):
            return [2 * v for v in values]

        def wrap(self, model):
            return model

    distributed._GROUP = Rank1(rank=1, world=2, local_rank=1, local_world=2)
    try:
        result = train(build_config(**OPTIONS, batch_size=8), graphs, tmp_path / "runs")
    finally:
        distributed._GROUP = None
    assert result.status == "trained" and result.summary["world_size"] == 2
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_resume_of_a_two_rank_run_and_the_command_line(pair, graphs, tmp_path, sgpred_cli):
    """``sgpred train --nproc 2`` for one epoch, then ``--resume`` to two: the straight two-rank run."""
    args = ["-w", tmp_path, "train", "--graphs", graphs, "--name", "two", "--batch-size", BATCH["single"]]
    args += ["--seed", 7, "--device", "cpu", "--threads", 1, "--nproc", 2]
    code, out, err = sgpred_cli(*args, "--epochs", 1)
    assert code == 0, err
    run = tmp_path / "runs" / "two"
    first = json.loads((run / "metrics.json").read_text())["summary"]
    assert first["world_size"] == 2 and first["epochs_run"] == 1  # --nproc was not ignored
    assert out.count("train two (trained)") == 1
    code, out, err = sgpred_cli(*args, "--epochs", 2, "--resume")
    assert code == 0, err
    assert "train two (resumed)" in out
    straight = pair["single"][1].output
    assert _rows(run) == _rows(straight)  # the same ranks, the same arithmetic: exactly
    w1 = torch.load(run / "best.pt", weights_only=True)["model"]
    w2 = torch.load(straight / "best.pt", weights_only=True)["model"]
    assert all(torch.equal(w1[k], w2[k]) for k in w1)


def test_an_error_on_every_rank_is_one_line(graphs, tmp_path, sgpred_cli):
    """A bad option, found by both ranks: rank 0 says it once, rank 1 stops without a word."""
    cmd = [sys.executable, "-m", "sgpred", "-w", str(tmp_path), "train", "--graphs", str(graphs)]
    env = dict(os.environ, SGPRED_NO_PROGRESS="1")
    proc = subprocess.run([*cmd, "--nproc", "2", "--lr", "nan"], capture_output=True, text=True, env=env)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and "--lr" in proc.stderr, proc.stderr
    assert proc.stdout == "" and not (tmp_path / "runs").exists()
    code, _, err = sgpred_cli("-w", tmp_path, "train", "--graphs", graphs, "--nproc", 0)
    assert code == 2 and "--nproc" in err


def test_a_rank_killed_during_the_epochs_ends_the_run_with_one_line(graphs, tmp_path):
    import multiprocessing
    import signal

    def progress(task: str, done: int, total: int | None, status: str = "") -> None:
        if task == "batches" and done >= 1:
            for child in multiprocessing.active_children():
                if child.name == "rank 1":
                    os.kill(child.pid, signal.SIGKILL)

    kw = dict(OPTIONS, batch_size=4, epochs=3)
    with pytest.raises(distributed.RankFailed, match=r"^rank 1 stopped \(signal 9\) without a message$"):
        api.train(workspace=tmp_path, graphs=graphs, nproc=2, progress=progress, **kw)
    assert not multiprocessing.active_children()


@pytest.mark.slow
def test_torchrun_runs_sgpred_train(graphs, tmp_path):
    """The documented entry: torchrun starts the ranks, each the ordinary ``sgpred train``."""
    env = dict(os.environ, SGPRED_NO_PROGRESS="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2"]
    cmd += ["-m", "sgpred", "-w", str(tmp_path), "train", "--graphs", str(graphs), "--epochs", "1"]
    cmd += ["--batch-size", "8", "--device", "cpu", "--name", "tr"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.count("train tr (trained)") == 1  # rank 0 alone shows the run
    summary = json.loads((tmp_path / "runs" / "tr" / "metrics.json").read_text())["summary"]
    assert summary["world_size"] == 2 and summary["finished"]
    config = json.loads((tmp_path / "runs" / "tr" / "config.json").read_text())
    assert config["runtime"]["threads"] == max(1, min(distributed.available_cores() // 2, 4))  # cores / ranks


def test_nproc_is_refused_under_torchrun_and_beside_a_sweep(graphs, tmp_path, monkeypatch):
    from sgpred.errors import OptionError

    with pytest.raises(OptionError, match="sweep"):
        api.train(workspace=tmp_path, graphs=graphs, nproc=2, seeds=[0, 1])
    config = tmp_path / "sweep.toml"
    config.write_text("[sweep]\nlr = [1e-3, 3e-4]\n")
    with pytest.raises(OptionError, match="sweep"):
        api.train(workspace=tmp_path, graphs=graphs, nproc=2, config_file=config)
    monkeypatch.setenv("WORLD_SIZE", "2")
    with pytest.raises(OptionError, match="torchrun"):
        api.train(workspace=tmp_path, graphs=graphs, nproc=2)


def test_rank_shares_and_target_counts(graphs):
    rows = torch.arange(10, 23)
    parts = [rank_share(rows, r, 3) for r in range(3)]
    assert torch.equal(torch.cat([p for p, _ in parts]), rows) and all(w == 1.0 for _, w in parts)
    assert [len(p) for p, _ in parts] == [5, 4, 4]  # contiguous blocks, the first ones larger
    one = torch.tensor([5])
    assert rank_share(one, 0, 2) == (one, 1.0)
    part, weight = rank_share(one, 1, 2)
    assert torch.equal(part, one) and weight == 0.0  # a stand-in, weighted zero
    for model in ("single", "recurrent"):
        cfg = build_config(model=model, device="cpu").resolved()
        folder, split, resolved, _ = prepare(cfg, graphs)
        samples = samples_for(folder, split["train"], cfg, resolved["target_resolved"], "train")
        counts = distributed.target_counts(samples)
        for pick in (torch.arange(len(samples)), torch.randperm(len(samples))[:7]):
            assert int(counts[pick].sum()) == int(samples.batch(pick).target.sum())


@pytest.fixture(autouse=True)
def _no_leftover_group():
    yield
    assert distributed.current() is None and not dist.is_initialized()


@pytest.mark.parametrize("model", ["single", "recurrent"])
def test_the_ranks_slice_gradients_sum_to_the_one_process_gradient(graphs, model):
    """The arithmetic of a DDP step without the processes: each rank's summed L1 over the global
    batch's node count, summed over the ranks, is the one-process mean L1's gradient."""
    from sgpred.models import build_model
    from sgpred.training.loop import masked_l1

    cfg = build_config(model=model, device="cpu").resolved()
    folder, split, resolved, _ = prepare(cfg, graphs)
    samples = samples_for(folder, split["train"], cfg, resolved["target_resolved"], "train")
    torch.manual_seed(0)
    net = build_model(resolved["model_config"])
    rows = torch.randperm(len(samples))[:9]

    def grads() -> torch.Tensor:
        return torch.cat([p.grad.flatten() for p in net.parameters()])

    loss, nodes = masked_l1(net(samples.batch(rows)), samples.batch(rows))
    loss.backward()
    one = grads().clone()
    net.zero_grad()
    for rank in range(3):
        part, weight = rank_share(rows, rank, 3)
        batch = samples.batch(part)
        ((net(batch) - batch.y).abs()[batch.target].sum() * (weight / nodes)).backward()
    assert torch.allclose(grads(), one, rtol=1e-5, atol=1e-7 * float(one.abs().max()))
