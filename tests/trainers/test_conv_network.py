"""The network options: the CNN over the agnostic view (``network = "cnn"``) and the dueling
output layer (``dueling``): their arithmetic written out in numpy, members independent in a
batch, runs deterministic and resumable, bad settings refused."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch

import warehouse
from trainers import TrainConfig
from trainers.config import ConfigError
from trainers.conv_network import ConvQNetwork
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.kinds import load_agent
from trainers.network import QNetwork
from trainers.runs.checkpoint import load_checkpoint
from trainers.training import resume, train
from trainers.worlds import WorldSpec

from .test_many_maps import metrics, tiny_config


def _conv_numpy(image: np.ndarray, weight: np.ndarray, bias: np.ndarray, stride: int):
    """``image`` ``[B, I, R, C]``, ``weight`` ``[O, I, 3, 3]``: a valid 3x3 cross-correlation,
    tap by tap."""
    batch, _, rows, cols = image.shape
    out_r, out_c = (rows - 3) // stride + 1, (cols - 3) // stride + 1
    out = np.zeros((batch, weight.shape[0], out_r, out_c)) + bias[None, :, None, None]
    for dr in range(3):
        for dc in range(3):
            rows_at = slice(dr, dr + stride * out_r, stride)
            patch = image[:, :, rows_at, dc : dc + stride * out_c : stride]
            out += np.einsum("bihw,oi->bohw", patch, weight[:, :, dr, dc])
    return out


def _forward_numpy(net: ConvQNetwork, i: int, obs: np.ndarray) -> np.ndarray:
    """Member ``i`` on ``obs`` ``[B, D]``: the layers of docs/RULES.md 10.4 (layer after layer,
    each R x C row-major), two convolutions, the flattened channels then the extra inputs."""
    p = {k: v.detach().double().numpy() for k, v in net.state_dict().items()}
    layers, rows, cols = net.view
    cells = layers * rows * cols
    image = obs[:, :cells].reshape(-1, layers, rows, cols)
    h = np.maximum(_conv_numpy(image, p["c1_weight"][i], p["c1_bias"][i], 1), 0)
    h = np.maximum(_conv_numpy(h, p["c2_weight"][i], p["c2_bias"][i], 2), 0)
    x = np.concatenate([h.reshape(len(obs), -1), obs[:, cells:]], axis=1)
    return _mlp_numpy(p, "head.", net.head.depth, i, x, net.head.dueling)


def _mlp_numpy(p: dict, prefix: str, depth: int, i: int, x: np.ndarray, dueling: bool):
    """Member ``i``'s ReLU MLP; with ``dueling`` its last layer is V then the advantages."""
    for k in range(1, depth + 1):
        x = x @ p[f"{prefix}w{k}"][i] + p[f"{prefix}b{k}"][i]
        if k < depth:
            x = np.maximum(x, 0)
    if dueling:
        value, advantages = x[:, :1], x[:, 1:]
        x = value + advantages - advantages.mean(axis=1, keepdims=True)
    return x


def test_each_member_computes_its_convolutions_as_written_out_in_numpy():
    view = (3, 7, 9)  # not square: a swapped row and column would not fit
    width = 3 * 7 * 9 + 2
    net = ConvQNetwork([width] * 3, [5, 6, 7], view, channels=4, hidden=8, hidden_layers=2)
    with torch.no_grad():  # nonzero biases, so they are checked too
        for name, value in net.named_parameters():
            if "bias" in name or name.startswith("head.b"):
                value.copy_(torch.randn_like(value) * 0.1)
    obs = torch.rand(3, 5, width)
    q = net(obs)
    assert q.shape == (3, 5, 4)
    for i in range(3):
        expected = _forward_numpy(net, i, obs[i].double().numpy())
        assert np.allclose(q[i].detach().numpy(), expected, atol=1e-5), i
        plain = net.member(i)(obs[i])  # the greedy module: nn.Conv2d and nn.Linear copies
        assert torch.allclose(plain, q[i], atol=1e-6), i
    assert net(obs[:, 0]).shape == (3, 4), "one observation per member"
    other = ConvQNetwork([width] * 3, [5, 9, 7], view, channels=4, hidden=8, hidden_layers=2)
    fresh = ConvQNetwork([width] * 3, [5, 6, 7], view, channels=4, hidden=8, hidden_layers=2)
    assert torch.equal(other(obs)[0], fresh(obs)[0]), "a member's weights are its own seed's"
    assert not torch.equal(other(obs)[1], fresh(obs)[1])


@pytest.mark.parametrize("network", ["mlp", "cnn"])
def test_a_dueling_layer_adds_the_state_value_to_the_centred_advantages(network):
    view, width = (3, 5, 5), 3 * 25 + 1
    if network == "cnn":
        net = ConvQNetwork([width] * 2, [1, 2], view, 4, 8, 5, 1, "relu", dueling=True)
        mlp, prefix = net.head, "head."
    else:
        net = mlp = QNetwork([width] * 2, [1, 2], 8, 5, 2, "relu", dueling=True)
        prefix = ""
    last = mlp.w2 if network == "cnn" else mlp.w3
    assert last.shape[-1] == 6, "V and 5 advantages"
    assert net.n_actions == 5
    with torch.no_grad():
        for name, value in net.named_parameters():
            if re.search(r"(bias|b\d+)$", name):
                value.copy_(torch.randn_like(value))
    obs = torch.rand(2, 6, width)
    q = net(obs)
    assert q.shape == (2, 6, 5)
    p = {k: v.detach().double().numpy() for k, v in net.state_dict().items()}
    for i in range(2):
        x = obs[i].double().numpy()
        if network == "cnn":
            expected = _forward_numpy(net, i, x)
        else:
            expected = _mlp_numpy(p, prefix, mlp.depth, i, x, True)
        assert np.allclose(q[i].detach().numpy(), expected, atol=1e-5), i
        assert torch.allclose(net.member(i)(obs[i]), q[i], atol=1e-6), "the greedy copy"
    plain = QNetwork([width] * 2, [1, 2], 8, 5, 2, "relu")
    assert plain.w3.shape[-1] == 5, "no dueling: one output per action"


def test_a_dueling_run_saves_and_loads_its_policy(tmp_path):
    run = train(tiny_config(tmp_path / "d", dueling=True, episodes=20)).run_dir
    data = load_checkpoint(run)
    assert data["network"]["w2"].shape[-1] == 5, "V and four advantages"
    agent = load_agent(run)
    x = torch.rand(3, data["n_inputs"])
    net = QNetwork([data["n_inputs"]], [0], 32, 4, 1, "relu", dueling=True)
    net.load_state_dict(data["network"])
    assert agent.network(x).shape == (3, 4)
    assert torch.equal(agent.network(x), net.member(0)(x))


def test_a_view_too_small_or_an_input_too_short_is_refused():
    with pytest.raises(ValueError, match="at least 5x5"):
        ConvQNetwork([40], [0], (3, 3, 3))
    with pytest.raises(ValueError, match="3 x 5x5 cells"):
        ConvQNetwork([70], [0], (3, 5, 5))


@pytest.mark.slow
def test_a_many_maps_run_with_the_cnn_is_deterministic_resumes_and_evaluates(tmp_path):
    config = tiny_config(tmp_path / "a", network="cnn", conv_channels=4, episodes=40)
    first = train(config)
    data = load_checkpoint(first.run_dir)
    assert {"c1_weight", "c2_weight", "head.w1"} <= set(data["network"])
    assert data["n_inputs"] == 3 * 7 * 7 + 1, "the 4x4 maximum's 7x7 view, then the carried count"
    assert first.summary["network_layers"] == [148, 4, 4, 32, 4]
    short = train(config.replace(out=str(tmp_path / "b"), episodes=20)).run_dir
    resume(short, episodes=40)
    assert metrics(short) == metrics(first.run_dir), "resumed exactly"
    for key, value in data["network"].items():
        assert torch.equal(value, load_checkpoint(short)["network"][key]), key
    agent = load_agent(first.run_dir)
    world = warehouse.parallel_env(
        map=warehouse.layout_source(config.layouts).layout(3), observation="agnostic",
        observation_max=config.observation_max,
    )  # fmt: skip
    obs, _ = world.reset(seed=0)
    x = torch.as_tensor(np.stack(list(obs.values())))
    net = ConvQNetwork([148], [0], (3, 7, 7), 4, 32, 4, 1, "relu")
    net.load_state_dict(data["network"])
    assert torch.equal(agent.network(x), net.member(0)(x)), "the saved policy is what plays"


@pytest.mark.slow
def test_cnn_members_of_one_batch_learn_as_they_would_alone():
    config = TrainConfig(
        observation="agnostic", observation_max="5x5:p3", network="cnn", conv_channels=4,
        hidden=16, episodes=6, buffer_size=200, batch_size=16, activation="relu", lr=0.001,
    )  # fmt: skip
    specs = [
        SimulationSpec(WorldSpec("simple_1", 3, max_steps=60, observation="agnostic",
                                 observation_max="5x5:p3"), seed)
        for seed in (0, 1)
    ]  # fmt: skip
    together = train_simulations(specs, config)
    assert together[0].rows != together[1].rows, "seeds differ"
    for spec, result in zip(specs, together):
        alone = train_simulations([spec], config)[0]
        assert [r.total_return for r in result.rows] == [r.total_return for r in alone.rows]
        assert [r.steps for r in result.rows] == [r.steps for r in alone.rows]
        assert result.greedy == alone.greedy


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"network": "cnn"}, "network = cnn reads the agnostic observation's view"),
        ({"network": "rnn"}, "network must be one of mlp, cnn"),
        ({"conv_channels": 8}, "conv_channels is read by network = cnn only"),
        ({"network": "cnn", "observation": "agnostic", "conv_channels": 0},
         "conv_channels must be an integer >= 1"),
        ({"network": "cnn", "observation": "agnostic", "observation_max": "2x3:p1"},
         "observation_max must be at least 3x3, got 2x3:p1"),
    ],
)  # fmt: skip
def test_bad_network_settings_are_refused_in_one_line(changes, message, cli, tmp_path):
    with pytest.raises(ConfigError, match=message):
        TrainConfig(**changes).validate()
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in changes.items()]
    code, out, err = cli("train", "--map", "simple_1", *flags, "--out", tmp_path / "run")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "run").exists()
