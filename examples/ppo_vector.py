"""CleanRL-style PPO on ``warehouse.vector_env``: one policy for layouts it has never seen.

    python examples/ppo_vector.py                        # about 2.5 minutes on a laptop CPU
    python examples/ppo_vector.py --total-steps 100000   # a quick look

The vector env steps N generated layouts at once (a new layout every episode, drawn from the
training split as the single env draws it) with the map-agnostic observation, and Gymnasium's
next-step autoreset: the step after an episode ends only resets that world, so its transition
is left out of the loss. On gymnasium 0.29 (CleanRL's pin; ``.ci/floors`` runs this script
there) it steps Gymnasium's ``SyncVectorEnv`` over the single env instead, which resets in the
same step. After training, the greedy policy plays held-out layouts from the
test split (generator seeds training never draws) and each episode is graded against its
exact optimum. The last line: ``held-out: optimally performed K of E, all pieces delivered D
of E, return / optimum R``. Measured here (2-core AMD EPYC, one thread, seed 0,
``--eval-episodes 200``, 2026-12-24, beside other work): the defaults (5x5 maps with one
piece, 128 worlds, 3 M steps, 152 s) performed 75 of 200 optimally and delivered the piece in
86; ``--total-steps 8000000`` (445 s) 139 and 142 of 200. (Before the vector env drew every
level, it drew from a pool of 1,024: 83 and 91, then 116 and 135.) A plain PPO with a 64-64
MLP over the egocentric view is a baseline, not the generalisation suite;
tiny budgets only check the wiring.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from dataclasses import dataclass

import gymnasium
import numpy as np
import torch
from torch import nn

import warehouse


@dataclass
class Args:
    layouts: str = "generated:5x5:p1:w0.15"
    """The layout source (warehouse.layout_source); training draws its train split."""
    num_envs: int = 128
    """Worlds stepped together."""
    num_steps: int = 128
    """Steps per world per rollout."""
    total_steps: int = 3_000_000
    """Env steps in all (worlds x steps)."""
    lr: float = 2.5e-4
    """Adam learning rate (annealed to 0)."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    epochs: int = 4
    """Passes over each rollout."""
    minibatches: int = 4
    """Minibatches per pass."""
    clip: float = 0.2
    """PPO's clipping range."""
    ent_coef: float = 0.01
    """Entropy bonus."""
    vf_coef: float = 0.5
    """Value-loss weight."""
    max_steps: int = 100
    """Episode step limit."""
    eval_episodes: int = 100
    """Held-out layouts played greedily at the end."""
    seed: int = 0
    """Seed of the worlds and the network."""


class Agent(nn.Module):
    """CleanRL's actor and critic: two 64-unit tanh layers each."""

    def __init__(self, width: int, actions: int) -> None:
        super().__init__()

        def mlp(out: int, std: float) -> nn.Sequential:
            layers = [nn.Linear(width, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh()]
            head = nn.Linear(64, out)
            for layer in [*layers[::2], head]:
                nn.init.orthogonal_(layer.weight, std if layer is head else np.sqrt(2))
                nn.init.zeros_(layer.bias)
            return nn.Sequential(*layers, head)

        self.actor, self.critic = mlp(actions, 0.01), mlp(1, 1.0)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.critic(obs).squeeze(-1)

    def act(self, obs: torch.Tensor, action: torch.Tensor | None = None):
        dist = torch.distributions.Categorical(logits=self.actor(obs))
        action = dist.sample() if action is None else action
        return action, dist.log_prob(action), dist.entropy(), self.value(obs)


#: Gymnasium 1.1 and later: ``warehouse.vector_env`` with next-step autoreset (the step after
#: an episode ends only resets that world). Gymnasium 0.29 (CleanRL's pin) has no autoreset
#: modes: Gymnasium's own ``SyncVectorEnv`` over the single env, which resets in the same step.
NEXT_STEP_AUTORESET = hasattr(gymnasium.vector, "AutoresetMode")


def make_env(args: Args, num_envs: int, split: str = "train"):
    settings = dict(
        layouts=args.layouts, split=split, observation="agnostic",
        observation_max=_maximum(args.layouts), max_steps=args.max_steps,
    )  # fmt: skip
    if NEXT_STEP_AUTORESET:
        return warehouse.vector_env(num_envs, **settings)
    return gymnasium.vector.SyncVectorEnv(
        [lambda: warehouse.PieceCollectEnv(**settings) for _ in range(num_envs)]
    )


def _maximum(spec: str) -> tuple[int, int, int]:
    source = warehouse.layout_source(spec)
    return (*source.max_shape, max(source.max_pieces, 1))


def train(args: Args) -> Agent:
    torch.manual_seed(args.seed)
    envs = make_env(args, args.num_envs)
    width = envs.single_observation_space.shape[0]
    agent = Agent(width, envs.single_action_space.n)
    optimizer = torch.optim.Adam(agent.parameters(), lr=args.lr, eps=1e-5)
    n, t_len = args.num_envs, args.num_steps
    obs_buf = torch.zeros(t_len, n, width)
    act_buf, logp_buf, val_buf = (torch.zeros(t_len, n) for _ in range(3))
    rew_buf, done_buf, valid_buf = (torch.zeros(t_len, n) for _ in range(3))
    obs = torch.as_tensor(envs.reset(seed=args.seed)[0])
    restarting = torch.zeros(n)  # worlds whose next step is the autoreset
    iterations = max(args.total_steps // (n * t_len), 1)
    for it in range(iterations):
        optimizer.param_groups[0]["lr"] = args.lr * (1 - it / iterations)
        for t in range(t_len):
            with torch.no_grad():
                action, logp, _, value = agent.act(obs)
            obs_buf[t], act_buf[t], logp_buf[t], val_buf[t] = obs, action, logp, value
            valid_buf[t] = 1 - restarting
            nxt, reward, term, trunc, _ = envs.step(action.numpy())
            rew_buf[t] = torch.as_tensor(reward)
            done_buf[t] = torch.as_tensor(term | trunc, dtype=torch.float32)
            if NEXT_STEP_AUTORESET:  # same-step autoreset wastes no step
                restarting = done_buf[t]
            obs = torch.as_tensor(nxt)
        with torch.no_grad():  # GAE; a done cuts the bootstrap, the reset step is masked
            next_value = agent.value(obs)
            adv = torch.zeros(t_len, n)
            last = torch.zeros(n)
            for t in reversed(range(t_len)):
                following = next_value if t == t_len - 1 else val_buf[t + 1]
                going = 1 - done_buf[t]
                delta = rew_buf[t] + args.gamma * following * going - val_buf[t]
                last = delta + args.gamma * args.gae_lambda * going * last
                adv[t] = last
            ret = adv + val_buf
        keep = valid_buf.reshape(-1) > 0
        b_obs, b_act = obs_buf.reshape(-1, width)[keep], act_buf.reshape(-1)[keep]
        b_logp, b_adv, b_ret = (
            logp_buf.reshape(-1)[keep],
            adv.reshape(-1)[keep],
            ret.reshape(-1)[keep],
        )
        size = len(b_obs)
        for _ in range(args.epochs):
            for idx in torch.randperm(size).chunk(args.minibatches):
                _, logp, entropy, value = agent.act(b_obs[idx], b_act[idx].long())
                ratio = (logp - b_logp[idx]).exp()
                a = b_adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8)
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - args.clip, 1 + args.clip)).mean()
                v_loss = 0.5 * ((value - b_ret[idx]) ** 2).mean()
                loss = pg + args.vf_coef * v_loss - args.ent_coef * entropy.mean()
                optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(agent.parameters(), 0.5)
                optimizer.step()
    return agent


def evaluate(agent: Agent, args: Args) -> tuple[int, int, float]:
    """Greedy episodes on held-out layouts: (optimal, delivered, mean return / optimum)."""
    env = warehouse.PieceCollectEnv(
        layouts=args.layouts, split="test", observation="agnostic",
        observation_max=_maximum(args.layouts), max_steps=args.max_steps,
    )  # fmt: skip
    obs, info = env.reset(seed=args.seed)
    optimal = delivered = 0
    ratios = []
    for _ in range(args.eval_episodes):
        total, done = 0.0, False
        while not done:
            with torch.no_grad():
                action = int(agent.actor(torch.as_tensor(obs)).argmax())
            obs, reward, term, trunc, step_info = env.step(action)
            total, done = total + reward, term or trunc
        optimum = env.optimum()
        optimal += int(term and total == optimum)
        delivered += int(term and step_info["carrying"] == env.layout.n_pieces)
        ratios.append(total / optimum)
        obs, info = env.reset()
    return optimal, delivered, float(np.mean(ratios))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for field in dataclasses.fields(Args):
        flag = "--" + field.name.replace("_", "-")
        parser.add_argument(flag, type=type(field.default), default=field.default)
    args = Args(**vars(parser.parse_args(argv)))
    torch.set_num_threads(1)
    start = time.perf_counter()
    agent = train(args)
    optimal, delivered, ratio = evaluate(agent, args)
    print(f"trained on {args.layouts} for {args.total_steps} steps in "
          f"{time.perf_counter() - start:.0f} s")  # fmt: skip
    e = args.eval_episodes
    print(
        f"held-out: optimally performed {optimal} of {e}, all pieces delivered {delivered} of "
        f"{e}, return / optimum {ratio:.2f}"
    )


if __name__ == "__main__":
    main()
