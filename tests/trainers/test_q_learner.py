"""The one learner and what every engine shares: network, schedule, acting policy, memory,
the "updates due" rule and the DQN update, each against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from trainers import ConfigError, TrainConfig
from trainers.exploration import ThesisPolicy
from trainers.memory import make_memory
from trainers.network import QNetwork
from trainers.q_learner import Learner, updates_due
from trainers.schedule import ThesisSchedule

# -- the network ---------------------------------------------------------------------------


def test_thesis_network_is_32_50_4_sigmoid_xavier_seeded():
    net = QNetwork([32], [0], 50)
    assert net.layers == [32, 50, 4]
    plain = net.member(0)
    linears = [m for m in plain if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(32, 50), (50, 4)]
    assert isinstance(plain[1], torch.nn.Sigmoid) and isinstance(plain[-1], torch.nn.Linear)
    for m in linears:
        bound = math.sqrt(6 / (m.in_features + m.out_features))
        assert 0.8 * bound < m.weight.abs().max() <= bound
        assert torch.all(m.bias == 0)
    x = torch.rand(7, 32)
    expected = plain[2](torch.sigmoid(plain[0](x)))
    assert torch.allclose(net(x.unsqueeze(0))[0], expected, atol=1e-6)
    assert torch.equal(QNetwork([32], [0]).w1, net.w1), "same seed, same weights"
    assert not torch.equal(QNetwork([32], [1]).w1, net.w1), "the seed changes the init"


def test_members_are_independent_networks_and_padding_changes_nothing():
    net = QNetwork([32, 6, 3], [0, 1, 2])
    x = torch.rand(3, 7, 32)
    x[1, :, 6:] = 0
    x[2, :, 3:] = 0
    q = net(x)
    for i, width in enumerate([32, 6, 3]):
        assert torch.allclose(net.member(i)(x[i, :, :width]), q[i], atol=1e-6)
    assert not net.w1[1, 6:].any() and not net.w1[2, 3:].any()
    alone = QNetwork([6], [1])
    assert torch.equal(alone.w1[0], net.w1[1, :6]), "a member's init depends on its seed only"
    assert all(torch.equal(alone.state_dict()[k], v) for k, v in net.member_state(1).items())


# -- the schedule and the acting policy -----------------------------------------------------


def test_schedule_three_phases_step_by_step():
    schedule = ThesisSchedule(1, capacity=3, eps_init=0.9, eps_decay=0.5, eps_min=0.2)
    seen = []
    for _ in range(4):  # episode 1: 4 steps; the memory (3 transitions) fills during it
        seen.append(float(schedule.epsilon()[0]))
        schedule.record(1)
    assert seen == [1.0, 1.0, 1.0, 0.9], "random until the memory is full"
    expected = [0.45, 0.225, 0.2, 0.2]  # x 0.5 after each episode, floor 0.2
    for value in expected:
        schedule.end_episodes(np.array([True]))
        assert schedule.epsilon()[0] == pytest.approx(value)
    assert schedule.episodes[0] == 4 and schedule.transitions[0] == 4


def test_schedule_members_and_fleets_count_their_own_transitions():
    schedule = ThesisSchedule(2, capacity=4, eps_init=0.5, eps_decay=0.5, eps_min=0.1)
    schedule.record(np.array([3, 1]))  # member 0: a fleet of 3 live robots
    schedule.record(np.array([3, 1]))
    assert schedule.epsilon().tolist() == [0.5, 1.0]
    schedule.end_episodes(np.array([True, True]))
    assert schedule.epsilon().tolist() == [0.25, 1.0], "no decay before the memory is full"


def _policy(robots=1, members=1, capacity=3, **kwargs):
    net = QNetwork([2] * members, list(range(members)), 4)
    schedule = ThesisSchedule(members, capacity, **kwargs)
    return ThesisPolicy(net, schedule, [10 + i for i in range(members)], robots)


def _td(steps, members=1, robots=1):
    n = members * robots
    shape = [members] if members > 1 else []
    inner = [robots] if members == 1 else []
    return TensorDict(
        {
            "observation": torch.rand(*shape, *inner, 2) if shape or inner else torch.rand(2),
            "steps": torch.full((*shape, *inner), steps),
        },
        shape,
    ), n


def test_policy_follows_the_schedule_and_detects_episodes_from_the_step_counter():
    policy = _policy(capacity=3, eps_init=0.9, eps_decay=0.5, eps_min=0.2)
    seen = []
    for t in [0, 1, 2, 3, 0, 1, 0, 0]:
        td, _ = _td(t)
        seen.append(round(float(policy(td)["epsilon"]), 6))
    assert seen == [1.0, 1.0, 1.0, 0.9, 0.45, 0.45, 0.225, 0.2]
    assert policy.schedule.episodes[0] == 3 and policy.calls == 8


def test_policy_is_greedy_at_epsilon_zero_random_at_one_and_greedy_when_deterministic():
    greedy = _policy(capacity=0, eps_init=0.0, eps_min=0.0)
    td, _ = _td(1)
    q = greedy.net(td["observation"].reshape(1, 1, 2))
    assert all(int(greedy(td.clone())["action"]) == int(q.argmax()) for _ in range(30))
    random = _policy(capacity=10**9)
    assert {int(random(_td(1)[0])["action"]) for _ in range(200)} == {0, 1, 2, 3}
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert all(int(random(td.clone())["action"]) == int(q.argmax()) for _ in range(20))


def test_a_members_exploration_stream_does_not_depend_on_the_batch():
    alone, together = _policy(members=1, capacity=10**9), _policy(members=3, capacity=10**9)
    together.generators[0].manual_seed(10)
    seq_alone, seq_together = [], []
    for t in range(600):  # crosses a block refill
        seq_alone.append(int(alone(_td(t % 7)[0])["action"]))
        seq_together.append(int(together(_td(t % 7, members=3)[0])["action"][0]))
    assert seq_alone == seq_together


# -- memory, sampling and the updates-due rule ----------------------------------------------


def _memory_with_tagged_rows(rows=50, seeds=(5, 6, 7)):
    members = len(seeds)
    memory = make_memory(1000, list(seeds))
    tag = torch.arange(members).float().expand(rows, members)
    memory.extend(
        TensorDict(
            {
                "observation": tag.unsqueeze(-1).repeat(1, 1, 2),
                "row": torch.arange(rows)[:, None].expand(rows, members).clone(),
            },
            [rows, members],
        )
    )
    return memory


def test_per_simulation_sampling_draws_each_members_own_rows_from_its_own_generator():
    memory = _memory_with_tagged_rows()
    draws = memory.sample(40)
    assert draws.shape == (3, 40)
    for i, seed in enumerate((5, 6, 7)):
        assert (draws["observation"][i] == i).all(), "member i sees only its own column"
        expected = torch.randint(50, (40,), generator=torch.Generator().manual_seed(seed))
        assert torch.equal(draws["row"][i], expected), "its own generator, uniform rows"


@pytest.mark.parametrize(
    "before, added, capacity, per_step, expected",
    [
        (0, [1, 1, 1], 5, 1, 0),
        (3, [1, 1, 1], 5, 1, 2),  # full after the 2nd and 3rd steps
        (3, [1, 1, 1], 5, 4, 8),
        (10, [3, 2], 11, 1, 2),  # a fleet: 3 then 2 robot transitions
        (5, [0, 0], 5, 1, 2),  # already full
    ],
)
def test_updates_due_counts_steps_after_which_the_memory_is_full(
    before, added, capacity, per_step, expected
):
    assert updates_due(before, torch.tensor(added), capacity, per_step) == expected


# -- the DQN update --------------------------------------------------------------------------


def _transitions(rows, members, width=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return TensorDict(
        {
            "observation": torch.rand(rows, members, width, generator=g),
            "action": torch.randint(4, (rows, members), generator=g),
            "next": {
                "observation": torch.rand(rows, members, width, generator=g),
                "reward": torch.randn(rows, members, 1, generator=g) * 10,
                "done": torch.rand(rows, members, 1, generator=g) < 0.3,
                "terminated": torch.rand(rows, members, 1, generator=g) < 0.2,
            },
        },
        [rows, members],
    )


def _rows(flat):
    """Flat one-robot transitions ``[rows, S]`` as the memory holds them: team rows of n = 1
    with the entries ``Learner.row_keys`` names."""
    n1 = flat.apply(lambda t: t.unsqueeze(2))
    nxt = n1["next"]
    return TensorDict(
        {
            "observation": n1["observation"],
            "action": n1["action"],
            "next": {
                "observation": nxt["observation"],
                "robot_reward": nxt["reward"],
                "robot_done": nxt["done"],
                "robot_terminated": nxt["terminated"],
            },
        },
        flat.batch_size,
    )


def _plain_update(net, target, batch, gamma, lr, double=False):
    """One DQN update of a plain nn.Sequential, written from the thesis's equations."""
    with torch.no_grad():
        nxt_online = net(batch["next", "observation"])
        nxt_target = target(batch["next", "observation"])
        if double:
            nxt = nxt_target.gather(-1, nxt_online.argmax(-1, keepdim=True)).squeeze(-1)
        else:
            nxt = nxt_target.max(-1).values
        not_terminal = (~batch["next", "terminated"]).squeeze(-1).float()
        y = batch["next", "reward"].squeeze(-1) + gamma * not_terminal * nxt
    q = net(batch["observation"]).gather(-1, batch["action"][:, None]).squeeze(-1)
    loss = ((y - q) ** 2).mean()
    optimiser = torch.optim.Adam(net.parameters(), lr=lr)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()
    return float(loss.detach())


@pytest.mark.parametrize("double", [False, True])
def test_one_update_equals_a_plain_torch_update_of_each_member_on_its_own_minibatch(double):
    config = TrainConfig(
        gamma=0.9, lr=0.01, batch_size=16, buffer_size=64, hidden=8,
        target="hard" if double else "none", target_interval=1000, double=double,
    )  # fmt: skip
    members, seeds = 3, [4, 5, 6]
    net = QNetwork([2] * members, [0, 1, 2], config.hidden)
    learner = Learner(config, net)
    plain = [net.member(i) for i in range(members)]
    plain_targets = [net.member(i) for i in range(members)]
    if double:  # a target network different from the online one, in both computations
        with torch.no_grad():
            for p in learner.loss.target_value_network_params.values(True, True):
                p.mul_(-1.5)
            for target in plain_targets:
                for p in target.parameters():
                    p.mul_(-1.5)
    memory = make_memory(config.buffer_size, seeds)
    data = _transitions(40, members)
    memory.extend(_rows(data))
    losses = learner.update(memory, 1)
    for i, seed in enumerate(seeds):
        rows = torch.randint(40, (16,), generator=torch.Generator().manual_seed(seed))
        batch = data[rows, i]
        target = plain_targets[i] if double else plain[i]  # no target network: itself
        expected = _plain_update(plain[i], target, batch, 0.9, 0.01, double)
        assert float(losses[0, i]) == pytest.approx(expected, rel=1e-5)
        after = net.member(i)
        for a, b in zip(after.parameters(), plain[i].parameters()):
            assert torch.allclose(a, b, atol=1e-6), "the member moved exactly by its own loss"


def test_several_updates_draw_minibatches_as_if_one_by_one():
    config = TrainConfig(batch_size=8, buffer_size=64, hidden=8, lr=0.01)
    together = Learner(config, QNetwork([2], [0], 8))
    apart = Learner(config, QNetwork([2], [0], 8))
    data = _transitions(30, 1)
    m1, m2 = make_memory(64, [3]), make_memory(64, [3])
    m1.extend(_rows(data))
    m2.extend(_rows(data))
    three = together.update(m1, 3)
    one_by_one = torch.cat([apart.update(m2, 1) for _ in range(3)])
    assert torch.equal(three, one_by_one) and together.updates == apart.updates == 3
    for a, b in zip(together.net.parameters(), apart.net.parameters()):
        assert torch.equal(a, b)


def test_learning_mask_freezes_finished_members_loss():
    config = TrainConfig(batch_size=8, buffer_size=64, hidden=8)
    learner = Learner(config, QNetwork([2, 2], [0, 1], 8))
    memory = make_memory(64, [3, 4])
    memory.extend(_rows(_transitions(30, 2)))
    losses = learner.update(memory, 2, torch.tensor([True, False]))
    assert (losses[:, 1] == 0).all() and (losses[:, 0] > 0).all()


def test_no_target_network_by_default_and_hard_copies_every_c_updates():
    assert Learner(TrainConfig(), QNetwork([2], [0])).target_updater is None
    config = TrainConfig(target="hard", target_interval=3, batch_size=8, buffer_size=64)
    learner = Learner(config, QNetwork([2], [0]))
    memory = make_memory(64, [1])
    memory.extend(_rows(_transitions(30, 1)))
    target, online = learner.loss.target_value_network_params, learner.loss.value_network_params
    first = target.clone()
    for i in range(1, 7):
        learner.update(memory, 1)
        assert bool((target == online).all()) == (i % 3 == 0), i
        if i < 3:
            assert (target == first).all(), "unchanged between copies"


def test_soft_target_moves_by_tau():
    config = TrainConfig(target="soft", tau=0.25, batch_size=8, buffer_size=64)
    learner = Learner(config, QNetwork([2, 2], [0, 1]))
    memory = make_memory(64, [1, 2])
    memory.extend(_rows(_transitions(30, 2)))
    before = learner.loss.target_value_network_params.clone()
    learner.update(memory, 1)
    online = learner.loss.value_network_params
    expected = before.apply(lambda t: t * 0.75) + online.apply(lambda t: t * 0.25)
    for key, value in learner.loss.target_value_network_params.items(True, True):
        assert torch.allclose(value, expected[key], atol=1e-6)


def test_non_finite_loss_names_the_simulation():
    from trainers.q_learner import NonFiniteLoss

    config = TrainConfig(batch_size=8, buffer_size=64)
    learner = Learner(config, QNetwork([2, 2], [0, 1]))
    memory = make_memory(64, [1, 2])
    data = _transitions(30, 2)
    data["next", "reward"][:, 1] = float("inf")
    memory.extend(_rows(data))
    with pytest.raises(NonFiniteLoss, match=r"simulation\(s\) \[1\]"):
        learner.update(memory, 1)


def test_learner_state_round_trips():
    config = TrainConfig(target="hard", target_interval=5, batch_size=8, buffer_size=64)
    a = Learner(config, QNetwork([2], [0]))
    memory = make_memory(64, [1])
    memory.extend(_rows(_transitions(30, 1)))
    a.update(memory, 7)
    b = Learner(config, QNetwork([2], [9]))
    b.load_state_dict(a.state_dict())
    assert b.updates == 7 and b.target_updater.counter == a.target_updater.counter
    assert all(torch.equal(x, y) for x, y in zip(a.net.parameters(), b.net.parameters()))


# -- config validation ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"lr": 0}, "lr must be a number in (0.0, inf)"),
        ({"lr": -0.1}, "lr must be a number in (0.0, inf)"),
        ({"gamma": 1.5}, "gamma must be a number in [0.0, 1.0]"),
        ({"eps_min": -0.1}, "eps_min must be a number in [0.0, 1.0]"),
        ({"eps_init": 2.0}, "eps_init must be a number in [0.0, 1.0]"),
        ({"vision": 2}, "vision must be 0 or a positive odd integer"),
        ({"vision": -3}, "vision must be 0 or a positive odd integer"),
        ({"capacity": 0}, "capacity must be an integer >= 1"),
        ({"capacity": 2, "agent": "tabular"}, "the Q-table (agent = tabular) indexes"),
        ({"batch_size": 20_000}, "batch_size (20000) must not exceed buffer_size (10000)"),
        ({"target": "polyak"}, "target must be one of none, hard, soft"),
        ({"agent": "ppo"}, "agent must be one of dqn, vdn, qmix, tabular"),
        ({"engine": "gpu"}, "engine must be one of pettingzoo, batched"),
        ({"double": True}, "double = true needs a target network"),
        ({"double": "no"}, "double must be a boolean (true or false), got 'no'"),
        ({"episodes": 0}, "episodes must be an integer >= 1"),
        ({"tau": 0.0}, "tau must be a number in (0.0, 1.0]"),
        ({"vision": 0, "pieces_array": False, "position": False}, "the observation is empty"),
        ({"agent": "tabular", "target": "hard"}, "target is not used by agent = tabular"),
        ({"agent": "tabular", "lr": 0.1}, "lr is not used by agent = tabular"),
        ({"tabular_lr": 0.5}, "tabular_lr is not used by agent = dqn"),
    ],
)
def test_bad_config_values_name_the_field(changes, message):
    with pytest.raises(ConfigError) as info:
        TrainConfig(**changes).validate()
    assert message in str(info.value)


def test_unknown_fields_bad_toml_and_binary_files_are_rejected(tmp_path):
    from trainers import load_toml

    path = tmp_path / "c.toml"
    path.write_text('map = "simple_1"\nlearning_rate = 0.1\n')
    with pytest.raises(ConfigError, match="unknown config field 'learning_rate'"):
        load_toml(path)
    path.write_text("map = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(path)
    path.write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError, match=f"{path}: not a text file"):
        load_toml(path)
    with pytest.raises(ConfigError, match="unknown config field"):
        TrainConfig().replace(bogus=1)
