"""Where a batch's time goes: one env step of S simulations, part by part, beside a plain
PyTorch batched step of the same S members.

    python benchmarks/bench_batch_step.py [--members 1,10,40] [--map simple_3] [--repeat 300]
                                          [--preset thesis|strong]

The batched engine (``warehouse reproduce``'s path) on the thesis's settings: S worlds of
``--map`` with 3x3 vision, the 32-50-4 MLP, one update of a minibatch of 100 per env step,
the memory full; ``--preset strong`` (the strong preset: one update of 400 per env step,
Double DQN with a hard target copy every 25 updates, gamma 0.98) times the preset's update
(its minibatch size, its learning rate) and counts it ``updates_per_step`` times. Each part
is timed alone over ``--repeat`` calls (best of three rounds), per env step of the whole
batch:

- acting: the acting policy (every member's Q-network, argmax, epsilon) on S observations;
- env: the batched env's step (the compiled tables) through TorchRL's ``EnvBase.step``;
- collector: the rest of a collector batch of 10 steps (less acting and env), per step;
- storing: the team rows of a step into the per-simulation memory;
- bookkeeping: the episode log of the step (``step_arrays`` and ``EpisodeLog.consume``);
- sampling: a minibatch of ``batch_size`` per member (``memory.sample``);
- loss: the learner's loss forward (``DQNLoss`` on S members, per-member means);
- backward, optimiser: ``backward()`` and the fused Adam step.

The plain floor is the same S-member computation written directly in PyTorch: a ring buffer
of tensors, one ``randint`` and one gather per minibatch, the ensemble's ``baddbmm``, the TD
target, the per-member MSE, the same fused Adam; its acting step (one ``baddbmm``, argmax, an
epsilon mask), its env step (S worlds as lookups in the same compiled tables) and its storing
(one row of tensors written into the ring). Prints the machine and versions. One thread
(docs/PERFORMANCE.md).
"""

from __future__ import annotations

import argparse

import torch
from bench_train import _time, start_measuring  # _time: best of three rounds, s per call


def ours(members: int, map_name: str, repeat: int, preset: str = "thesis") -> dict[str, float]:
    """Seconds per env step of each part of the batched engine with ``members`` members."""
    from trainers import TrainConfig
    from trainers.engines.batched import SimulationSpec, build
    from trainers.engines.rows import step_arrays, team_rows
    from trainers.worlds import WorldSpec

    config = TrainConfig.preset(preset, map=map_name, vision=3)
    per_step = config.updates_per_step
    specs = [SimulationSpec(WorldSpec(map_name, 3), seed) for seed in range(members)]
    env, parts = build(specs, config)
    learner, memory = parts.learner, parts.memory
    collector = parts.collector(env, members * config.frames_per_batch)
    batches = iter(collector)
    steps = next(batches).transpose(0, 1)
    keys = learner.row_keys
    while len(memory) < learner.capacity_rows:  # fill the memory with real rows
        memory.extend(team_rows(next(batches).transpose(0, 1), False, keys))
    t_collect = _time(lambda: next(batches), max(1, repeat // 10)) / config.frames_per_batch
    collector.shutdown()
    td = env.reset()
    t_act = _time(lambda: parts.policy(td.clone()), repeat)
    acted = parts.policy(td.clone())
    state = {"td": acted}

    def env_step():  # as the collector steps: resetting the worlds whose episode ended
        _, after = env.step_and_maybe_reset(state["td"])
        state["td"] = after.update(acted.select(("robot", "action")))

    t_env = _time(env_step, repeat)
    rows = team_rows(steps, False, keys)
    t_store = _time(lambda: memory.extend(rows.clone()), max(1, repeat // 10))
    t_store /= config.frames_per_batch
    log = parts.episodes

    def bookkeeping():
        log.consume(step_arrays(steps))

    t_book = _time(bookkeeping, max(1, repeat // 10)) / config.frames_per_batch
    t_sample = _time(lambda: memory.sample(config.batch_size), repeat)
    minibatch = memory.sample(config.batch_size)
    t_loss = _time(lambda: learner._loss(minibatch, None), repeat)

    def backward():
        learner.optimizer.zero_grad(set_to_none=True)
        learner._loss(minibatch, None)[1].backward()

    t_backward = _time(backward, repeat) - t_loss
    backward()
    t_optim = _time(learner.optimizer.step, repeat)
    if learner.target_updater is not None:  # the target's bookkeeping, part of the optimiser
        t_optim += _time(learner.target_updater.step, repeat)
    return {
        "acting": t_act,
        "env": t_env,
        "collector": t_collect - t_act - t_env,
        "storing": t_store,
        "bookkeeping": t_book,
        "sampling": t_sample * per_step,
        "loss": t_loss * per_step,
        "backward": t_backward * per_step,
        "optimiser": t_optim * per_step,
    }


def plain(
    members: int, map_name: str, repeat: int, preset: str = "thesis", capacity: int = 10_000
) -> dict[str, float]:
    """Seconds per env step of the same S-member computation in plain PyTorch (the env: S
    worlds as table lookups, the compiled tables of ``map_name``), with the preset's minibatch
    size, learning rate and updates per env step; with the strong preset Double DQN on a
    target copy."""
    import warehouse
    from trainers import TrainConfig
    from warehouse.tables import compile_observations, compile_transitions

    world = warehouse.parallel_env(map=map_name, vision=3)
    table = compile_transitions(world.layout)
    obs_table = torch.from_numpy(compile_observations(world.layout, world.obs_config).copy())
    next_state, reward, terminated = (
        torch.from_numpy(a.copy()) for a in (table.next_state, table.reward, table.terminated)
    )
    width = obs_table.shape[1]
    torch.manual_seed(0)
    config = TrainConfig.preset(preset)
    hidden, actions, batch, gamma = 50, 4, config.batch_size, config.gamma
    per_step, double = config.updates_per_step, config.double
    w1 = torch.nn.Parameter(torch.randn(members, width, hidden) * 0.1)
    b1 = torch.nn.Parameter(torch.zeros(members, 1, hidden))
    w2 = torch.nn.Parameter(torch.randn(members, hidden, actions) * 0.1)
    b2 = torch.nn.Parameter(torch.zeros(members, 1, actions))
    params = [w1, b1, w2, b2]
    optimiser = torch.optim.Adam(params, lr=config.lr, fused=True)

    def q(x: torch.Tensor, p=params) -> torch.Tensor:  # [S, B, D] -> [S, B, A]
        return torch.baddbmm(p[3], torch.sigmoid(torch.baddbmm(p[1], x, p[0])), p[2])

    target_params = [p.detach().clone() for p in params]

    obs = torch.rand(capacity * members, width)  # [capacity, S] rows, flattened
    nxt = torch.rand(capacity * members, width)
    act = torch.randint(actions, (capacity * members,))
    rew = torch.randn(capacity * members)
    term = torch.rand(capacity * members) < 0.01
    column = torch.arange(members).unsqueeze(1)

    def sample():
        index = (torch.randint(capacity, (members, batch)) * members + column).reshape(-1)
        return (obs.index_select(0, index).view(members, batch, width),
                nxt.index_select(0, index).view(members, batch, width),
                act.index_select(0, index).view(members, batch),
                rew.index_select(0, index).view(members, batch),
                term.index_select(0, index).view(members, batch))  # fmt: skip

    drawn = sample()

    def loss():
        x, x2, a, r, d = drawn
        with torch.no_grad():
            if double:  # the online network picks, the target network values
                picked = q(x2).argmax(-1, keepdim=True)
                following = q(x2, target_params).gather(-1, picked).squeeze(-1)
            else:
                following = q(x2).max(-1).values
            target = r + gamma * (~d) * following
        chosen = q(x).gather(-1, a.unsqueeze(-1)).squeeze(-1)
        return ((chosen - target) ** 2).mean(dim=1).sum()

    def backward():
        optimiser.zero_grad(set_to_none=True)
        loss().backward()

    t_loss = _time(loss, repeat)
    t_backward = _time(backward, repeat) - t_loss
    backward()
    t_optim = _time(optimiser.step, repeat)
    single = torch.rand(members, 1, width)
    eps = torch.full((members,), 0.5)

    def act_step():
        with torch.no_grad():
            greedy = q(single).argmax(-1).squeeze(-1)
        explore = torch.rand(members) < eps
        return torch.where(explore, torch.randint(actions, (members,)), greedy)

    worlds = {"state": torch.full((members,), int(table.start)), "t": torch.zeros(members)}
    actions_now = torch.randint(actions, (members,))
    cursor = {"row": 0}

    def env_step():
        s, a = worlds["state"], actions_now
        after, r, d = next_state[s, a], reward[s, a], terminated[s, a]
        worlds["t"] += 1
        ended = d | (worlds["t"] >= 500)
        worlds["state"] = torch.where(ended, int(table.start), after)
        worlds["t"] = torch.where(ended, 0, worlds["t"])
        return obs_table[worlds["state"]], r, d

    def store():
        o, r, d = env_step.last
        row = cursor["row"] * members
        obs[row : row + members] = o
        nxt[row : row + members] = o
        act[row : row + members] = actions_now
        rew[row : row + members] = r
        term[row : row + members] = d
        cursor["row"] = (cursor["row"] + 1) % capacity

    env_step.last = env_step()
    return {
        "acting": _time(act_step, repeat),
        "env": _time(env_step, repeat),
        "storing": _time(store, repeat),
        "sampling": _time(sample, repeat) * per_step,
        "loss": t_loss * per_step,
        "backward": t_backward * per_step,
        "optimiser": t_optim * per_step,
    }


PARTS = ("acting", "env", "collector", "storing", "bookkeeping", "sampling", "loss", "backward",
         "optimiser")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", default="1,10,40")
    parser.add_argument("--map", default="simple_3")
    parser.add_argument("--repeat", type=int, default=300)
    parser.add_argument("--preset", default="thesis", choices=("thesis", "strong"))
    args = parser.parse_args()
    start_measuring()
    sizes = [int(m) for m in args.members.split(",")]
    run = (args.map, args.repeat, args.preset)
    results = {m: (ours(m, *run), plain(m, *run)) for m in sizes}
    from trainers import TrainConfig

    config = TrainConfig.preset(args.preset)
    print(f"\n{args.map}, {args.preset} settings, {config.updates_per_step} update(s) of "
          f"{config.batch_size} per env step; ms per env step of the batch (ours / plain "
          "PyTorch)")  # fmt: skip
    print("| part | " + " | ".join(f"S = {m}: ours | plain" for m in sizes) + " |")
    print("| --- |" + " --- | --- |" * len(sizes))
    for part in PARTS + ("total",):
        cells = []
        for m in sizes:
            mine, floor = results[m]
            if part == "total":
                a, b = sum(mine.values()), sum(floor.values())
            else:
                a, b = mine.get(part), floor.get(part)
            cells.append(f"{a * 1e3:.3f}")
            cells.append("-" if b is None else f"{b * 1e3:.3f}")
        print(f"| {part} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
