"""Cost of one learning update and one collected env step of a fleet batch, per learner.

    python benchmarks/bench_fleet_update.py [--map fleet_4] [--members 10] [--updates 300]

Builds the batched engine's parts for ``--members`` simulations of ``--map`` (5x5 vision, the
fleets preset: soft target, robot ids), fills the memory with 2,000 team rows from TorchRL's
collector (the acting policy, epsilon 1), then times ``--updates`` updates of each learner
(dqn, vdn, qmix with the compact mixing state and with whole observations), each beside the
same update written in plain PyTorch (:func:`plain_update`), and 2,000 env steps through the
collector; prints the machine and a table in ms.
"""

from __future__ import annotations

import argparse
import logging
import time
import warnings


def parts_for(map_name: str, members: int, agent: str, **fields):
    from trainers import TrainConfig
    from trainers.engines.batched import SimulationSpec, build
    from trainers.engines.rows import team_rows
    from trainers.worlds import WorldSpec

    config = TrainConfig.preset("fleets", agent=agent, **fields)
    specs = [SimulationSpec(WorldSpec(map_name, 5), seed) for seed in range(members)]
    env, parts = build(specs, config)
    collector = parts.collector(env, members * 100)
    for batch in collector:
        parts.memory.extend(team_rows(batch.transpose(0, 1), False))
        if len(parts.memory) >= 2000:
            break
    collector.shutdown()
    return env, parts


def plain_update(parts, agent: str, updates: int, compact_state: int | None) -> float:
    """ms per update of the same S-member computation written directly in PyTorch: a ring
    buffer of tensors shaped as the engine's memory, one flat ``index_select`` per entry, the
    same ``baddbmm`` ensemble (with the robot ids appended), the TD target on a soft target
    copy, the learner's mean loss per member (dqn: each robot's own, over the robots that
    acted; vdn: the team's sum; qmix: QMixer's hypernetworks read ``compact_state`` numbers,
    or every robot's whole observation when None), fused Adam and the soft update."""
    import time

    import torch
    import torch.nn.functional as F

    learner, memory = parts.learner, parts.memory
    net, config = learner.net, learner.config
    named = dict(net.named_parameters())
    layers = len(named) // 2  # w1, b1, ..., w{L+1}, b{L+1}, in this order below
    params = [named[f"{k}{i}"].detach().clone().requires_grad_()
              for i in range(1, layers + 1) for k in ("w", "b")]  # fmt: skip
    s, d_in, _ = params[0].shape
    capacity, rows = learner.capacity_rows, learner.rows_per_minibatch
    obs_shape = memory.storage["observation"].shape  # [C, S, n, D]
    n, d = obs_shape[-2], obs_shape[-1]
    gen = torch.Generator().manual_seed(0)
    buf = {
        "obs": torch.rand(capacity * s, n, d, generator=gen),
        "next": torch.rand(capacity * s, n, d, generator=gen),
        "action": torch.randint(4, (capacity * s, n), generator=gen),
        "reward": torch.rand(capacity * s, n, generator=gen),
        "done": torch.zeros(capacity * s, n),
        "mask": torch.ones(capacity * s, n),
    }
    ids = torch.eye(n).expand(s, rows, n, n) if d_in > d else None
    embed = 32
    width = compact_state if compact_state is not None else n * d
    mixer = []
    if agent == "qmix":
        shapes = [(s, width, n * embed + 3 * embed), (s, 1, n * embed + 3 * embed),
                  (s, embed, 1), (s, 1, 1)]  # fmt: skip
        mixer = [(torch.rand(shape, generator=gen) * 0.1).requires_grad_() for shape in shapes]
    online = params + mixer
    target = [p.detach().clone() for p in online]
    optimizer = torch.optim.Adam(online, lr=config.lr, fused=True)
    gamma, tau = config.gamma, config.tau

    def q(x, p):  # [S, B, n, D] -> [S, B, n, A]
        if ids is not None:
            x = torch.cat([x, ids], -1)
        h = x.reshape(s, -1, d_in)
        for i in range(0, len(params) - 2, 2):
            h = torch.sigmoid(torch.baddbmm(p[i + 1], h, p[i]))
        out = torch.baddbmm(p[len(params) - 1], h, p[len(params) - 2])
        return out.reshape(s, rows, n, -1)

    def mix(chosen, state, p):  # [S, B, n], [S, B, width] -> [S, B]
        out = torch.baddbmm(p[len(params) + 1], state, p[len(params)])
        w1, b1, w_final, v1 = out.split([n * embed, embed, embed, embed], dim=-1)
        hidden = F.elu((chosen[..., None] * w1.abs().unflatten(-1, (n, embed))).sum(-2) + b1)
        v = torch.baddbmm(p[-1], torch.relu(v1), p[-2])
        return ((hidden * w_final.abs()).sum(-1, keepdim=True) + v)[..., 0]

    def one_update():
        flat = (torch.randint(capacity, (s, rows), generator=gen) * s
                + torch.arange(s)[:, None]).reshape(-1)  # fmt: skip
        b = {k: v.index_select(0, flat).unflatten(0, (s, rows)) for k, v in buf.items()}
        chosen = q(b["obs"], online).gather(-1, b["action"][..., None])[..., 0]  # [S, B, n]
        with torch.no_grad():
            best = q(b["next"], target).max(-1).values
        if agent == "dqn":
            y = b["reward"] + gamma * (1 - b["done"]) * best
            per_member = (((chosen - y) ** 2) * b["mask"]).sum((1, 2)) / b["mask"].sum((1, 2))
        else:
            team_done = b["done"].min(-1).values
            if agent == "vdn":
                q_team, best_team = (chosen * b["mask"]).sum(-1), (best * b["mask"]).sum(-1)
            else:  # a state of the hypernetworks' width, cut from the observations
                q_team = mix(chosen, b["obs"].flatten(-2)[..., :width], online)
                with torch.no_grad():
                    best_team = mix(best, b["next"].flatten(-2)[..., :width], target)
            y = b["reward"].sum(-1) + gamma * (1 - team_done) * best_team
            per_member = ((q_team - y) ** 2).mean(1)
        optimizer.zero_grad(set_to_none=True)
        per_member.sum().backward()
        optimizer.step()
        with torch.no_grad():
            torch._foreach_lerp_(target, [p.detach() for p in online], tau)

    for _ in range(5):
        one_update()
    start = time.perf_counter()
    for _ in range(updates):
        one_update()
    return (time.perf_counter() - start) / updates * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="fleet_4")
    parser.add_argument("--members", type=int, default=10)
    parser.add_argument("--updates", type=int, default=300)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    import torch

    from trainers.runs.provenance import machine

    torch.set_num_threads(1)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, one thread; {args.map}, "
          f"{args.members} simulations, 5x5 vision, the fleets preset")  # fmt: skip
    rows = []
    for agent, fields, label in [
        ("dqn", {}, "dqn (independent)"),
        ("vdn", {}, "vdn"),
        ("qmix", {}, "qmix, compact state"),
        ("qmix", {"mixing_state": "observations"}, "qmix, whole observations"),
    ]:
        env, parts = parts_for(args.map, args.members, agent, **fields)
        parts.learner.update(parts.memory, 5)  # warm-up
        start = time.perf_counter()
        parts.learner.update(parts.memory, args.updates)
        ours = (time.perf_counter() - start) / args.updates * 1e3
        if agent == "qmix":  # the width of the state the hypernetworks read
            named = dict(parts.learner.loss.named_parameters())
            state = next(v for k, v in named.items() if k.endswith("state_weight"))
            compact = state.shape[1]
        plain = plain_update(parts, agent, args.updates, compact if agent == "qmix" else None)
        rows.append((label, ours, plain))
    collector = parts.collector(env, args.members * 10)
    batches = iter(collector)
    for _ in range(20):
        next(batches)
    start = time.perf_counter()
    for _ in range(200):
        next(batches)
    collected = (time.perf_counter() - start) / 2000 * 1e3
    collector.shutdown()
    print("| measure | ms: ours | ms: plain PyTorch |\n| --- | --- | --- |")
    for label, ms, plain in rows:
        print(f"| one update, {label} | {ms:.2f} | {plain:.2f} |")
    print(f"| one env step of every simulation through the collector | {collected:.2f} | - |")


if __name__ == "__main__":
    main()
