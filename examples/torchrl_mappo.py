"""TorchRL's multi-agent MAPPO / IPPO recipe on a three-robot warehouse fleet (fleet_3).

python examples/torchrl_mappo.py [--iters 40] [--frames-per-batch 1000] [--ippo] [--seed 0]
    [--critic observations|world]

Needs ``pip install -e '.[train]'`` (torchrl). PPO with a policy shared by the robots
(``MultiAgentMLP``, ``share_params=True``, each robot acting on its own observation) and
``ClipPPOLoss`` on grouped keys. The critic is centralised (MAPPO: every robot's observation
in, ``centralised=True``) or, with ``--ippo``, each robot's own (IPPO); ``--critic world``
gives MAPPO's critic the env's world state instead (``env.state()``, docs/RULES.md section
6.5). It follows ``sota-implementations/multiagent/mappo_ippo.py`` in pytorch/rl; each
``# recipe:`` comment says where it differs and why (examples/README.md sums them up). Measured
here (2-core CPU, TorchRL 0.15, seed 0, the default 40 x 1000 frames, a few minutes): greedy
team return 773, the team optimum, with either critic; 767 with ``--ippo``. The last line
reads ``greedy team return R, team optimum 773``.
"""

import argparse
import logging
import warnings

import torch
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import RewardSum, TransformedEnv
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import MultiAgentMLP, ProbabilisticActor
from torchrl.objectives import ClipPPOLoss, ValueEstimators

import warehouse

warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
warnings.filterwarnings("ignore", message=".*missing transforms required by the policy")

MAP = "fleet_3"
MAX_STEPS = 100  # the recipe's episode length (env.max_steps)


def make_env(seed: int, world_state: bool):
    # recipe: VmasEnv(num_envs=frames_per_batch // max_steps) is a batch of simulations on
    # one device; the warehouse is one PettingZoo env, wrapped as it is. finished="stay"
    # keeps every robot in every step (a robot at the goal waits off the grid, reward 0), so
    # the default wrapper (no mask, one "robot" group) sees a fixed set of agents, and the
    # robots' done flags are the shared done the recipe expects.
    world = warehouse.parallel_env(map=MAP, max_steps=MAX_STEPS, finished="stay")
    return PettingZooWrapper(world, categorical_actions=True, seed=seed, return_state=world_state)


class WorldCritic(nn.Module):
    """MAPPO's critic on the world's state ``[..., D_state]``: one value, the same for every
    robot, ``[..., n, 1]`` (a centralised critic that sees the world, not the views)."""

    def __init__(self, state_width: int, robots: int, cells: int = 256) -> None:
        super().__init__()
        self.robots = robots
        self.net = nn.Sequential(
            nn.Linear(state_width, cells), nn.Tanh(), nn.Linear(cells, cells), nn.Tanh(),
            nn.Linear(cells, 1),
        )  # fmt: skip

    def forward(self, state: torch.Tensor) -> torch.Tensor:
        value = self.net(state).unsqueeze(-2)
        return value.expand(*value.shape[:-2], self.robots, 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iters", type=int, default=40, help="collect/train iterations (40)")
    parser.add_argument("--frames-per-batch", type=int, default=1000, help="env steps per iter")
    parser.add_argument("--ippo", action="store_true", help="decentralised critics (IPPO)")
    parser.add_argument("--critic", choices=("observations", "world"), default="observations")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    args = parser.parse_args()
    if args.ippo and args.critic == "world":
        parser.error("--critic world is MAPPO's centralised critic; drop --ippo")

    # recipe: 6 000 frames x 500 iterations, 45 epochs of minibatches of 400, for VMAS on a
    # GPU; scaled to a few CPU minutes here (fewer frames and epochs, the recipe's lr).
    frames_per_batch, n_iters = args.frames_per_batch, args.iters
    total_frames = frames_per_batch * n_iters
    num_epochs, minibatch_size, lr, max_grad_norm = 10, 100, 3e-4, 1.0
    gamma, lmbda, clip_epsilon = 0.99, 0.9, 0.2
    # recipe: entropy_eps 0 for VMAS's continuous actions; a discrete policy here needs some
    # entropy bonus or it commits to one move early.
    entropy_eps = 0.01

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    torch.manual_seed(args.seed)
    world_state = args.critic == "world"
    env = make_env(args.seed, world_state)
    env = TransformedEnv(
        env, RewardSum(in_keys=[env.reward_key], out_keys=[("robot", "episode_reward")])
    )
    env_test = make_env(args.seed, world_state)
    robots = len(env.group_map["robot"])
    n_obs = env.observation_spec["robot", "observation"].shape[-1]

    # recipe: a TanhNormal over VMAS's continuous actions; categorical actions here, so the
    # actor's outputs are logits for torch's Categorical.
    actor_net = MultiAgentMLP(
        n_agent_inputs=n_obs,
        n_agent_outputs=env.full_action_spec["robot", "action"].space.n,
        n_agents=robots,
        centralised=False,
        share_params=True,
        depth=2,
        num_cells=256,
        activation_class=nn.Tanh,
    )
    policy_module = TensorDictModule(
        actor_net, in_keys=[("robot", "observation")], out_keys=[("robot", "logits")]
    )
    policy = ProbabilisticActor(
        module=policy_module,
        spec=env.full_action_spec_unbatched,
        in_keys=[("robot", "logits")],
        out_keys=[env.action_key],
        distribution_class=torch.distributions.Categorical,
        return_log_prob=True,
        log_prob_key=("robot", "sample_log_prob"),
    )
    if world_state:
        width = env.observation_spec["state"].shape[-1]
        critic = TensorDictModule(
            WorldCritic(width, robots), in_keys=["state"], out_keys=[("robot", "state_value")]
        )
    else:
        critic_net = MultiAgentMLP(
            n_agent_inputs=n_obs,
            n_agent_outputs=1,
            n_agents=robots,
            centralised=not args.ippo,
            share_params=True,
            depth=2,
            num_cells=256,
            activation_class=nn.Tanh,
        )
        critic = TensorDictModule(
            critic_net, in_keys=[("robot", "observation")], out_keys=[("robot", "state_value")]
        )

    # recipe: postproc=DoneTransform(...) copies VMAS's shared done onto each agent; with
    # finished="stay" the robots' flags are already the shared done (examples/README.md,
    # the IQL recipe's note, says why DoneTransform fails here).
    collector = Collector(env, policy, frames_per_batch=frames_per_batch, total_frames=total_frames)
    replay_buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=minibatch_size,
    )
    loss_module = ClipPPOLoss(
        actor_network=policy,
        critic_network=critic,
        clip_epsilon=clip_epsilon,
        entropy_coeff=entropy_eps,
        normalize_advantage=False,
    )
    loss_module.set_keys(
        reward=env.reward_key,
        action=env.action_key,
        sample_log_prob=("robot", "sample_log_prob"),
        value=("robot", "state_value"),
        done=("robot", "done"),
        terminated=("robot", "terminated"),
    )
    loss_module.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=lmbda)
    optim = torch.optim.Adam(loss_module.parameters(), lr)

    for i, tensordict_data in enumerate(collector):
        with torch.no_grad():
            loss_module.value_estimator(
                tensordict_data,
                params=loss_module.critic_network_params,
                target_params=loss_module.target_critic_network_params,
            )
        replay_buffer.extend(tensordict_data.reshape(-1))
        for _ in range(num_epochs):
            for _ in range(frames_per_batch // minibatch_size):
                loss_vals = loss_module(replay_buffer.sample())
                loss_value = (
                    loss_vals["loss_objective"]
                    + loss_vals["loss_critic"]
                    + loss_vals["loss_entropy"]
                )
                loss_value.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), max_grad_norm)
                optim.step()
                optim.zero_grad()
        collector.update_policy_weights_()
        if i % 10 == 0 or i == n_iters - 1:
            done = tensordict_data["next", "done"].squeeze(-1)
            returns = tensordict_data["next", "robot", "episode_reward"][done].sum(-2)
            mean = returns.mean().item() if done.any() else float("nan")
            print(f"iteration {i}: {int(done.sum())} episodes, mean team return {mean:.1f}")
    collector.shutdown()

    # recipe: 200 evaluation episodes in parallel; the world has no randomness, so one
    # greedy episode (the most probable action of each robot) is the policy's return.
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env_test.rollout(max_steps=MAX_STEPS, policy=policy)
    team = rollout["next", "robot", "reward"].sum().item()
    optimum = warehouse.solve(warehouse.load_map(MAP)).total_return
    print(f"greedy team return {team:g}, team optimum {optimum:g}")


if __name__ == "__main__":
    main()
