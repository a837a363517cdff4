"""The fleet learners on the one Learner: each loss against a hand computation on a fixed batch
of team rows, robot ids, the team rows themselves, and refusals."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from tensordict import TensorDict

from trainers import ConfigError, TrainConfig
from trainers.memory import make_memory
from trainers.mixers import MemberQMixer
from trainers.network import QNetwork, RobotQ
from trainers.q_learner import Learner

ROBOTS, WIDTH, MEMBERS = 2, 3, 2
ROWS = 8  # batch_size 16 transitions = 8 team rows of 2 robots
STATE = 11  # the world state's width in the rows of a "world" mixer


def team_batch(rows: int, seed: int = 0) -> TensorDict:
    """Random team rows ``[rows, S]`` in the layout of trainers/engines/rows.py."""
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
                "state": torch.rand(rows, MEMBERS, STATE, generator=g),
            },
            "state": torch.rand(rows, MEMBERS, STATE, generator=g),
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
        b = data[drawn_rows(seed, 40, ROWS), i]  # [8] team rows, robots last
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
        b = data[drawn_rows(seed, 40, ROWS), i]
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


def qmix_by_hand(w, i: int, q: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """QMIX (Rashid et al. 2018): member ``i``'s mixer from the stacked weights ``w``, for
    ``q`` [B, n] and ``state`` [B, n * D] (or the world's [B, STATE]) -> [B]."""

    def linear(name, x):
        weight, bias = w.layer(name)
        return x @ weight[i] + bias[i, 0]

    w1 = linear("w1", state).abs().reshape(-1, ROBOTS, 32)
    hidden = F.elu(torch.einsum("bn,bne->be", q, w1) + linear("b1", state))
    v = linear("v2", torch.relu(linear("v1", state))).squeeze(-1)
    return (hidden * linear("final", state).abs()).sum(-1) + v


def _mixer_input(b: TensorDict, state: str, skip: int, nxt: bool) -> torch.Tensor:
    """What the hypernetworks read, taken from the rows by hand: the world's state, or each
    robot's observation from column ``skip`` on, concatenated."""
    rows = b["next"] if nxt else b
    if state == "world":
        return rows["state"]
    return rows["observation"][..., skip:].flatten(-2)


@pytest.mark.parametrize(
    "state, skip, width",
    [
        ("observations", 0, ROBOTS * WIDTH),
        ("compact", 1, ROBOTS * (WIDTH - 1)),
        ("world", 0, STATE),
    ],
)
def test_qmix_loss_is_the_monotonic_mix_against_the_team_target(state, skip, width):
    """With ``mixing_state = "compact"`` the hypernetworks read each robot's observation
    without its first ``vision_columns`` (here 1) columns; with "world" the rows' world
    state (``"state"``, ``("next", "state")``)."""
    config = config_for("qmix", target="hard", target_interval=1000, mixing_state=state)
    net = QNetwork([WIDTH] * MEMBERS, [0, 1], config.hidden)
    learner = Learner(config, net, ROBOTS, seeds=[0, 1], vision_columns=1, state_width=STATE)
    assert learner.loss.mixer_network.module.state_weight.shape[1] == width
    mixer = learner.loss.mixer_network.module
    data = team_batch(40, seed=2)
    memory = make_memory(64, [7, 8])
    memory.extend(data)
    plain = [net.member(i) for i in range(MEMBERS)]
    before = copy.deepcopy(mixer)
    losses = learner.update(memory, 1)
    for i, seed in enumerate([7, 8]):
        b = data[drawn_rows(seed, 40, ROWS), i]
        q_net = plain[i]
        with torch.no_grad():
            best = q_net(b["next", "observation"]).max(-1).values * b["next", "mask"]
            nxt = qmix_by_hand(before, i, best, _mixer_input(b, state, skip, nxt=True))
            y = (
                b["next", "reward"].squeeze(-1)
                + 0.9 * (1 - b["next", "terminated"].squeeze(-1).float()) * nxt
            )
            q = q_net(b["observation"]).gather(-1, b["action"].unsqueeze(-1)).squeeze(-1)
            team = qmix_by_hand(before, i, q * b["mask"], _mixer_input(b, state, skip, nxt=False))
        loss = ((y - team) ** 2).mean()
        assert float(losses[0, i]) == pytest.approx(loss.item(), rel=1e-5)


def test_member_mixers_are_torchrls_qmixer_seeded_per_member():
    from torchrl.modules.models.multiagent import QMixer

    from trainers.keys import MIXER_SEED

    seeds = [3, 8]
    members = MemberQMixer(seeds, ROBOTS, WIDTH, embed=16)
    q = torch.randn(MEMBERS, 5, ROBOTS, 1)
    obs = torch.rand(MEMBERS, 5, ROBOTS, WIDTH)
    together = members(q, obs)
    for i, seed in enumerate(seeds):
        torch.manual_seed(seed + MIXER_SEED)
        theirs = QMixer((ROBOTS * WIDTH,), 16, ROBOTS, device="cpu")
        expected = theirs(q[i], obs[i].flatten(-2))  # [5, 1]
        assert torch.allclose(together[i], expected, atol=1e-5)
    again = MemberQMixer([8], ROBOTS, WIDTH, embed=16)
    assert torch.equal(again.layer("w1")[0][0], members.layer("w1")[0][1]), "its seed only"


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
        ({"agent": "vdn", "mixing_state": "observations"}, "qmix's mixer or agent = mappo's"),
        ({"agent": "dqn", "mixing_state": "world"}, "critic; dqn has neither"),
        ({"agent": "qmix", "mixing_state": "global"}, "mixing_state must be one of compact"),
        (
            {"agent": "qmix", "pieces_array": False, "position": False},
            "mixing_state = 'compact' reads each robot's pieces array and position",
        ),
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


def test_a_checkpoint_of_the_older_qmix_mixer_layout_is_refused_in_one_line():
    """Before ``mixing_state`` the mixer held one parameter per hypernetwork (``w1_weight``,
    ...); such a checkpoint cannot be loaded into the fused layout, and says so."""
    from trainers.runs.checkpoint import CheckpointError

    learner = Learner(config_for("qmix"), QNetwork([WIDTH] * MEMBERS, [0, 1], 8), ROBOTS, [0, 1])
    state = learner.state_dict()
    state["loss"] = {k.replace("state_weight", "w1_weight"): v for k, v in state["loss"].items()}
    with pytest.raises(CheckpointError, match="layout before mixing_state"):
        learner.load_state_dict(state)
    learner.load_state_dict(learner.state_dict())  # its own layout loads


def test_greedy_play_appends_the_robot_ids_that_training_appends():
    """One rule for the robot-id input: training (every robot's row) and greedy play (the
    live robots' rows only) append the same one-hot index to a robot's observation."""
    from trainers.network import robot_ids, with_robot_ids

    assert robot_ids(True, 3) == 3 and robot_ids(True, 1) == 0 and robot_ids(False, 3) == 0
    obs = torch.rand(2, 3, 4)  # [S, n, D]
    trained = with_robot_ids(obs, robot_ids(True, 3))
    by_hand = torch.cat([obs, torch.eye(3).expand(2, 3, 3)], dim=-1)
    assert torch.equal(trained, by_hand)
    live = torch.tensor([0, 2])  # robot 1 has left
    assert torch.equal(with_robot_ids(obs[0, live], 3, live), by_hand[0, live])
    assert with_robot_ids(obs, 0) is obs
