"""Finished members leave a batch: the members that stay learn what they learned with the
finished ones still in it (up to float rounding), and a batch killed after members left
resumes bit-identical to one that was not; members of one world or of several (their worlds
leave with them), of the Q-learners and of the actor-critics."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict

import pytest
import torch

from trainers import TrainConfig
from trainers.actor_critic import PPOLearner
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.q_learner import Learner
from trainers.worlds import ManyMapsSpec, WorldSpec

#: One worker runs this file, so each batch's run with members leaving is made once.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("leaving")]

#: Three maps of different observation widths and piece counts (the widest, simple_3, is
#: not the last to finish, so the batch keeps a width wider than its remaining members');
#: complex_2 runs on alone for about 1,000 steps, past two of the exploration's blocks of
#: 512 undrawn numbers, so its generator's state after leaving is used.
MIXED = (
    [SimulationSpec(WorldSpec(m, 3, max_steps=200), seed) for m, seed in
     [("simple_1", 3), ("simple_3", 4), ("complex_2", 5)]],
    TrainConfig(episodes=12, max_steps=200, buffer_size=200, batch_size=20),
)  # fmt: skip
#: Three QMIX seeds on a tiny map of three robots, whose episodes vary in length (the
#: mixers' parameters leave with their members).
TINY_FLEET = "generated-2x4-p2-r3-w0-s2"
FLEET = (
    [SimulationSpec(WorldSpec(TINY_FLEET, max_steps=60), seed) for seed in (0, 1, 2)],
    TrainConfig(agent="qmix", episodes=30, max_steps=60, buffer_size=200, batch_size=32),
)
#: Members of W = 2 worlds each (S simulations x E worlds): their worlds leave with them.
WORLDS = (MIXED[0], MIXED[1].replace(envs=2, episodes=8))
#: The actor-critics: IPPO seeds on one map (members of one world), MAPPO seeds on the tiny
#: fleet over two worlds each (its critic's and the actor's parameters, Adam's moments and
#: each member's generators leave with it).
PPO_SMALL = dict(frames_per_batch=48, batch_size=16, ppo_epochs=2, hidden=16)
IPPO = (
    [SimulationSpec(WorldSpec("simple_1", 3, max_steps=100), seed) for seed in (0, 1, 2)],
    TrainConfig(agent="ippo", episodes=12, max_steps=100, **PPO_SMALL),
)
MAPPO = (
    [SimulationSpec(WorldSpec(TINY_FLEET, max_steps=60), seed) for seed in (0, 1, 2)],
    TrainConfig(agent="mappo", episodes=10, max_steps=60, envs=2, **PPO_SMALL),
)
#: Layout sources: each member's worlds draw a new level every episode from its own stream
#: (its pool its own: the batch's pool keeps every member's levels, their ids and cells, as
#: members leave), for a Q-learner over two worlds each and an actor-critic.
SOURCE = dict(
    layouts="generated:4x4:p1:w0", observation="agnostic", observation_max="4x4:p1",
    max_steps=30,
)  # fmt: skip
LAYOUTS_DQN = TrainConfig(agent="dqn", episodes=16, envs=2, update_every=2, buffer_size=200,
                          batch_size=16, **SOURCE)  # fmt: skip
LAYOUTS_IPPO = TrainConfig(
    agent="ippo", episodes=12, **SOURCE, **{**PPO_SMALL, "frames_per_batch": 12}
)
BATCHES = {
    "dqn, layout source, two worlds each": (
        [SimulationSpec(ManyMapsSpec.of(LAYOUTS_DQN.replace(seed=s)), s) for s in (0, 1, 2)],
        LAYOUTS_DQN,
    ),
    "ippo, layout source": (
        [SimulationSpec(ManyMapsSpec.of(LAYOUTS_IPPO.replace(seed=s)), s) for s in (0, 1, 2)],
        LAYOUTS_IPPO,
    ),
    "one robot, mixed maps": MIXED,
    "qmix fleet": FLEET,
    "two worlds each": WORLDS,
    "ippo": IPPO,
    "mappo, two worlds each": MAPPO,
}

#: The fields of an episode row decided by actions (a float rounding of the loss may move
#: ``mean_loss`` in its last digits; these would change if a member's state were mixed up).
DISCRETE = ("episode", "total_return", "steps", "pieces", "reached_goal", "epsilon", "env_steps")


_LEFT: dict[str, dict[int, object]] = {}


def _members_leaving(name: str) -> dict[int, object]:
    """Batch ``name`` trained with finished members leaving (the default), by seed; made
    once per worker and shared by the tests below."""
    if name not in _LEFT:
        specs, config = BATCHES[name]
        _LEFT[name] = {r.spec.seed: r for r in train_simulations(specs, config)}
    return _LEFT[name]


def _sha(state: dict[str, torch.Tensor]) -> str:
    data = b"".join(state[k].detach().contiguous().numpy().tobytes() for k in sorted(state))
    return hashlib.sha256(data).hexdigest()


def _batch_sizes(monkeypatch) -> list[int]:
    """Record the members of every learning update (the learner itself is not changed)."""
    sizes: list[int] = []
    update, ppo_update = Learner.update, PPOLearner.update

    def recorded(self, memory, n_updates, learning=None):
        if n_updates:
            sizes.append(self.net.members)
        return update(self, memory, n_updates, learning)

    def ppo_recorded(self, batch, keep=None, learning=None):
        sizes.append(self.members)
        return ppo_update(self, batch, keep, learning)

    monkeypatch.setattr(Learner, "update", recorded)
    monkeypatch.setattr(PPOLearner, "update", ppo_recorded)
    return sizes


@pytest.mark.parametrize("name", sorted(BATCHES))
def test_finished_members_leave_and_the_others_learn_what_they_did(name, monkeypatch):
    specs, config = BATCHES[name]
    sizes = _batch_sizes(monkeypatch)
    stayed = {r.spec.seed: r for r in train_simulations(specs, config, leave_finished=False)}
    assert set(sizes) == {3}
    sizes.clear()
    _LEFT.pop(name, None)  # this run records its batch sizes
    left = _members_leaving(name)
    assert sizes[0] == 3 and sizes[-1] == 1  # the last member learns alone
    assert sizes == sorted(sizes, reverse=True)  # members only ever leave
    for seed, result in left.items():
        before = stayed[seed]
        assert [[getattr(r, f) for f in DISCRETE] for r in result.rows] == [
            [getattr(r, f) for f in DISCRETE] for r in before.rows
        ]
        assert result.greedy == before.greedy and result.env_steps == before.env_steps
        losses = [r.mean_loss for r in result.rows if r.mean_loss == r.mean_loss]
        expected = [r.mean_loss for r in before.rows if r.mean_loss == r.mean_loss]
        assert losses == pytest.approx(expected, rel=1e-5)
        for key, value in result.network.items():
            assert value.shape == before.network[key].shape  # the member's own width
            torch.testing.assert_close(value, before.network[key], rtol=1e-4, atol=1e-5)


class Stop(Exception):
    """Raised from a callback: the batch stops there, as a killed process would."""


@pytest.mark.parametrize("name", sorted(BATCHES))
def test_a_batch_stopped_after_members_left_resumes_bit_identical(name, tmp_path):
    specs, config = BATCHES[name]
    # the reference checkpoints nowhere, at the default interval: checkpoints change nothing
    reference = _members_leaving(name)
    config = config.replace(checkpoint_every=1)
    checkpoint = tmp_path / "batch.pt"
    finished: dict[int, object] = {}
    stopped_with: list[list[int]] = []

    def stop_after_members_left(i, row, updates) -> None:
        if finished and checkpoint.exists():
            members = torch.load(checkpoint, weights_only=False)["members"]
            if len(members) < len(specs):  # a checkpoint written after members left
                stopped_with.append(members)
                raise Stop

    with pytest.raises(Stop):
        train_simulations(
            specs,
            config,
            on_finish=lambda result: finished.setdefault(result.spec.seed, result),
            on_episode=stop_after_members_left,
            checkpoint=checkpoint,
        )
    assert stopped_with and 0 < len(finished) < len(specs)
    resumed = train_simulations(specs, config, checkpoint=checkpoint)
    # a simulation finished before the stop is not trained or reported again
    assert not set(finished) & {r.spec.seed for r in resumed}
    results = {**finished, **{r.spec.seed: r for r in resumed}}
    assert sorted(results) == sorted(reference)
    for seed, result in results.items():
        expected = reference[seed]
        assert json.dumps([asdict(r) for r in result.rows]) == json.dumps(
            [asdict(r) for r in expected.rows]
        )
        assert _sha(result.network) == _sha(expected.network)
        assert result.greedy == expected.greedy
    assert not checkpoint.exists()
