"""The fleet learners on the one Learner: each loss against a hand computation on a fixed batch
of team rows, robot ids, the team rows themselves, and refusals."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from trainers import ConfigError, TrainConfig
from trainers.learner import Learner
from trainers.memory import make_memory
from trainers.mixers import MemberMixers
from trainers.network import QNetwork, RobotQ

ROBOTS, WIDTH, MEMBERS = 2, 3, 2


def team_batch(rows: int, seed: int = 0) -> TensorDict:
    """Random team rows ``[rows, S]`` in the layout of trainers/engines/fleet_rows.py."""
    g = torch.Generator().manual_seed(seed)
    shape = (rows, MEMBERS, ROBOTS)
    acted = torch.rand(shape, generator=g) < 0.8
    robot_terminated = (torch.rand(*shape, 1, generator=g) < 0.3) & acted.unsqueeze(-1)
    robot_done = robot_terminated | (torch.rand(*shape, 1, generator=g) < 0.1) & acted[..., None]
    robot_reward = torch.randn(*shape, 1, generator=g) * 10 * acted.unsqueeze(-1)
    alive = acted & ~robot_terminated.squeeze(-1)
    done = torch.rand(rows, MEMBERS, 1, generator=g) < 0.3
    return TensorDict(
        {
            "observation": torch.rand(*shape, WIDTH, generator=g) * acted.unsqueeze(-1),
            "action": torch.randint(4, shape, generator=g),
            "mask": acted,
            "next": {
                "observation": torch.rand(*shape, WIDTH, generator=g),
                "mask": alive,
                "reward": robot_reward.sum(-2),
                "done": done,
                "terminated": done & ~alive.any(-1, keepdim=True),
                "robot_reward": robot_reward,
                "robot_done": robot_done,
                "robot_terminated": robot_terminated,
            },
        },
        [rows, MEMBERS],
    )


def drawn_rows(seed: int, size: int, batch: int) -> torch.Tensor:
    """The rows the per-simulation sampler draws for a member with replay seed ``seed``."""
    return torch.randint(size, (batch,), generator=torch.Generator().manual_seed(seed))


def adam_step(params, loss, lr):
    optimiser = torch.optim.Adam(params, lr=lr)
    optimiser.zero_grad()
    loss.backward()
    optimiser.step()


def config_for(agent: str, **extra) -> TrainConfig:
    return TrainConfig(
        agent=agent, gamma=0.9, lr=0.01, batch_size=16, buffer_size=64, hidden=8, **extra
    )


def test_independent_robots_loss_is_each_acting_robots_dqn_loss():
    config = config_for("dqn")
    net = QNetwork([WIDTH] * MEMBERS, [0, 1], config.hidden)
    learner = Learner(config, net, ROBOTS)
    plain = [net.member(i) for i in range(MEMBERS)]
    data = team_batch(40)
    memory = make_memory(64, [7, 8])
    memory.extend(data)
    losses = learner.update(memory, 1)
    for i, seed in enumerate([7, 8]):
        b = data[drawn_rows(seed, 40, 16), i]  # [16] team rows, robots last
        q_net = plain[i]
        with torch.no_grad():
            nxt = q_net(b["next", "observation"]).max(-1).values  # [16, n]
            term = b["next", "robot_terminated"].squeeze(-1).float()
            y = b["next", "robot_reward"].squeeze(-1) + 0.9 * (1 - term) * nxt
        q = q_net(b["observation"]).gather(-1, b["action"].unsqueeze(-1)).squeeze(-1)
        acted = b["mask"].float()
        loss = (((y - q) ** 2) * acted).sum() / acted.sum()
        assert float(losses[0, i]) == pytest.approx(loss.item(), rel=1e-5)
        adam_step(q_net.parameters(), loss, 0.01)
        for a, p in zip(net.member(i).parameters(), q_net.parameters()):
            assert torch.allclose(a, p, atol=1e-6)


def test_vdn_loss_is_the_summed_team_value_against_the_team_target():
    config = config_for("vdn", target="hard", target_interval=1000)
    net = QNetwork([WIDTH] * MEMBERS, [0, 1], config.hidden)
    learner = Learner(config, net, ROBOTS, seeds=[0, 1])
    plain = [net.member(i) for i in range(MEMBERS)]
    data = team_batch(40, seed=1)
    memory = make_memory(64, [7, 8])
    memory.extend(data)
    losses = learner.update(memory, 1)
    for i, seed in enumerate([7, 8]):
        b = data[drawn_rows(seed, 40, 16), i]
        q_net = plain[i]
        with torch.no_grad():  # the target network starts as a copy of the online one
            best = q_net(b["next", "observation"]).max(-1).values * b["next", "mask"]
            y = b["next", "reward"].squeeze(-1) + 0.9 * (
                1 - b["next", "terminated"].squeeze(-1).float()
            ) * best.sum(-1)
        q = q_net(b["observation"]).gather(-1, b["action"].unsqueeze(-1)).squeeze(-1)
        team = (q * b["mask"]).sum(-1)
        loss = ((y - team) ** 2).mean()
        assert float(losses[0, i]) == pytest.approx(loss.item(), rel=1e-5)
        adam_step(q_net.parameters(), loss, 0.01)
        for a, p in zip(net.member(i).parameters(), q_net.parameters()):
            assert torch.allclose(a, p, atol=1e-6)


def qmix_by_hand(mixer, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """QMIX (Rashid et al. 2018, Eq. and Fig. 2) from a TorchRL QMixer's weights:
    ``q`` [B, n], ``state`` [B, n * D] -> [B]."""
    w1 = (state @ mixer.hyper_w_1.weight.T + mixer.hyper_w_1.bias).abs().reshape(-1, ROBOTS, 32)
    b1 = state @ mixer.hyper_b_1.weight.T + mixer.hyper_b_1.bias
    hidden = F.elu(torch.einsum("bn,bne->be", q, w1) + b1)
    w_final = (state @ mixer.hyper_w_final.weight.T + mixer.hyper_w_final.bias).abs()
    first, last = mixer.V[0], mixer.V[2]
    v = torch.relu(state @ first.weight.T + first.bias) @ last.weight.T + last.bias
    return (hidden * w_final).sum(-1) + v.squeeze(-1)


def test_qmix_loss_is_the_monotonic_mix_against_the_team_target():
    config = config_for("qmix", target="hard", target_interval=1000)
    net = QNetwork([WIDTH] * MEMBERS, [0, 1], config.hidden)
    learner = Learner(config, net, ROBOTS, seeds=[0, 1])
    mixers = learner.loss.mixer_network.module.mixers
    data = team_batch(40, seed=2)
    memory = make_memory(64, [7, 8])
    memory.extend(data)
    plain = [net.member(i) for i in range(MEMBERS)]
    frozen = [[p.detach().clone() for p in m.parameters()] for m in mixers]
    losses = learner.update(memory, 1)
    for i, seed in enumerate([7, 8]):
        b = data[drawn_rows(seed, 40, 16), i]
        q_net, mixer = plain[i], mixers[i]
        with torch.no_grad():  # the mixer as it was before the update
            for p, saved in zip(mixer.parameters(), frozen[i]):
                p.copy_(saved)
            best = q_net(b["next", "observation"]).max(-1).values * b["next", "mask"]
            nxt = qmix_by_hand(mixer, best, b["next", "observation"].flatten(-2))
            y = (
                b["next", "reward"].squeeze(-1)
                + 0.9 * (1 - b["next", "terminated"].squeeze(-1).float()) * nxt
            )
            q = q_net(b["observation"]).gather(-1, b["action"].unsqueeze(-1)).squeeze(-1)
            team = qmix_by_hand(mixer, q * b["mask"], b["observation"].flatten(-2))
        loss = ((y - team) ** 2).mean()
        assert float(losses[0, i]) == pytest.approx(loss.item(), rel=1e-5)


def test_qmix_members_have_their_own_mixers_seeded_by_their_seeds():
    a = MemberMixers("qmix", [0, 1], ROBOTS, WIDTH)
    b = MemberMixers("qmix", [1, 5], ROBOTS, WIDTH)
    first = [torch.cat([p.flatten() for p in m.parameters()]) for m in a.mixers]
    second = [torch.cat([p.flatten() for p in m.parameters()]) for m in b.mixers]
    assert not torch.equal(first[0], first[1])
    assert torch.equal(first[1], second[0]), "a member's mixer depends on its seed only"


def test_robot_ids_are_appended_one_hot():
    net = QNetwork([WIDTH + ROBOTS], [0], 8)
    q = RobotQ(net, ROBOTS, agent_id=True)
    obs = torch.rand(1, 5, ROBOTS, WIDTH)
    by_hand = torch.cat([obs, torch.eye(ROBOTS).expand(1, 5, ROBOTS, ROBOTS)], dim=-1)
    assert torch.equal(q(obs), net(by_hand.reshape(1, -1, WIDTH + ROBOTS)).reshape(1, 5, 2, 4))
    mask = torch.tensor([[[True, False]] * 5])
    assert (q(obs, mask)[..., 1, :] == 0).all()


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"agent": "vdn", "double": True, "target": "hard"}, "double = true is for agent = dqn"),
        ({"agent": "dqn", "mixing_embed": 8}, "mixing_embed is used by agent = qmix"),
        ({"agent": "tabular", "agent_id": True}, "agent_id is not used by agent = tabular"),
        ({"agent": "qmix", "mixing_embed": 0}, "mixing_embed must be an integer >= 1"),
        ({"agent": "iql"}, "agent must be one of dqn, vdn, qmix, tabular"),
    ],
)
def test_fleet_config_refusals(fields, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig(**fields).validate()


@pytest.mark.parametrize("agent", ["vdn", "qmix"])
def test_team_learners_refuse_a_single_robot_world(agent, tmp_path):
    from trainers import train

    with pytest.raises(ConfigError, match=f"agent = {agent} learns a team value"):
        train(TrainConfig(agent=agent, map="simple_1", out=str(tmp_path / "r"), quiet=True))
    assert not (tmp_path / "r").exists()
