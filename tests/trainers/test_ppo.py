"""IPPO and MAPPO (``agent = "ippo" | "mappo"``, TorchRL's ClipPPOLoss): the loss against a
computation by hand on a tiny batch, a small map learned, resume exact, the policy loaded
back, and bad input in one line."""

from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import pytest
import torch

import trainers.engines.ppo
import trainers.engines.worlds_loop
import warehouse
from trainers import ConfigError, TrainConfig, load_agent, resume, train
from trainers.actor_critic import LOG_PROB_KEY, VALUE_KEY
from trainers.engines.ppo import build
from trainers.keys import OBS_KEY
from trainers.worlds import make_world

from .helpers import assert_member_is_its_run, metrics_without_wall

TWO_ROOMS = "SP.G\nS.P.\n"
#: Small and quick: one short episode per batch or so.
PPO_TINY = dict(
    frames_per_batch=40, batch_size=16, ppo_epochs=2, hidden=16, max_steps=20, quiet=True
)


def _collected(config: TrainConfig, world, frames: int = 12):
    """A real batch: ``frames`` env steps of the learner's policy through TorchRL's rollout."""
    env, learner = build(config, world)
    torch.manual_seed(0)
    with torch.no_grad():  # as the collector acts
        batch = env.rollout(frames, learner.policy, break_when_any_done=False)
    return env, learner, batch


@pytest.mark.parametrize("agent", ["ippo", "mappo"])
def test_the_ppo_loss_is_the_clipped_surrogate_gae_and_entropy_computed_by_hand(tmp_path, agent):
    path = tmp_path / "two_rooms.txt"
    path.write_text(TWO_ROOMS)
    config = TrainConfig(map=str(path), agent=agent, **PPO_TINY).validate()
    world = make_world(config)
    _, learner, batch = _collected(config, world)
    gamma, lmbda = config.gamma, config.gae_lambda
    with torch.no_grad():
        learner.loss.value_estimator(
            batch,
            params=learner.loss.critic_network_params,
            target_params=learner.loss.target_critic_network_params,
        )
        # GAE by hand, robot by robot, from the critic's values of both observations
        value = learner.critic(batch.clone())[VALUE_KEY][..., 0]  # [T, n]
        next_value = learner.critic(batch.get("next").clone())[VALUE_KEY][..., 0]
        reward = batch["next", "robot", "reward"][..., 0]
        done = batch["next", "robot", "done"][..., 0].float()
        terminated = batch["next", "robot", "terminated"][..., 0].float()
        delta = reward + gamma * (1 - terminated) * next_value - value
        advantage = torch.zeros_like(delta)
        running = torch.zeros_like(delta[0])
        for t in reversed(range(len(delta))):
            running = delta[t] + gamma * lmbda * (1 - done[t]) * running
            advantage[t] = running
        torch.testing.assert_close(batch["advantage"][..., 0], advantage)
        torch.testing.assert_close(batch["value_target"][..., 0], advantage + value)
        # the actor moves a little: the ratio is no longer 1, and some of it is clipped
        for p in learner.actor_net.parameters():
            p.add_(0.5 * torch.randn_like(p))
        out = learner.loss(batch)
        logits = learner.actor_net(batch[OBS_KEY].reshape(1, -1, batch[OBS_KEY].shape[-1]))
        logits = logits.reshape(*batch[OBS_KEY].shape[:-1], -1)
        log_p = torch.log_softmax(logits, -1).gather(-1, batch["robot", "action"][..., None])
        ratio = (log_p[..., 0] - batch[LOG_PROB_KEY]).exp()
        eps = config.clip_epsilon
        assert ((ratio < 1 - eps) | (ratio > 1 + eps)).any(), "the test must exercise the clip"
        surrogate = torch.minimum(ratio * advantage, ratio.clamp(1 - eps, 1 + eps) * advantage)
        torch.testing.assert_close(out["loss_objective"].reshape(-1), -surrogate.reshape(-1))
        entropy = torch.distributions.Categorical(logits=logits).entropy()
        torch.testing.assert_close(
            out["loss_entropy"].reshape(-1), -config.entropy_coef * entropy.reshape(-1)
        )
        critic = torch.nn.functional.smooth_l1_loss(value, advantage + value, reduction="none")
        torch.testing.assert_close(out["loss_critic"].reshape(-1), critic.reshape(-1))
    if agent == "mappo":  # one value of the team's state, the same for every robot
        assert torch.equal(value[:, 0], value[:, 1])


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["ippo", "mappo"])
def test_ppo_learns_the_team_optimum_of_a_small_map(agent, tmp_path):
    path = tmp_path / "two_rooms.txt"
    path.write_text(TWO_ROOMS)
    optimum = warehouse.solve(warehouse.load_map(str(path)))
    config = TrainConfig(
        map=str(path), agent=agent, episodes=300, frames_per_batch=200, batch_size=64,
        ppo_epochs=4, hidden=64, hidden_layers=2, activation="relu", lr=0.003,
        max_steps=30, gamma=0.98, out=str(tmp_path / "run"), quiet=True,
    )  # fmt: skip
    summary = train(config).summary
    assert summary["greedy"]["return"] == optimum.total_return, summary["greedy"]
    assert summary["greedy"]["result"] == "optimally performed"


@pytest.mark.parametrize(
    ("agent", "map_name", "extra"),
    [("ippo", "simple_1", {}), ("ippo", "fleet_corridor", {}),
     ("mappo", "fleet_corridor", {"mixing_state": "world"})],
)  # fmt: skip
@pytest.mark.slow
def test_a_batched_ppo_run_of_one_world_is_the_pettingzoo_run(tmp_path, agent, map_name, extra):
    """The batched env with E = 1 (engine = "batched") gives the PettingZoo run's metrics and
    weights exactly: the same observations, rewards, flags and masks reach the same loss."""
    runs = {}
    for engine in ("pettingzoo", "batched"):
        config = TrainConfig(
            map=map_name, agent=agent, episodes=12, engine=engine, plot=False,
            out=str(tmp_path / engine), **PPO_TINY, **extra,
        )  # fmt: skip
        runs[engine] = train(config).run_dir
    reference, batched = runs["pettingzoo"], runs["batched"]
    assert metrics_without_wall(batched) == metrics_without_wall(reference)
    assert len(metrics_without_wall(reference)) == 1 + 12
    ref = torch.load(reference / "checkpoint.pt", weights_only=True)["training"]["learner"]
    got = torch.load(batched / "checkpoint.pt", weights_only=True)
    assert "positions" in got["worlds"], "the batched run stepped the batched env"
    learned = got["training"]["learner"]
    for net in ("actor", "critic"):
        assert ref[net].keys() == learned[net].keys()
        assert all(torch.equal(v, learned[net][k]) for k, v in ref[net].items()), net


@pytest.mark.parametrize(
    ("agent", "map_name", "envs"), [("ippo", "simple_1", 1), ("mappo", "fleet_corridor", 2)]
)
@pytest.mark.slow
def test_a_member_of_a_ppo_batch_trains_as_its_run_alone(tmp_path, agent, map_name, envs):
    """Three simulations as one batch of the batched engine (``train_simulations``, what
    ``reproduce`` runs; members leave as they finish): each member's episodes and greedy
    result are those of its own ``warehouse train`` run with the same settings, its weights
    to float rounding; the members' seeds give them weights of their own."""
    from trainers.engines.batched import SimulationSpec, train_simulations
    from trainers.worlds import WorldSpec

    config = TrainConfig(
        map=map_name, agent=agent, episodes=10, envs=envs, engine="batched", plot=False,
        **PPO_TINY,
    )  # fmt: skip
    specs = [SimulationSpec(WorldSpec.of(config), seed) for seed in (0, 1, 2)]
    results = {r.spec.seed: r for r in train_simulations(specs, config)}
    assert sorted(results) == [0, 1, 2]
    for seed, result in results.items():
        alone = train(config.replace(seed=seed, out=str(tmp_path / str(seed))))
        assert_member_is_its_run(result, alone.run_dir, alone.summary["greedy"])
    first, second = results[0].network, results[1].network
    assert any(not torch.equal(first[k], second[k]) for k in first)


def test_ppo_on_many_worlds_numbers_their_episodes_and_counts_every_worlds_steps(tmp_path):
    """``envs = 4``: the episodes of the four worlds are numbered in the order they end, each
    row's env steps those of all four worlds so far (a multiple of 4), the summary's those of
    the run's episodes."""
    config = TrainConfig(map="simple_1", agent="ippo", episodes=20, envs=4, plot=False,
                         out=str(tmp_path / "r"), **PPO_TINY)  # fmt: skip
    run = train(config)
    rows = list(csv.DictReader((run.run_dir / "metrics.csv").open()))
    assert [int(r["episode"]) for r in rows] == list(range(1, 21))
    steps = [int(r["env_steps"]) for r in rows]
    assert all(s % 4 == 0 for s in steps) and steps == sorted(steps)
    per_world = sum(int(r["steps"]) for r in rows)
    assert per_world <= steps[-1], "every world's steps are counted"
    summary = run.summary
    assert summary["engine"] == "ppo" and summary["env_steps"] == steps[-1]


@pytest.mark.slow
def test_ippo_on_a_layout_source_extends_exactly_and_is_graded_on_validation_layouts(tmp_path, cli):
    """IPPO on generated layouts (the agnostic observation, 4 worlds, a level each episode):
    a run of 12 episodes extended to 24 with ``--resume --episodes`` equals a run of 24,
    metrics and every saved tensor (the episodes that ended after the 12th in its last batch
    wait in the checkpoint); the summary grades the policy on validation layouts, and
    ``evaluate --layouts`` takes the run."""
    flags = ["--agent", "ippo", "--layouts", "generated:4x4:p1:w0", "--observation",
             "agnostic", "--observation-max", "4x4:p1", "--envs", "4", "--frames-per-batch",
             "40", "--batch-size", "16", "--ppo-epochs", "2", "--hidden", "16", "--max-steps",
             "20", "--quiet", "--no-plot"]  # fmt: skip
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert cli("train", *flags, "--episodes", "24", "--out", whole)[0] == 0
    assert cli("train", *flags, "--episodes", "12", "--out", part)[0] == 0
    kept = torch.load(part / "checkpoint.pt", weights_only=True)["unlogged"]
    code, _, err = cli("train", "--resume", part, "--episodes", "24")
    assert code == 0, err
    assert metrics_without_wall(part) == metrics_without_wall(whole)
    ref = torch.load(whole / "checkpoint.pt", weights_only=True)["training"]["learner"]
    got = torch.load(part / "checkpoint.pt", weights_only=True)["training"]["learner"]
    for net in ("actor", "critic"):
        assert all(torch.equal(v, got[net][k]) for k, v in ref[net].items())
    summary = json.loads((whole / "summary.json").read_text())
    assert summary["engine"] == "ppo" and summary["validation"]["episodes"] > 0
    code, out, err = cli("evaluate", whole, "--layouts", "generated:4x4:p1:w0", "--split", "test")
    assert code == 0 and "optimally performed" in out, err
    assert kept, "episodes that ended after the 12th wait in the checkpoint"


def test_ppo_on_one_robot_is_ippo_and_its_policy_loads_back(tmp_path):
    run = train(TrainConfig(map="simple_1", agent="ippo", episodes=3, out=str(tmp_path / "r"),
                            **PPO_TINY)).run_dir  # fmt: skip
    data = torch.load(run / "checkpoint.pt", weights_only=False)
    assert data["kind"] == "ppo" and data["agent"] == "ippo"
    agent = load_agent(run)
    world = agent.world()
    obs, _ = world.reset()
    actions = agent.act(world, obs)
    logits = agent.network(torch.as_tensor(obs["robot_0"])[None])
    assert actions == {"robot_0": int(logits.argmax())}, "greedy: the most probable move"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["network_layers"] == [30, 16, 4]


@pytest.mark.slow
def test_a_killed_ppo_run_resumes_exactly(tmp_path, monkeypatch):
    path = tmp_path / "two_rooms.txt"
    path.write_text(TWO_ROOMS)
    base = dict(map=str(path), agent="mappo", episodes=8, checkpoint_every=2, **PPO_TINY)
    whole = train(TrainConfig(**base, out=str(tmp_path / "whole"))).run_dir
    real_save = trainers.engines.worlds_loop.save_checkpoint
    saved = []

    def ctrl_c_after_the_second_checkpoint(path, payload):
        real_save(path, payload)
        saved.append(payload["episodes"])
        if len(saved) == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(
        trainers.engines.worlds_loop, "save_checkpoint", ctrl_c_after_the_second_checkpoint
    )
    with pytest.raises(KeyboardInterrupt):
        train(TrainConfig(**base, out=str(tmp_path / "cut")))
    monkeypatch.undo()
    assert 0 < saved[-1] < 8
    resume(tmp_path / "cut")
    assert metrics_without_wall(tmp_path / "cut") == metrics_without_wall(whole)
    a = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)
    b = torch.load(whole / "checkpoint.pt", weights_only=False)
    for part in ("actor", "critic"):
        ours, theirs = a["training"]["learner"][part], b["training"]["learner"][part]
        assert all(torch.equal(ours[k], theirs[k]) for k in ours), part


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"agent": "mappo", "map": "simple_1"}, "agent = mappo's critic reads the team's state"),
        ({"agent": "ippo", "target": "hard"}, "target is not used by agent = ippo"),
        ({"agent": "mappo", "buffer_size": 50}, "buffer_size is not used by agent = mappo"),
        ({"agent": "dqn", "ppo_epochs": 3}, "ppo_epochs is not used by agent = dqn"),
        ({"agent": "dqn", "mixing_state": "world"}, "dqn has neither"),
        ({"agent": "ippo", "mixing_state": "world"}, "ippo has neither"),
        ({"agent": "mappo", "clip_epsilon": 0.0}, "clip_epsilon"),
        ({"agent": "mappo", "gae_lambda": 1.5}, "gae_lambda"),
        ({"agent": "ippo", "network": "cnn"}, "network = cnn reads the agnostic observation"),
    ],
)
def test_bad_ppo_input_is_one_line(tmp_path, cli, changes, message):
    config = {"map": "fleet_corridor", **changes}
    with pytest.raises(ConfigError, match=message):
        train(TrainConfig(**config, out=str(tmp_path / "r"), quiet=True))
    flags = [x for k, v in config.items() for x in (f"--{k.replace('_', '-')}", str(v))]
    code, _, err = cli("train", *flags, "--out", tmp_path / "c", "--quiet")
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err
    assert not (tmp_path / "c").exists(), "nothing is written for a bad config"


#: The ppo preset as docs/FLEETS.md states it (written out, not read from the code).
PPO = {"hidden": 128, "hidden_layers": 2, "activation": "relu", "lr": 3e-4, "gamma": 0.99,
       "gae_lambda": 0.9, "frames_per_batch": 1000, "batch_size": 200, "ppo_epochs": 10,
       "max_steps": 100}  # fmt: skip


@pytest.mark.slow
def test_the_ppo_preset_serves_the_actor_critics_only(tmp_path, cli):
    config = TrainConfig.preset("ppo", agent="mappo", map="fleet_3").validate()
    assert {k: getattr(config, k) for k in PPO} == PPO
    changed = {k for k, v in config.to_dict().items() if v != getattr(TrainConfig(), k)}
    assert changed == set(PPO) | {"agent", "map"}
    for args, message in [
        (["--agent", "dqn", "--preset", "ppo"], "the ppo preset is for agent = ippo or mappo"),
        (["--agent", "mappo", "--preset", "fleets"], "the fleets preset is for agent = dqn"),
    ]:
        code, _, err = cli("train", "--map", "fleet_3", *args, "--out", tmp_path / "r")
        assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err
    # the fleets suite: the preset sets its actor-critic rows; its Q-learners' rows are
    # refused it, and keep the suite's own preset when only actor-critics are chosen
    fleet = ["reproduce", "--suite", "fleets", "--seeds", "1", "--episodes", "1", "--jobs", "1"]
    code, _, err = cli(*fleet, "--experiments", "7,19", "--preset", "ppo", "--out", tmp_path / "q")
    assert code == 2 and "these fleets experiments train dqn" in err, err
    code, _, err = cli(*fleet, "--experiments", "19", "--preset", "ppo", "--out", tmp_path / "p")
    assert code == 0, err
    settings = json.loads((tmp_path / "p" / "settings.json").read_text())
    assert {k: settings["ppo_agent"][k] for k in PPO} == PPO
    assert (settings["agent"]["target"], settings["agent"]["agent_id"]) == ("soft", True)
    # a file of Q-learner settings with actor-critic rows only would go unused: refused
    qmix = Path(__file__).parents[2] / "examples/grids/search/fleet6-qmix-world-4-worlds.toml"
    for rows in ("13", "19,20"):
        code, _, err = cli(*fleet, "--experiments", rows, "--config", qmix, "--out",
                           tmp_path / "c")  # fmt: skip
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert f"its settings are the Q-learners', and experiments {rows} train" in err, err
    assert not (tmp_path / "c").exists(), "refused before anything is written"


@pytest.mark.slow
def test_the_fleet_suites_actor_critic_rows_train_as_batches_written_as_simulations(tmp_path):
    """Experiments of ippo and mappo in ``reproduce --suite fleets``: each experiment's seeds
    train as one batch of the batched engine; each simulation gives the episodes and greedy
    result of the run ``warehouse train`` makes with the rows' settings (to float rounding,
    here exactly), written as a simulation file the results, the report and ``warehouse
    evaluate`` read like the Q-learners' (a batch killed after a checkpoint resumes exactly:
    tests/trainers/test_leaving.py)."""
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions, suite

    table = suite("fleets")
    ids = [
        i for i, x in table.items() if x.map == "fleet_corridor" and x.agent in ("ippo", "mappo")
    ]
    assert [table[i].agent for i in ids] == ["ippo", "mappo"]
    small = TrainConfig(agent="ippo", **{**PPO_TINY, "frames_per_batch": 60, "max_steps": 30})
    options = ReproduceOptions(
        ids, suite="fleets", seeds=2, episodes=8, out=tmp_path / "f", jobs=1, ppo_agent=small,
        checkpoint_every=2,
    )  # fmt: skip
    results = reproduce(options, progress=lambda line: None)
    ceiling = warehouse.gamma_ceiling("fleet_corridor", small.gamma).total_return
    for row in results["experiments"]:
        assert row["gamma"] == small.gamma and row["ceiling_return"] == ceiling
        assert row["simulations"] == 2 and row["mean_env_steps"] > 0
    out = tmp_path / "f"
    for e in ids:
        for seed in (0, 1):
            sim = json.loads((out / "simulations" / f"exp{e}-seed{seed}.json").read_text())
            assert sim["simulations_in_batch"] == 2
            alone = train(
                small.replace(agent=table[e].agent, map="fleet_corridor", vision=5, seed=seed,
                              episodes=8, out=str(tmp_path / f"alone-{e}-{seed}"))
            )  # fmt: skip
            with open(alone.run_dir / "metrics.csv", newline="") as handle:
                rows = list(csv.DictReader(handle))
            assert sim["returns"] == [float(r["return"]) for r in rows]
            assert sim["steps"] == [int(r["steps"]) for r in rows]
            assert sim["env_steps"] == alone.summary["env_steps"]
            assert sim["greedy"] == alone.summary["greedy"]
            assert sim["learning_episodes"] > 0, "the learner learnt in some episodes"
        agent = load_agent(out / "simulations" / f"exp{e}-seed0.pt")
        assert agent.config.agent == table[e].agent and agent.kind == "ppo"
        world = agent.world()
        observations, _ = world.reset(seed=0)
        assert set(agent.act(world, observations)) == set(world.agents)
    text = (out / "results.md").read_text()
    assert "Settings of the actor-critic rows: the thesis's except" in text
    assert "| fleet_corridor | 2 | ippo |" in text and "| fleet_corridor | 2 | mappo |" in text

    assert not list((out / "checkpoints").glob("*.pt")), "a finished batch keeps no checkpoint"


@pytest.mark.slow
def test_the_larger_fleets_rows_train_ippo_over_16_worlds_and_four_times_the_episodes(tmp_path):
    """Experiments 13 and 14 of the fleets suite (fleet_6, fleet_8) train IPPO with the
    actor-critic rows' settings over 16 batched worlds and four times ``--episodes``: each
    simulation is the run ``warehouse train`` makes with those settings, episode for episode;
    a folder written before these rows had their own settings continues only if it holds
    none of their simulations (they were QMIX's)."""
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions, suite

    x = suite("fleets")[13]
    assert (x.map, x.agent, x.envs, x.episodes_scale) == ("fleet_6", "ippo", 16, 4)
    small = TrainConfig(agent="ippo", **{**PPO_TINY, "frames_per_batch": 320, "max_steps": 12})
    options = ReproduceOptions(
        [13, 19], suite="fleets", seeds=1, episodes=2, out=tmp_path / "f", jobs=1,
        ppo_agent=small,
    )  # fmt: skip
    lines: list[str] = []
    results = reproduce(options, progress=lines.append)
    row, other = results["experiments"]
    assert (row["agent"], row["episodes"], row["simulations"]) == ("ippo", 8, 1)
    assert (other["map"], other["episodes"]) == ("fleet_corridor", 2)
    text = (tmp_path / "f" / "results.md").read_text()
    episodes = "Episodes per simulation: 2 (the thesis's: 500); experiment 13: 8 over 16 worlds."
    assert episodes in text
    sim = json.loads((tmp_path / "f" / "simulations" / "exp13-seed0.json").read_text())
    saved = torch.load(tmp_path / "f" / "simulations" / "exp13-seed0.pt", weights_only=False)
    assert (saved["config"]["envs"], saved["config"]["episodes"]) == (16, 8)
    alone = train(
        small.replace(map="fleet_6", vision=5, seed=0, envs=16, episodes=8,
                      out=str(tmp_path / "alone"))
    )  # fmt: skip
    with open(alone.run_dir / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(sim["returns"]) == 8
    assert sim["returns"] == [float(r["return"]) for r in rows]
    assert sim["greedy"] == alone.summary["greedy"]

    settings_file = tmp_path / "f" / "settings.json"
    old = json.loads(settings_file.read_text())
    del old["large_fleets"]  # as written before the rows had their own settings
    settings_file.write_text(json.dumps(old))
    with pytest.raises(ConfigError, match="experiments 13 and 14 as QMIX trained them"):
        reproduce(options, progress=lambda line: None)
    for path in (tmp_path / "f" / "simulations").glob("exp13-*"):
        path.unlink()  # experiment 19's stay: not theirs
    # an interrupted batch of theirs, of any seed (here one past --seeds), is refused too
    checkpoints = tmp_path / "f" / "checkpoints"
    checkpoints.mkdir(exist_ok=True)
    (checkpoints / "batch-old.pt").write_bytes(b"")
    (checkpoints / "batch-old.json").write_text(json.dumps({"simulations": [[13, 7]]}))
    with pytest.raises(ConfigError, match="experiments 13 and 14 as QMIX trained them"):
        reproduce(options, progress=lambda line: None)
    for path in checkpoints.glob("batch-old.*"):
        path.unlink()
    rerun = dataclasses.replace(options, episodes=1, out=tmp_path / "f")
    with pytest.raises(ConfigError, match="other settings"):  # --episodes 1 is not 2
        reproduce(rerun, progress=lambda line: None)
    reproduce(options, progress=lambda line: None)  # no simulation of theirs: it continues
    assert json.loads(settings_file.read_text()) == {**old, "large_fleets": [
        ["fleet_6", "ippo", 16, 4], ["fleet_8", "ippo", 16, 4]]}  # fmt: skip
    lines.clear()
    reproduce(options, progress=lines.append)  # and its own simulations are not refused
    assert lines[-1] == "2 simulations: 2 already finished, 0 to run"


@pytest.mark.slow
def test_ippo_with_the_cnn_extends_exactly_and_plays_one_robot_and_a_fleet(tmp_path, cli):
    """``network = cnn``: the actor (and IPPO's per-robot critic) is the CNN over the agnostic
    view; on generated layouts a run extended from 12 to 24 episodes equals a run of 24
    (metrics and every tensor), ``evaluate --layouts`` grades it; on a fleet (four layers in
    the view) the saved policy loads and plays greedily."""
    flags = ["--agent", "ippo", "--network", "cnn", "--layouts", "generated:4x4:p1:w0",
             "--observation", "agnostic", "--observation-max", "4x4:p1", "--envs", "4",
             "--frames-per-batch", "40", "--batch-size", "16", "--ppo-epochs", "2", "--hidden",
             "16", "--max-steps", "20", "--conv-channels", "4", "--quiet", "--no-plot"]  # fmt: skip
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert cli("train", *flags, "--episodes", "24", "--out", whole)[0] == 0
    assert cli("train", *flags, "--episodes", "12", "--out", part)[0] == 0
    assert cli("train", "--resume", part, "--episodes", "24")[0] == 0
    assert metrics_without_wall(part) == metrics_without_wall(whole)
    ref = torch.load(whole / "checkpoint.pt", weights_only=True)
    got = torch.load(part / "checkpoint.pt", weights_only=True)
    assert ref["network"]["c1_weight"].shape == (1, 4, 3, 3, 3), "the CNN is the actor"
    assert "c1_weight" in ref["training"]["learner"]["critic"], "and IPPO's critic"
    for net in ("actor", "critic"):
        learned = got["training"]["learner"][net]
        assert all(torch.equal(v, learned[k]) for k, v in ref["training"]["learner"][net].items())
    code, out, err = cli("evaluate", whole, "--layouts", "generated:4x4:p1:w0", "--split",
                         "test", "--json")  # fmt: skip
    assert code == 0 and json.loads(out)["episodes"] > 0, err
    with pytest.raises(ConfigError, match="dueling = true is not built for agent = ippo"):
        TrainConfig(agent="ippo", dueling=True).validate()
    fleet = train(TrainConfig(agent="ippo", network="cnn", map="fleet_corridor",
                              observation="agnostic", observation_max="4x13:p2", envs=2,
                              episodes=2, conv_channels=4, out=str(tmp_path / "f"),
                              **PPO_TINY))  # fmt: skip
    agent = load_agent(fleet.run_dir)
    assert agent.network is not None and fleet.summary["engine"] == "ppo"
    world = agent.world()
    observations, _ = world.reset(seed=0)
    assert set(agent.act(world, observations)) == set(world.agents)
