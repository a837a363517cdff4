"""``warehouse reproduce --address``: the suites' batches as Ray tasks on a real local cluster
(``ray start --head``: the ``ray_address`` fixture), giving exactly the local run's results,
keeping finished batches and resuming interrupted ones; one line and exit 2 when no cluster
answers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import trainers.engines.batched
from trainers import TrainConfig
from trainers.experiments.reproduce import reproduce
from trainers.experiments.thesis import ReproduceOptions

#: Local Ray clusters are started one at a time (pytest-xdist runs these on one worker).
pytestmark = pytest.mark.xdist_group("ray")

AGENT = TrainConfig(buffer_size=60, batch_size=16, max_steps=40)


def _options(out: Path, experiments=(1, 2), **changes) -> ReproduceOptions:
    """Each experiment's two seeds are one batch, whichever experiments run."""
    return ReproduceOptions(
        list(experiments), seeds=2, episodes=6, out=out, agent=AGENT, checkpoint_every=2,
        simulations_per_batch=2, **changes,
    )  # fmt: skip


def _without_times(data):
    if isinstance(data, dict):
        return {k: _without_times(v) for k, v in data.items() if not k.endswith("_s")}
    if isinstance(data, list):
        return [_without_times(x) for x in data]
    return data


def _same_simulations(reference: Path, run: Path) -> None:
    """Every simulation file of ``run`` is the one of ``reference`` (times aside)."""
    names = sorted(p.name for p in (run / "simulations").glob("*.json"))
    assert names and set(names) <= {p.name for p in (reference / "simulations").glob("*.json")}
    for name in names:
        x, y = (json.loads((p / "simulations" / name).read_text()) for p in (reference, run))
        assert _without_times(x) == _without_times(y), name


def _same_results(a: Path, b: Path) -> None:
    first, second = (json.loads((p / "results.json").read_text()) for p in (a, b))
    assert _without_times(first) == _without_times(second)
    names = sorted(p.name for p in (a / "simulations").glob("*.json"))
    assert names == sorted(p.name for p in (b / "simulations").glob("*.json"))
    _same_simulations(a, b)


@pytest.mark.slow
def test_reproduce_on_a_ray_cluster_equals_the_local_pool_keeps_and_resumes(
    tmp_path, ray_address, monkeypatch
):
    quiet = lambda line: None  # noqa: E731
    # the reference: experiments 1-3 run locally, batch after batch in this process (the pool
    # gives what this does: test_reproduce.py)
    reproduce(_options(tmp_path / "local", (1, 2, 3), jobs=1), progress=quiet)
    lines: list[str] = []
    reproduce(_options(tmp_path / "ray", jobs=2, address=ray_address), progress=lines.append)
    assert lines == ["4 simulations: 0 already finished, 4 to run"]
    _same_simulations(tmp_path / "local", tmp_path / "ray")
    assert not (tmp_path / "ray" / "ray-tasks.json").exists()
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "ray/simulations").iterdir()}

    # experiment 3's batch is interrupted in this process (Ctrl-C after its first checkpoint)
    real_save = trainers.engines.batched.save_checkpoint

    def interrupt_after_the_first_checkpoint(path, payload):
        real_save(path, payload)
        raise KeyboardInterrupt  # Ctrl-C right after the batch's first checkpoint

    monkeypatch.setattr(
        trainers.engines.batched, "save_checkpoint", interrupt_after_the_first_checkpoint
    )
    with pytest.raises(KeyboardInterrupt):
        reproduce(_options(tmp_path / "ray", (1, 2, 3), jobs=1), progress=quiet)
    monkeypatch.setattr(trainers.engines.batched, "save_checkpoint", real_save)
    assert len(list((tmp_path / "ray" / "simulations").glob("*.json"))) == 4

    # on the cluster, the finished simulations are kept and the interrupted batch resumes
    # from its checkpoint, ending as the uninterrupted local run did
    lines.clear()
    reproduce(_options(tmp_path / "ray", (1, 2, 3), jobs=2, address=ray_address), lines.append)
    assert lines[0] == "6 simulations: 4 already finished, 2 to run"
    assert "resuming 1 interrupted batch(es) from their checkpoints" in lines
    assert all(
        (tmp_path / "ray/simulations" / name).stat().st_mtime_ns == stamp
        for name, stamp in stamps.items()
    )
    _same_results(tmp_path / "local", tmp_path / "ray")


def test_reproduce_with_no_cluster_at_the_address_is_one_line_and_exit_2(
    tmp_path, cli, monkeypatch
):
    monkeypatch.setenv("WAREHOUSE_RAY_CONNECT_S", "0.5")
    code, _, err = cli(
        "reproduce", "--experiments", "1", "--seeds", "1", "--episodes", "2", "--out",
        tmp_path / "r", "--address", "127.0.0.1:1",
    )  # fmt: skip
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    # the reason is Ray's: no answer within the wait, or its client's own refusal (token
    # authentication, where RAY_AUTH_MODE is unset), whichever comes first
    assert "cannot start or reach a Ray cluster at 127.0.0.1:1: " in lines[0]
    assert not list((tmp_path / "r" / "simulations").glob("*.json"))


def test_rays_token_refusal_is_one_line_that_says_what_to_set(monkeypatch):
    """Ray's client refuses at once when token authentication is on and the cluster has none;
    its long message is cut to the sentence that says what to do, not mid-sentence."""
    import ray

    from trainers.experiments.ray_cluster import one_line

    monkeypatch.delenv("RAY_AUTH_MODE", raising=False)
    with pytest.raises(Exception) as refused:
        ray.init(address="127.0.0.1:1", log_to_driver=False, configure_logging=False)
    line = one_line(refused.value)
    assert "\n" not in line and line.startswith("Token authentication is enabled")
    assert line.endswith("If the cluster was started with RAY_AUTH_MODE=disabled, set "
                         "RAY_AUTH_MODE=disabled here too.")  # fmt: skip
    long = RuntimeError("word " * 100)
    assert one_line(long) == ("word " * 40).strip() + " ..."
