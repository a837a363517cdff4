"""TorchRL's multi-agent IQL recipe on a two-robot warehouse fleet (fleet_3).

python examples/torchrl_iql.py [--iters 40] [--frames-per-batch 1000] [--seed 0]

Needs ``pip install -e '.[train]'`` (torchrl). Independent Q-learning: one Q-network
shared by the robots (``MultiAgentMLP``, ``share_params=True``, not centralised), each robot
acting on its own observation, trained with ``DQNLoss`` on grouped keys. It follows
``sota-implementations/multiagent/iql.py`` in pytorch/rl line by line; each ``# recipe:``
comment says where it differs and why (examples/README.md sums them up). Measured here
(2-core CPU, TorchRL 0.15, seed 0, the default 40 x 1000 frames, about 3 minutes): greedy team
return 390, against the team optimum 776. The last line reads
``greedy team return R, team optimum 776``.
"""

import argparse
import warnings

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import EGreedyModule, QValueModule, SafeSequential
from torchrl.modules.models.multiagent import MultiAgentMLP
from torchrl.objectives import DQNLoss, SoftUpdate, ValueEstimators

import warehouse

# TorchRL warns that it was tested with PettingZoo 1.24, and (0.15) that any policy without a
# recurrent part "needs" an InitTracker; neither applies here.
warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
warnings.filterwarnings("ignore", message=".*missing transforms required by the policy")

SETTINGS = dict(map="fleet_3", n_robots=2)
MAX_STEPS = 100  # the recipe's episode length (env.max_steps)


def make_env(seed: int):
    # recipe: VmasEnv(num_envs=frames_per_batch // max_steps) is a batch of simulations on
    # one device; the warehouse is one PettingZoo env, wrapped as it is. finished="stay"
    # keeps both robots in every step (a robot at the goal waits off the grid, reward 0),
    # so the default wrapper (no mask, one "robot" group) sees a fixed set of agents.
    world = warehouse.parallel_env(**SETTINGS, max_steps=MAX_STEPS, finished="stay")
    return PettingZooWrapper(world, categorical_actions=True, seed=seed)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iters", type=int, default=40, help="collect/train iterations (40)")
    parser.add_argument("--frames-per-batch", type=int, default=1000, help="env steps per iter")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    args = parser.parse_args()

    # recipe: 60 000 frames x 500 iterations, 45 epochs of minibatches of 4096, lr 5e-5, for
    # a GPU; scaled to a CPU minute here (fewer frames, smaller minibatches, a faster lr).
    frames_per_batch, n_iters = args.frames_per_batch, args.iters
    total_frames = frames_per_batch * n_iters
    memory_size = frames_per_batch  # as in the recipe: the buffer holds the latest batch
    num_epochs, minibatch_size, lr, max_grad_norm = 10, 100, 1e-3, 40.0
    gamma, tau = 0.9, 0.005

    torch.manual_seed(args.seed)
    env = make_env(args.seed)
    env = TransformedEnv(
        env, RewardSum(in_keys=[env.reward_key], out_keys=[("robot", "episode_reward")])
    )
    # recipe: 200 evaluation episodes in parallel; the world has no randomness, so one
    # greedy episode is the policy's return.
    env_test = make_env(args.seed)

    net = MultiAgentMLP(
        n_agent_inputs=env.observation_spec["robot", "observation"].shape[-1],
        n_agent_outputs=env.full_action_spec["robot", "action"].space.n,
        n_agents=len(env.group_map["robot"]),
        centralised=False,
        share_params=True,
        depth=2,
        num_cells=256,
        activation_class=nn.Tanh,
    )
    module = TensorDictModule(
        net, in_keys=[("robot", "observation")], out_keys=[("robot", "action_value")]
    )
    value_module = QValueModule(
        action_value_key=("robot", "action_value"),
        out_keys=[env.action_key, ("robot", "action_value"), ("robot", "chosen_action_value")],
        spec=env.full_action_spec_unbatched,
        action_space=None,
    )
    qnet = SafeSequential(module, value_module)
    qnet_explore = TensorDictSequential(
        qnet,
        EGreedyModule(
            eps_init=0.3,
            eps_end=0,
            annealing_num_steps=int(total_frames * (1 / 2)),
            action_key=env.action_key,
            spec=env.full_action_spec_unbatched,
        ),
    )

    # recipe: postproc=DoneTransform(reward_key=env.reward_key, done_keys=env.done_keys)
    # copies VMAS's shared done onto each agent. The warehouse already reports
    # ("robot", "done") and ("robot", "terminated") shaped like the reward, and DoneTransform
    # would overwrite those keys of the collector's buffer with expanded views, which makes
    # the second batch fail ("more than one element of the written-to tensor refers to a
    # single memory location"); with finished="stay" the per-robot flags already equal the
    # shared done, so no postproc is needed.
    collector = Collector(
        env, qnet_explore, frames_per_batch=frames_per_batch, total_frames=total_frames
    )
    replay_buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(memory_size),
        sampler=SamplerWithoutReplacement(),
        batch_size=minibatch_size,
    )

    loss_module = DQNLoss(qnet, delay_value=True)
    loss_module.set_keys(
        action_value=("robot", "action_value"),
        action=env.action_key,
        value=("robot", "chosen_action_value"),
        reward=env.reward_key,
        done=("robot", "done"),
        terminated=("robot", "terminated"),
    )
    loss_module.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    target_net_updater = SoftUpdate(loss_module, eps=1 - tau)
    optim = torch.optim.Adam(loss_module.parameters(), lr)

    # recipe: wandb logging and periodic evaluation; here one line per 10 iterations.
    for i, tensordict_data in enumerate(collector):
        current_frames = tensordict_data.numel()
        replay_buffer.extend(tensordict_data.reshape(-1))
        for _ in range(num_epochs):
            for _ in range(frames_per_batch // minibatch_size):
                loss_value = loss_module(replay_buffer.sample())["loss"]
                loss_value.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), max_grad_norm)
                optim.step()
                optim.zero_grad()
                target_net_updater.step()
        qnet_explore[1].step(frames=current_frames)  # exploration annealing
        collector.update_policy_weights_()
        if i % 10 == 0 or i == n_iters - 1:
            done = tensordict_data["next", "done"].squeeze(-1)
            returns = tensordict_data["next", "robot", "episode_reward"][done].sum(-2)
            mean = returns.mean().item() if done.any() else float("nan")
            print(f"iteration {i}: {int(done.sum())} episodes, mean team return {mean:.1f}")
    collector.shutdown()

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env_test.rollout(max_steps=MAX_STEPS, policy=qnet)
    team = rollout["next", "robot", "reward"].sum().item()
    optimum = warehouse.solve(warehouse.load_map(SETTINGS["map"]).with_robots(2)).total_return
    print(f"greedy team return {team:g}, team optimum {optimum:g}")


if __name__ == "__main__":
    main()
