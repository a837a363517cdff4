"""``torch.compile`` on the learner's update: its cost and whether it is exact.

    python benchmarks/bench_compile.py [--members 1] [--updates 300] [--mode default]

Builds the members' Q-network and TorchRL's ``DQNLoss`` exactly as the learner does
(:func:`trainers.q_learner.make_loss`, the strong preset: Double DQN, a hard target copied every
100 updates), then runs the same ``--updates`` minibatches of 100 random transitions through
two copies: one eager, one with the loss's forward under ``torch.compile`` (TorchRL's own DQN
example compiles its update). Prints the machine, the first compiled call's time (the
compilation), the steady ms per update of each, and whether the compiled copy computes the same
losses and final weights bit for bit.
"""

from __future__ import annotations

import argparse
import time
import warnings


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=1)
    parser.add_argument("--updates", type=int, default=300)
    parser.add_argument("--mode", default="default", help="torch.compile mode")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    import torch
    from tensordict import TensorDict

    from trainers import TrainConfig
    from trainers.network import QNetwork
    from trainers.q_learner import make_loss, make_value_network
    from trainers.runs.provenance import machine

    torch.set_num_threads(1)
    config = TrainConfig.preset("strong", map="simple_3", vision=3)
    s, b, d = args.members, 100, 32
    generator = torch.Generator().manual_seed(1)

    def minibatch() -> TensorDict:
        def rand(*shape):
            return torch.rand(*shape, generator=generator)

        return TensorDict(
            {
                "observation": rand(s, b, d),
                "action": torch.randint(0, 4, (s, b), generator=generator),
                "next": {
                    "observation": rand(s, b, d),
                    "reward": torch.randn(s, b, 1, generator=generator),
                    "done": rand(s, b, 1) < 0.05,
                    "terminated": rand(s, b, 1) < 0.05,
                },
            },
            batch_size=[s, b],
        )

    batches = [minibatch() for _ in range(args.updates)]

    def run(compiled: bool):
        net = QNetwork([d] * s, list(range(s)))
        loss, target = make_loss(config, make_value_network(net))
        optimizer = torch.optim.Adam(loss.parameters(), lr=config.lr, fused=True)
        forward = torch.compile(loss, mode=args.mode) if compiled else loss
        losses, first = [], None
        start = time.perf_counter()
        for i, batch in enumerate(batches):
            value = forward(batch.clone())["loss"].reshape(s, -1).mean(dim=1).sum()
            optimizer.zero_grad(set_to_none=True)
            value.backward()
            optimizer.step()
            target.step()
            losses.append(value.detach())
            if i == 0:
                first = time.perf_counter() - start
                start = time.perf_counter()
        steady = (time.perf_counter() - start) / max(1, len(batches) - 1)
        return first, steady, losses, [p.detach().clone() for p in net.parameters()]

    eager = run(False)
    compiled = run(True)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, one thread; torch {torch.__version__}; "
          f"{s} member(s), minibatches of {b}, the strong preset, mode {args.mode}")  # fmt: skip
    same_losses = all(torch.equal(x, y) for x, y in zip(eager[2], compiled[2]))
    same_weights = all(torch.equal(x, y) for x, y in zip(eager[3], compiled[3]))
    print(f"{'update':12} {'first call s':>13} {'ms / update':>12}")
    print(f"{'eager':12} {eager[0]:13.3f} {eager[1] * 1e3:12.3f}")
    print(f"{'compiled':12} {compiled[0]:13.3f} {compiled[1] * 1e3:12.3f}")
    print(f"compiled losses equal eager bit for bit: {same_losses}; final weights: {same_weights}")


if __name__ == "__main__":
    main()
