"""The TorchRL pipeline: specs, the network, exploration, the TD target and every option."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, check_env_specs, set_exploration_type

from trainers import ConfigError, TrainConfig
from trainers.exploration import ThesisEpsilonGreedy
from trainers.factories import (
    flatten_transitions,
    make_env,
    make_loss,
    make_model,
    make_optimizer,
)


@pytest.mark.parametrize("map_name, n_robots", [("simple_3", 1), ("fleet_3", 3)])
def test_wrapped_env_passes_check_env_specs_with_pinned_keys(map_name, n_robots):
    env = make_env(TrainConfig(map=map_name, n_robots=n_robots))
    check_env_specs(env)
    td = env.rollout(5)
    assert td["robot", "observation"].shape[-2:] == (
        n_robots,
        env.observation_spec["robot", "observation"].shape[-1],
    )
    assert td["robot", "action"].shape[-1] == n_robots
    assert td["next", "robot", "reward"].shape[-2:] == (n_robots, 1)
    for key in ("done", "terminated", "truncated"):
        assert ("next", "robot", key) in td.keys(True)
    for key in ("position", "carrying", "blocked", "bumped", "steps"):
        assert ("robot", "info", key) in td.keys(True)
    assert (("robot", "mask") in td.keys(True)) == (n_robots > 1)


def test_thesis_network_is_32_50_4_sigmoid_xavier():
    config = TrainConfig()
    env = make_env(config)
    net, actor, _ = make_model(config, env)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(32, 50), (50, 4)]
    assert any(isinstance(m, torch.nn.Sigmoid) for m in net.modules())
    assert not isinstance(list(net.children())[-1], torch.nn.Sigmoid), "linear output"
    for m in linears:
        bound = math.sqrt(6 / (m.in_features + m.out_features))
        assert m.weight.abs().max() <= bound and m.weight.abs().max() > 0.8 * bound
        assert torch.all(m.bias == 0)
    again, _, _ = make_model(config, env)
    assert all(
        torch.equal(a, b) for a, b in zip(net.state_dict().values(), again.state_dict().values())
    )
    other, _, _ = make_model(config.replace(seed=1), env)
    assert not torch.equal(other[0].weight, net[0].weight), "the seed changes the init"
    td = actor(env.reset())
    assert td["robot", "action_value"].shape == (1, 4)


def test_network_width_follows_the_environment():
    for map_name, vision, width in [("complex_4", 3, 33), ("simple_1", 0, 3), ("complex_2", 5, 79)]:
        config = TrainConfig(map=map_name, vision=vision)
        net, _, _ = make_model(config, make_env(config))
        assert net[0].in_features == width


def _explore_td(step: int, action: int = 2) -> TensorDict:
    return TensorDict(
        {
            "robot": TensorDict(
                {
                    "action": torch.tensor([action]),
                    "info": TensorDict({"steps": torch.tensor([float(step)])}, [1]),
                },
                [1],
            )
        },
        [],
    )


def test_epsilon_schedule_three_phases_step_by_step():
    module = ThesisEpsilonGreedy(4, capacity=3, eps_init=0.9, eps_decay=0.5, eps_min=0.2, seed=0)
    seen = []
    # episode 1: 4 steps; the memory (3 transitions) fills during it
    for t in range(4):
        seen.append(module(_explore_td(t))["epsilon"].item())
    assert seen == [1.0, 1.0, 1.0, pytest.approx(0.9)], "random until the memory is full"
    # episode 2 starts: episode 1 ended with the memory full -> decay once
    assert module(_explore_td(0))["epsilon"].item() == pytest.approx(0.45)
    module(_explore_td(1))
    assert module(_explore_td(0))["epsilon"].item() == pytest.approx(0.225)
    assert module(_explore_td(0))["epsilon"].item() == pytest.approx(0.2), "the floor"
    assert module(_explore_td(0))["epsilon"].item() == pytest.approx(0.2)
    assert int(module.episodes) == 4 and int(module.transitions) == 9


def test_epsilon_zero_is_greedy_and_one_is_random_and_deterministic_mode_is_greedy():
    greedy = ThesisEpsilonGreedy(4, capacity=0, eps_init=0.0, eps_min=0.0)
    assert all(greedy(_explore_td(1, 3))["robot", "action"].item() == 3 for _ in range(50))
    rand = ThesisEpsilonGreedy(4, capacity=10**9, seed=1)
    actions = {rand(_explore_td(1, 3))["robot", "action"].item() for _ in range(200)}
    assert actions == {0, 1, 2, 3}
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert all(rand(_explore_td(1, 3))["robot", "action"].item() == 3 for _ in range(20))


def _batch(n_obs=2):
    """Three transitions: terminated, truncated, not done."""
    obs = torch.tensor([[0.0, 1.0], [1.0, 0.0], [1.0, 1.0]])
    nxt = torch.tensor([[1.0, 1.0], [0.0, 1.0], [1.0, 0.0]])
    return TensorDict(
        {
            "observation": obs,
            "action": torch.tensor([0, 1, 2]),
            "next": {
                "observation": nxt,
                "reward": torch.tensor([[10.0], [-1.0], [-11.0]]),
                "done": torch.tensor([[True], [True], [False]]),
                "terminated": torch.tensor([[True], [False], [False]]),
            },
        },
        [3],
    )


def _fixed_loss(config, n_obs=2):
    from trainers.factories import make_network

    net = make_network(config, n_obs)
    from tensordict.nn import TensorDictModule, TensorDictSequential
    from torchrl.modules import QValueModule

    actor = TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical"),
    )
    loss, updater = make_loss(config, actor)
    return net, loss, updater


def test_td_target_against_a_hand_computation():
    config = TrainConfig(gamma=0.5)
    net, loss, _ = _fixed_loss(config)
    batch = _batch()
    with torch.no_grad():
        q = net(batch["observation"])
        q_next = net(batch["next", "observation"]).max(-1).values
    r = batch["next", "reward"].squeeze(-1)
    y = torch.stack([r[0], r[1] + 0.5 * q_next[1], r[2] + 0.5 * q_next[2]])
    chosen = q[torch.arange(3), batch["action"]]
    expected = ((y - chosen) ** 2).mean()
    assert loss(batch.clone())["loss"].item() == pytest.approx(expected.item(), rel=1e-5)
    # the thesis's terminal step limit: no bootstrap on the truncated transition
    y_thesis = torch.stack([r[0], r[1], r[2] + 0.5 * q_next[2]])
    terminal = batch.clone()
    terminal["next", "terminated"] = terminal["next", "done"]
    assert loss(terminal)["loss"].item() == pytest.approx(
        ((y_thesis - chosen) ** 2).mean().item(), rel=1e-5
    )


def test_flatten_drops_finished_robots_and_applies_the_truncation_switch():
    config = TrainConfig(map="fleet_3", max_steps=3)
    env = make_env(config)
    td = env.rollout(3)
    flat = flatten_transitions(td, truncation_as_terminal=False)
    assert flat.batch_size[0] == int(td["robot", "mask"].sum())
    assert not flat["next", "terminated"].any() and flat["next", "done"][-3:].all()
    thesis = flatten_transitions(td, truncation_as_terminal=True)
    assert thesis["next", "terminated"][-3:].all()


def _update(loss, optimiser, updater, batch):
    value = loss(batch.clone())["loss"]
    optimiser.zero_grad()
    value.backward()
    optimiser.step()
    if updater is not None:
        updater.step()


def test_target_none_has_no_target_network():
    _, loss, updater = _fixed_loss(TrainConfig(target="none"))
    assert updater is None and not loss.delay_value


def test_hard_target_copies_every_c_updates():
    config = TrainConfig(target="hard", target_interval=3)
    net, loss, updater = _fixed_loss(config)
    optimiser = make_optimizer(config, loss)
    target = loss.target_value_network_params
    online = loss.value_network_params
    first = target.clone()
    for i in range(1, 7):
        _update(loss, optimiser, updater, _batch())
        same = (target == online).all()
        assert bool(same) == (i % 3 == 0), i
        if i < 3:
            assert (target == first).all(), "unchanged between copies"


def test_soft_target_moves_by_tau():
    config = TrainConfig(target="soft", tau=0.25)
    _, loss, updater = _fixed_loss(config)
    optimiser = make_optimizer(config, loss)
    before = loss.target_value_network_params.clone()
    _update(loss, optimiser, updater, _batch())
    online = loss.value_network_params
    expected = before.apply(lambda t: t * 0.75) + online.apply(lambda t: t * 0.25)
    for key, value in loss.target_value_network_params.items(True, True):
        assert torch.allclose(value, expected[key], atol=1e-6)


def test_double_dqn_uses_the_online_argmax_with_target_values():
    base = TrainConfig(target="hard", target_interval=1000, gamma=0.9)
    for double in (False, True):
        config = base.replace(double=double)
        net, loss, updater = _fixed_loss(config)
        # make the target network different from the online one
        with torch.no_grad():
            for p in loss.target_value_network_params.values(True, True):
                p.mul_(-1.5)
        batch = _batch()
        with torch.no_grad():
            q = net(batch["observation"])
            online = net(batch["next", "observation"])
            with loss.target_value_network_params.to_module(loss.value_network):
                target_q = net(batch["next", "observation"])
        assert not torch.allclose(target_q, online)
        if double:
            nxt = target_q.gather(-1, online.argmax(-1, keepdim=True)).squeeze(-1)
        else:
            nxt = target_q.max(-1).values
        r = batch["next", "reward"].squeeze(-1)
        not_term = (~batch["next", "terminated"]).squeeze(-1).float()
        y = r + 0.9 * not_term * nxt
        chosen = q[torch.arange(3), batch["action"]]
        expected = ((y - chosen) ** 2).mean().item()
        assert loss(batch.clone())["loss"].item() == pytest.approx(expected, rel=1e-5), double


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"lr": 0}, "lr must be a number in (0.0, inf)"),
        ({"lr": -0.1}, "lr must be a number in (0.0, inf)"),
        ({"gamma": 1.5}, "gamma must be a number in [0.0, 1.0]"),
        ({"eps_min": -0.1}, "eps_min must be a number in [0.0, 1.0]"),
        ({"eps_init": 2.0}, "eps_init must be a number in [0.0, 1.0]"),
        ({"vision": 2}, "vision must be 0 or a positive odd integer"),
        ({"vision": -3}, "vision must be an integer >= 0"),
        ({"batch_size": 20_000}, "batch_size (20000) must not exceed buffer_size (10000)"),
        ({"target": "polyak"}, "target must be one of none, hard, soft"),
        ({"agent": "ppo"}, "agent must be one of dqn, tabular"),
        ({"double": True}, "double = true needs a target network"),
        ({"episodes": 0}, "episodes must be an integer >= 1"),
        ({"tau": 0.0}, "tau must be a number in (0.0, 1.0]"),
    ],
)
def test_bad_config_values_name_the_field(changes, message):
    with pytest.raises(ConfigError) as info:
        TrainConfig(**changes).validate()
    assert message in str(info.value)


def test_unknown_fields_are_rejected(tmp_path):
    from trainers import load_toml

    path = tmp_path / "c.toml"
    path.write_text('map = "simple_1"\nlearning_rate = 0.1\n')
    with pytest.raises(ConfigError, match="unknown config field 'learning_rate'"):
        load_toml(path)
    path.write_text("map = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(path)
    with pytest.raises(ConfigError, match="unknown config field"):
        TrainConfig().replace(bogus=1)
