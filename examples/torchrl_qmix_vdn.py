"""TorchRL's multi-agent QMIX / VDN recipe on a three-robot warehouse fleet (fleet_3).

python examples/torchrl_qmix_vdn.py [--iters 40] [--frames-per-batch 1000] [--mixer qmix|vdn]
    [--state observations|world] [--seed 0]

Needs ``pip install -e '.[train]'`` (torchrl). One Q-network shared by the robots
(``MultiAgentMLP``, ``share_params=True``, each robot acting on its own observation), the
robots' chosen values mixed into a team value by TorchRL's ``QMixer`` (its hypernetworks
read every robot's observation, as in the recipe, or with ``--state world`` the env's world
state, ``env.state()``, docs/RULES.md section 6.5) or ``VDNMixer`` (a sum), trained with
``QMixerLoss`` on the team reward. It follows ``sota-implementations/multiagent/
qmix_vdn.py`` in pytorch/rl; each ``# recipe:`` comment says where it differs and why
(examples/README.md sums them up). Measured here (2-core CPU, TorchRL 0.15, seed 0, the
default 40 x 1000 frames, a few minutes): greedy team return 393 (QMIX), 387 (QMIX with
``--state world``) and 387 (VDN), against the team optimum 773. The last line reads
``greedy team return R, team optimum 773``.
"""

import argparse
import logging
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
from torchrl.modules.models.multiagent import MultiAgentMLP, QMixer, VDNMixer
from torchrl.objectives import QMixerLoss, SoftUpdate, ValueEstimators

import warehouse

warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
warnings.filterwarnings("ignore", message=".*missing transforms required by the policy")

MAP = "fleet_3"
MAX_STEPS = 100  # the recipe's episode length (env.max_steps)


def make_env(seed: int, world_state: bool):
    # recipe: VmasEnv(num_envs=frames_per_batch // max_steps); here one PettingZoo env, with
    # finished="stay" so the default wrapper sees every robot at every step (see
    # torchrl_iql.py); return_state=True adds the world's state for --state world.
    world = warehouse.parallel_env(map=MAP, max_steps=MAX_STEPS, finished="stay")
    return PettingZooWrapper(world, categorical_actions=True, seed=seed, return_state=world_state)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iters", type=int, default=40, help="collect/train iterations (40)")
    parser.add_argument("--frames-per-batch", type=int, default=1000, help="env steps per iter")
    parser.add_argument("--mixer", choices=("qmix", "vdn"), default="qmix")
    parser.add_argument("--state", choices=("observations", "world"), default="observations")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    args = parser.parse_args()
    if args.mixer == "vdn" and args.state == "world":
        parser.error("--state is what QMIX's hypernetworks read; VDN's sum reads no state")

    # recipe: 60 000 frames x 500 iterations, 45 epochs of minibatches of 4096, lr 5e-5, for
    # a GPU; scaled to a few CPU minutes here, as in torchrl_iql.py.
    frames_per_batch, n_iters = args.frames_per_batch, args.iters
    total_frames = frames_per_batch * n_iters
    num_epochs, minibatch_size, lr, max_grad_norm = 10, 100, 1e-3, 40.0
    gamma, tau = 0.9, 0.005

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    torch.manual_seed(args.seed)
    world_state = args.state == "world"
    env = make_env(args.seed, world_state)
    env = TransformedEnv(
        env, RewardSum(in_keys=[env.reward_key], out_keys=[("robot", "episode_reward")])
    )
    env_test = make_env(args.seed, world_state)
    robots = len(env.group_map["robot"])

    net = MultiAgentMLP(
        n_agent_inputs=env.observation_spec["robot", "observation"].shape[-1],
        n_agent_outputs=env.full_action_spec["robot", "action"].space.n,
        n_agents=robots,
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
    if args.mixer == "qmix":
        if world_state:  # the world's state at the root
            state_key, state_shape = "state", env.observation_spec["state"].shape
        else:  # recipe: the agents' observations, [n, D], as QMIX's state
            state_key = ("robot", "observation")
            state_shape = env.observation_spec_unbatched["robot", "observation"].shape
        mixer = TensorDictModule(
            module=QMixer(
                state_shape=state_shape, mixing_embed_dim=32, n_agents=robots, device="cpu"
            ),
            in_keys=[("robot", "chosen_action_value"), state_key],
            out_keys=["chosen_action_value"],
        )
    else:
        mixer = TensorDictModule(
            module=VDNMixer(n_agents=robots, device="cpu"),
            in_keys=[("robot", "chosen_action_value")],
            out_keys=["chosen_action_value"],
        )

    collector = Collector(
        env, qnet_explore, frames_per_batch=frames_per_batch, total_frames=total_frames
    )
    replay_buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=minibatch_size,
    )
    loss_module = QMixerLoss(qnet, mixer, delay_value=True)
    loss_module.set_keys(
        action_value=("robot", "action_value"),
        local_value=("robot", "chosen_action_value"),
        global_value="chosen_action_value",
        action=env.action_key,
    )
    loss_module.make_value_estimator(ValueEstimators.TD0, gamma=gamma)
    target_net_updater = SoftUpdate(loss_module, eps=1 - tau)
    optim = torch.optim.Adam(loss_module.parameters(), lr)

    for i, tensordict_data in enumerate(collector):
        current_frames = tensordict_data.numel()
        # recipe: the team reward is the mean of the agents' rewards; the warehouse's team
        # measure is their sum (docs/RULES.md section 6.4), so the sum is the team reward.
        # The root done and terminated are the wrapper's own (every robot's flag).
        tensordict_data.set(("next", "reward"), tensordict_data["next", env.reward_key].sum(-2))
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
    optimum = warehouse.solve(warehouse.load_map(MAP)).total_return
    print(f"greedy team return {team:g}, team optimum {optimum:g}")


if __name__ == "__main__":
    main()
