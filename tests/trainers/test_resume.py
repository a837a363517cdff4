"""Runs that survive: SIGKILL at several points, resume, and compare with an uninterrupted run."""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from trainers import TrainConfig, train
from trainers.runs.checkpoint import PAUSE_ENV, CheckpointError, load_checkpoint, previous_path

from .helpers import FOUR_BY_FOUR, TINY, checkpoint_tensors, extended_run_equals_whole

#: One worker runs this file, so the reference run is made once.
pytestmark = pytest.mark.xdist_group("resume")

ARGS = [
    "--map",
    "simple_1",
    "--episodes",
    "20",
    "--buffer-size",
    "200",
    "--batch-size",
    "32",
    "--max-steps",
    "80",
    "--checkpoint-every",
    "3",
    "--quiet",
]


def _cli(*args, env=None, **kwargs):
    return subprocess.Popen(
        [sys.executable, "-m", "warehouse", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        **kwargs,
    )


def _run_cli(args: list[str], env: dict[str, str]) -> None:
    os.environ.update(env)
    from warehouse.cli import main

    sys.exit(main(args))


class _Forked:
    """``warehouse ARGS`` in a forked copy of this test process, to be killed with a real
    SIGKILL like :func:`_cli`'s subprocess, without a fresh interpreter's 4-5 s of importing
    torch and TorchRL (the kill tests' main cost)."""

    def __init__(self, *args: str, env: dict[str, str] | None = None):
        context = multiprocessing.get_context("fork")
        self.process = context.Process(target=_run_cli, args=(list(args), env or {}))
        self.process.start()

    def poll(self) -> int | None:
        return self.process.exitcode

    def send_signal(self, signum: int) -> None:
        os.kill(self.process.pid, signum)

    def wait(self) -> int | None:
        self.process.join()
        return self.process.exitcode


def _rows(path: Path) -> int:
    try:
        return max(0, len(path.read_text().splitlines()) - 1)
    except FileNotFoundError:
        return 0


def _metrics_without_wall(path: Path) -> list[list[str]]:
    return [line.split(",")[:8] for line in path.read_text().splitlines()]


def _weights(path: Path) -> dict:
    return torch.load(path / "checkpoint.pt", weights_only=True)["network"]  # QNetwork


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run, trained in-process by the same command line."""
    from warehouse.cli import main

    out = tmp_path_factory.mktemp("ref") / "run"
    assert main(["train", *ARGS, "--out", str(out)]) == 0
    return out


def _kill_when(process, condition, timeout=300):
    start = time.time()
    while not condition():
        assert process.poll() is None, "the run ended before it could be killed"
        assert time.time() - start < timeout
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()


def _resume_and_compare(out: Path, reference: Path, cli) -> str:
    """Resume the killed run in-process (the kill itself needs a process of its own) and compare."""
    code, _, stderr = cli("train", "--resume", str(out))
    assert code == 0, stderr
    assert _metrics_without_wall(out / "metrics.csv") == _metrics_without_wall(
        reference / "metrics.csv"
    ), "every episode exactly once, as in the uninterrupted run"
    ref, got = _weights(reference), _weights(out)
    assert all(torch.equal(ref[k], got[k]) for k in ref), "identical final weights"
    return stderr


@pytest.mark.slow
@pytest.mark.parametrize("kill_after_rows", [4, 13])
def test_kill_between_checkpoints_and_resume(tmp_path, reference, kill_after_rows, cli):
    out = tmp_path / "run"
    process = _Forked("train", *ARGS, "--out", str(out))
    _kill_when(
        process,
        lambda: _rows(out / "metrics.csv") >= kill_after_rows and (out / "checkpoint.pt").exists(),
    )
    assert not (out / "summary.json").exists()
    _resume_and_compare(out, reference, cli)


@pytest.mark.slow
def test_kill_inside_a_checkpoint_write(tmp_path, reference, cli):
    out = tmp_path / "run"
    process = _Forked("train", *ARGS, "--out", str(out), env={PAUSE_ENV: "2"})

    def writing_second_checkpoint():
        return (out / "checkpoint.pt").exists() and any(out.glob(".checkpoint.pt.tmp-*"))

    _kill_when(process, writing_second_checkpoint)
    assert load_checkpoint(out / "checkpoint.pt")["episodes"] >= 3, "the old one is intact"
    _resume_and_compare(out, reference, cli)
    assert not list(out.glob(".*.tmp-*")), "half-written files are cleaned up"


@pytest.mark.slow
def test_kill_before_the_first_checkpoint_starts_over(tmp_path, reference, cli):
    out = tmp_path / "run"
    assert ARGS[-3:] == ["--checkpoint-every", "3", "--quiet"]
    rare = [*ARGS[:-2], "1000", "--quiet"]  # checkpoints only at the end; they change nothing
    process = _Forked("train", *rare, "--out", str(out))
    _kill_when(process, lambda: _rows(out / "metrics.csv") >= 1)
    assert not (out / "checkpoint.pt").exists()
    _resume_and_compare(out, reference, cli)


@pytest.mark.slow
def test_corrupt_checkpoint_falls_back_to_the_previous_one(tmp_path, reference, cli):
    out = tmp_path / "run"
    process = _Forked("train", *ARGS, "--out", str(out))
    _kill_when(
        process,
        lambda: previous_path(out / "checkpoint.pt").exists() and _rows(out / "metrics.csv") >= 8,
    )
    data = (out / "checkpoint.pt").read_bytes()
    (out / "checkpoint.pt").write_bytes(data[: len(data) // 3])
    stderr = _resume_and_compare(out, reference, cli)
    assert "not a warehouse checkpoint (truncated" in stderr and "falling back to" in stderr
    assert str(out / "checkpoint.pt") in stderr


@pytest.mark.slow
def test_resume_of_a_finished_run_changes_nothing(tmp_path, reference, cli):
    before = (reference / "metrics.csv").read_bytes()
    code, _, _ = cli("train", "--resume", str(reference))
    assert code == 0 and (reference / "metrics.csv").read_bytes() == before


def test_resume_refuses_config_flags_and_missing_runs(tmp_path, cli):
    code, _, err = cli("train", "--resume", str(tmp_path), "--lr", "0.1")
    assert code == 2 and "drop --lr" in err
    code, _, err = cli("train", "--resume", str(tmp_path))
    assert code == 2 and "holds no run" in err


@pytest.mark.slow
def test_determinism_same_seed_same_run_other_seed_other_run(tmp_path):
    small = dict(
        map="simple_1", episodes=8, buffer_size=200, batch_size=16, max_steps=80, quiet=True
    )
    runs = [
        train(TrainConfig(**small, seed=seed, out=str(tmp_path / f"r{i}")))
        for i, seed in enumerate((3, 3, 4))
    ]
    assert torch.are_deterministic_algorithms_enabled(), "a run asks torch for determinism"
    assert torch.is_deterministic_algorithms_warn_only_enabled()
    metrics = [_metrics_without_wall(r.run_dir / "metrics.csv") for r in runs]
    assert metrics[0] == metrics[1] and metrics[0] != metrics[2]
    w = [_weights(r.run_dir) for r in runs]
    assert all(torch.equal(w[0][k], w[1][k]) for k in w[0])
    assert not all(torch.equal(w[0][k], w[2][k]) for k in w[0])


def test_non_finite_loss_stops_with_a_clear_message_and_keeps_the_checkpoint(tmp_path, cli):
    out = tmp_path / "nan"
    code, _, err = cli(
        *[
            "train",
            "--map",
            "simple_1",
            "--episodes",
            "40",
            "--buffer-size",
            "200",
            "--batch-size",
            "16",
            "--max-steps",
            "60",
            "--lr",
            "1e38",
            "--gamma",
            "1",
            "--checkpoint-every",
            "1",
            "--out",
            str(out),
            "--quiet",
        ]
    )
    assert code == 1, err
    line = err.strip().splitlines()[-1]
    assert "non-finite" in line and "episode" in line and "Traceback" not in err
    if (out / "checkpoint.pt").exists():
        data = load_checkpoint(out / "checkpoint.pt")
        assert all(torch.isfinite(v).all() for v in data["network"].values())


@pytest.mark.slow
def test_tabular_resume_is_exact(tmp_path):
    from trainers.training import resume

    config = dict(agent="tabular", map="complex_4", episodes=60, checkpoint_every=7, quiet=True)
    whole = train(TrainConfig(**config, out=str(tmp_path / "whole")))
    part = tmp_path / "part"
    train(TrainConfig(**config, out=str(part)))
    # go back to the checkpoint of episode 56, as if killed after it
    (part / "summary.json").unlink()
    os.replace(previous_path(part / "checkpoint.pt"), part / "checkpoint.pt")
    assert load_checkpoint(part / "checkpoint.pt")["episodes"] == 56
    result = resume(part)
    assert _metrics_without_wall(part / "metrics.csv") == _metrics_without_wall(
        whole.run_dir / "metrics.csv"
    )
    assert result.summary["greedy"] == whole.summary["greedy"]
    with pytest.raises(CheckpointError, match="no such checkpoint file"):
        load_checkpoint(part / "missing.pt")


@pytest.mark.slow
def test_reproduce_killed_mid_simulation_resumes_from_its_checkpoint(tmp_path, cli):
    import json

    common = [
        "reproduce",
        "--experiments",
        "1,2",
        "--seeds",
        "2",
        "--episodes",
        "24",
        "--checkpoint-every",
        "4",
        "--jobs",
        "1",
    ]
    config = tmp_path / "agent.toml"
    config.write_text("buffer_size = 200\nbatch_size = 32\nmax_steps = 60\n")
    whole = tmp_path / "whole"
    code, _, err = cli(*common, "--config", str(config), "--out", str(whole))
    assert code == 0, err
    part = tmp_path / "part"
    process = _Forked(*common, "--config", str(config), "--out", str(part))
    _kill_when(
        process,
        lambda: (
            any((part / "checkpoints").glob("batch-*.pt"))
            if (part / "checkpoints").exists()
            else False
        ),
    )
    code, stdout, err = cli(*common, "--config", str(config), "--out", str(part))
    assert code == 0, err
    assert "resuming 1 interrupted batch(es) from their checkpoints" in stdout
    for path in sorted((whole / "simulations").glob("*.json")):
        a = json.loads(path.read_text())
        b = json.loads((part / "simulations" / path.name).read_text())
        for key in ("returns", "steps", "epsilon", "greedy", "env_steps"):
            assert a[key] == b[key], (path.name, key)
    assert not list((part / "checkpoints").glob("*.pt")), "checkpoints go once finished"


@pytest.mark.slow
@pytest.mark.parametrize("stop", ["SIGTERM", "Ctrl-C"])
def test_a_stopped_reproduction_takes_its_workers_with_it(tmp_path, stop):
    """SIGTERM to ``warehouse reproduce`` (a scheduler's stop, ``kill``) or Ctrl-C on its
    terminal (SIGINT to the whole process group, workers included) stops its pool's worker
    processes too, with one line and exit status 143 or 130, even while the workers are still
    starting (a worker that took the Ctrl-C mid-import printed a traceback; the workers used
    to run on as orphans after a SIGTERM)."""
    out = tmp_path / "r"
    args = ["reproduce", "--experiments", "1,2", "--seeds", "2", "--episodes", "400"]
    process = _cli(
        *args, "--jobs", "2", "--out", str(out), start_new_session=True,
        # a shell that starts jobs in the background hands them SIGINT ignored; a terminal
        # does not: restore the default so Python turns Ctrl-C into KeyboardInterrupt
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip

    def children() -> list[int]:
        found = subprocess.run(
            ["pgrep", "-g", str(process.pid)], capture_output=True, text=True
        ).stdout.split()
        return [int(pid) for pid in found if int(pid) != process.pid]

    start = time.time()
    while len(children()) < 2:  # the pool's workers are up, still importing torch
        assert process.poll() is None and time.time() - start < 120, "no workers started"
        time.sleep(0.2)
    time.sleep(0.5)
    workers = children()
    if stop == "SIGTERM":
        process.send_signal(signal.SIGTERM)
    else:
        os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    if stop == "SIGTERM":
        assert process.returncode == 143, stderr
        assert "warehouse: terminated; finished simulations are kept" in stderr, stderr
    else:
        assert process.returncode == 130, stderr
        assert stderr.strip().splitlines()[-1] == "warehouse: interrupted", stderr
    assert "Traceback" not in stderr and "Process " not in stderr, stderr
    deadline = time.time() + 30
    while time.time() < deadline and any(_alive(pid) for pid in workers):
        time.sleep(0.2)
    assert not [pid for pid in workers if _alive(pid)], "no worker outlives the command"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize("stop", ["SIGINT", "SIGTERM"])
def test_ctrl_c_during_train_names_the_command_that_resumes(tmp_path, stop, cli):
    """Ctrl-C (or SIGTERM: ``kill``, a scheduler's stop) ends a training run in one line that
    says how to go on, with no leaked-semaphore warning; that command finishes the run."""
    run = tmp_path / "run"
    args = ["train", *ARGS, "--episodes", "14", "--checkpoint-every", "2", "--no-plot",
            "--out", str(run)]  # fmt: skip
    process = _cli(
        *args, start_new_session=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    start = time.time()
    while not (run / "checkpoint.pt").exists():
        assert process.poll() is None and time.time() - start < 120, process.stderr.read()
        time.sleep(0.05)
    if stop == "SIGTERM":
        process.send_signal(signal.SIGTERM)
    else:
        os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    word, status = ("terminated", 143) if stop == "SIGTERM" else ("interrupted", 130)
    assert process.returncode == status, stderr
    line = stderr.strip().splitlines()[-1]
    assert line == f"warehouse: {word}; resume with: warehouse train --resume {run}", stderr
    assert "Traceback" not in stderr and "leaked" not in stderr, stderr
    if stop == "SIGTERM":  # the same checkpoint as a Ctrl-C's: its resume is the case below
        return
    code, stdout, stderr = cli(*line.split("resume with: warehouse ", 1)[1].split())
    assert code == 0, stderr  # the named command, in this process (no second import of torch)
    assert "resuming" in (stdout + stderr) and (run / "summary.json").exists()


PPO_ARGS = ["--map", "fleet_corridor", "--preset", "ppo", "--frames-per-batch", "400",
            "--quiet", "--no-plot"]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    ("agent", "episodes", "every"),
    # the first checkpoints at which one of the two robots has reached the goal (seed 0)
    [("ippo", 48, 44), ("mappo", 30, 12)],
)
def test_an_actor_critic_killed_mid_episode_resumes_exactly(tmp_path, agent, episodes, every, cli):
    """Killed after a checkpoint taken mid-episode, with a robot already at the goal: the
    resumed run continues that episode and equals the uninterrupted run, metrics and every
    saved tensor (the collector once started a fresh episode instead)."""
    args = ["train", "--agent", agent, *PPO_ARGS, "--episodes", str(episodes),
            "--checkpoint-every", str(every)]  # fmt: skip
    snapshot = _killed_run_resumes_as_the_whole(tmp_path, cli, args)
    assert 0 < sum(snapshot["worlds"]["active"]) < 2, "a robot had left at the checkpoint"


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["ippo", "mappo"])
def test_an_actor_critic_on_batched_worlds_killed_resumes_exactly(tmp_path, agent, cli):
    """``--envs 4``: killed after its first checkpoint, the resumed run equals the
    uninterrupted one, metrics and every saved tensor (the worlds, the episodes that ended
    after the last logged one, the learner and its generators)."""
    args = ["train", "--agent", agent, *PPO_ARGS, "--envs", "4", "--episodes", "40",
            "--checkpoint-every", "12"]  # fmt: skip
    snapshot = _killed_run_resumes_as_the_whole(tmp_path, cli, args)
    assert 0 < snapshot["episodes"] < 40 and snapshot["worlds"]["positions"].shape[0] == 4


def _killed_run_resumes_as_the_whole(tmp_path, cli, args: list[str]) -> dict:
    """Run ``args`` whole, and again killed (SIGKILL) once its first checkpoint exists, then
    resumed: both end with the same metrics and every saved tensor equal. Returns the
    killed run's checkpoint as it was at the kill."""
    from warehouse.cli import main

    reference = tmp_path / "ref"
    assert main([*args, "--out", str(reference)]) == 0
    out = tmp_path / "killed"
    process = _Forked(*args, "--out", str(out))
    _kill_when(process, (out / "checkpoint.pt").exists)
    snapshot = load_checkpoint(out / "checkpoint.pt")
    code, _, stderr = cli("train", "--resume", str(out))
    assert code == 0, stderr
    assert _metrics_without_wall(out / "metrics.csv") == _metrics_without_wall(
        reference / "metrics.csv"
    )
    ref = torch.load(reference / "checkpoint.pt", weights_only=True)
    got = torch.load(out / "checkpoint.pt", weights_only=True)
    tensors = checkpoint_tensors(ref)
    assert tensors and all(torch.equal(v, checkpoint_tensors(got)[k]) for k, v in tensors.items())
    return snapshot


SUPERVISED_ARGS = ["--agent", "supervised", "--layouts", "generated:4x4:p1:w0", "--observation",
                   "agnostic", "--observation-max", "4x4:p1", "--max-steps", "30", "--hidden",
                   "16", "--batch-size", "16", "--buffer-size", "400", "--quiet",
                   "--no-plot"]  # fmt: skip


@pytest.mark.slow
def test_the_supervised_learner_killed_resumes_exactly(tmp_path, cli):
    """Killed (SIGKILL) after its first checkpoint and resumed, the supervised run equals the
    uninterrupted one: metrics and every saved tensor (network, Adam, the memory of samples
    with its generator, the level stream)."""
    args = ["train", *SUPERVISED_ARGS, "--episodes", "100", "--checkpoint-every", "5"]
    snapshot = _killed_run_resumes_as_the_whole(tmp_path, cli, args)
    assert 0 < snapshot["episodes"] < 100 and snapshot["kind"] == "supervised"


def test_a_ctrl_c_that_a_torchrl_loss_turns_into_its_own_error_is_still_a_stop():
    """A Ctrl-C (or SIGTERM) that lands in the target network's forward pass of TorchRL's
    DQN loss leaves it as a RuntimeError from the context manager that holds the target
    parameters (it once printed a traceback where ``warehouse: terminated`` belonged): the
    command line finds the interruption in the error's context."""
    from tensordict import TensorDict
    from torchrl.data import OneHot
    from torchrl.modules import QValueActor
    from torchrl.objectives import DQNLoss

    from warehouse.cli import interruption_in

    class StopsWhenArmed(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.layer, self.armed = torch.nn.Linear(3, 4), False

        def forward(self, x):
            if self.armed:
                raise KeyboardInterrupt
            return self.layer(x)

    net = StopsWhenArmed()
    loss = DQNLoss(QValueActor(net, in_keys=["observation"], spec=OneHot(4)),
                   action_space="one-hot", delay_value=True)  # fmt: skip
    zeros = torch.zeros(5, 1, dtype=torch.bool)
    batch = TensorDict({
        "observation": torch.randn(5, 3),
        "action": torch.nn.functional.one_hot(torch.randint(4, (5,)), 4),
        ("next", "observation"): torch.randn(5, 3), ("next", "reward"): torch.randn(5, 1),
        ("next", "done"): zeros, ("next", "terminated"): zeros,
    }, [5])  # fmt: skip
    loss(batch)
    net.armed = True
    with pytest.raises(Exception) as caught:
        loss(batch)
    assert not isinstance(caught.value, KeyboardInterrupt), "TorchRL raises its own error"
    assert isinstance(interruption_in(caught.value), KeyboardInterrupt)
    assert interruption_in(ValueError("a plain error")) is None


PLR_ARGS = ["--layouts", "generated:4x4:p1:w0", "--observation", "agnostic",
            "--observation-max", "4x4:p1", "--max-steps", "30", "--envs", "4", "--hidden", "16",
            "--curriculum", "plr", "--quiet", "--no-plot"]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(
    "agent, extra",
    [
        ("dqn", ["--buffer-size", "200", "--batch-size", "16", "--update-every", "4"]),
        ("ippo", ["--frames-per-batch", "64", "--plr-score", "learnability"]),
    ],
)
def test_a_curriculum_run_killed_resumes_exactly(tmp_path, agent, extra, cli):
    """Robust PLR (trainers/engines/curriculum.py): killed (SIGKILL) after its first
    checkpoint and resumed, the run equals the uninterrupted one: metrics and every saved
    tensor, the levels' scores, counts and staleness clock among them."""
    args = ["train", "--agent", agent, *PLR_ARGS, *extra, "--episodes", "120",
            "--checkpoint-every", "20"]  # fmt: skip
    snapshot = _killed_run_resumes_as_the_whole(tmp_path, cli, args)
    levels = snapshot["worlds"]["levels"]
    assert 0 < snapshot["episodes"] < 120 and bool(levels["scored"].any())


@pytest.mark.slow
@pytest.mark.parametrize(
    "changes",
    [
        {"engine": "pettingzoo"},
        {"engine": "batched"},
        {"engine": "pettingzoo", "greedy_every": 2},
        {"engine": "batched", "greedy_every": 2},
        {**FOUR_BY_FOUR, "max_steps": 20, "buffer_size": 100},  # layouts, one world: many-maps
    ],
    ids=["pettingzoo", "batched", "pettingzoo-greedy", "batched-greedy", "many-maps"],
)
def test_an_episode_after_the_last_in_its_batch_waits_for_a_run_extended(changes, tmp_path):
    """Collector batches of 60 steps, episodes of at most 40: the batch of a 5-episode run's
    last episode ends a sixth, which its checkpoint keeps; ``--resume --episodes 12`` logs it
    first, as the uninterrupted 12-episode run does (it was lost before 2026-12-24, and every
    later episode numbered one too low), and a greedy selection counts it alike."""
    fields = {**TINY, "frames_per_batch": 60, "max_steps": 40, **changes}
    del fields["episodes"]
    if "layouts" in changes:
        del fields["map"]
    short = train(TrainConfig(**fields, episodes=5, out=str(tmp_path / "probe"))).run_dir
    state = load_checkpoint(short)
    waiting = state["unlogged"] or state["training"]["episodes"]["late"][0]
    assert len(waiting) >= 1, "the fixture's last batch ends an episode after the fifth"
    whole = extended_run_equals_whole(fields, tmp_path, short=5, total=12)
    summary = json.loads((whole / "summary.json").read_text())
    extended = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert extended.get("greedy") == summary.get("greedy")
