"""BenchMARL on the warehouse: the glue for a custom task, and a short IQL run on a fleet.

NOT part of the project's environment, and the test suite does not run it: BenchMARL 1.5.x
pins an older TorchRL (0.11) than the trainers use. Install it in a venv of its own
(examples/README.md), then::

    .venv-benchmarl/bin/python examples/benchmarl_task.py [--frames 20000] [--algorithm iql]

The task reuses BenchMARL's PettingZoo task class, which reads the specs from TorchRL's
``PettingZooWrapper``; only the constructor and a few facts differ. ``finished="stay"``
keeps both robots in every step, so the wrapper needs no mask. Run here in such a venv
(BenchMARL 1.5.2, TorchRL 0.11.1, torch 2.13 CPU): IQL with the default 20 000 frames reached a
greedy team return of 576 (team optimum 776) in 86 s (seed 0); QMIX and MAPPO ran on 2000
frames. The last line reads ``BenchMARL ALGORITHM on warehouse/fleet: greedy team return R
after F frames, team optimum 776``.
"""

import argparse
import tempfile

import torch
from benchmarl.algorithms import IppoConfig, IqlConfig, MappoConfig, QmixConfig, VdnConfig
from benchmarl.environments import PettingZooClass, Task
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models import MlpConfig
from torchrl.envs.libs.pettingzoo import PettingZooWrapper
from torchrl.envs.utils import ExplorationType, set_exploration_type

import warehouse

ALGORITHMS = {
    "iql": IqlConfig,
    "vdn": VdnConfig,
    "qmix": QmixConfig,
    "ippo": IppoConfig,
    "mappo": MappoConfig,
}


class WarehouseClass(PettingZooClass):
    """How BenchMARL builds the task: the config is ``warehouse.parallel_env``'s keywords."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        # Not vectorised: BenchMARL batches num_envs copies in a SerialEnv itself.
        return lambda: PettingZooWrapper(
            warehouse.parallel_env(**self.config, finished="stay"),
            categorical_actions=True,
            return_state=True,  # env.state() feeds the QMIX mixer and MAPPO's critic
            device=device,
            seed=seed,
        )

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_state(self) -> bool:
        return True

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return self.config["max_steps"]

    @staticmethod
    def env_name() -> str:
        return "warehouse"


class WarehouseTask(Task):
    """The task names; ``get_task(config=...)`` takes the config directly (no yaml)."""

    FLEET = None

    @staticmethod
    def associated_class():
        return WarehouseClass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000, help="env steps to train")
    parser.add_argument("--algorithm", choices=sorted(ALGORITHMS), default="iql")
    parser.add_argument("--seed", type=int, default=0, help="seed of the run (0)")
    args = parser.parse_args()

    fleet = dict(map="fleet_3", n_robots=2, max_steps=100)
    task = WarehouseTask.FLEET.get_task(config=fleet)
    config = ExperimentConfig.get_from_yaml()
    config.max_n_frames = args.frames
    config.lr = 1e-3  # BenchMARL's 5e-5 suits its millions of frames, not a CPU minute
    for kind in ("on_policy", "off_policy"):
        setattr(config, f"{kind}_collected_frames_per_batch", 1000)
        setattr(config, f"{kind}_n_envs_per_worker", 2)
    config.off_policy_n_optimizer_steps = 100
    config.on_policy_n_minibatch_iters = 4
    config.on_policy_minibatch_size = 250
    config.evaluation = False
    config.render = False
    config.loggers = ["csv"]
    config.create_json = False
    config.save_folder = tempfile.mkdtemp(prefix="benchmarl-warehouse-")

    experiment = Experiment(
        task=task,
        algorithm_config=ALGORITHMS[args.algorithm].get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=config,
    )
    experiment.run()

    # One greedy episode (the world has no randomness).
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = experiment.test_env.rollout(
            max_steps=fleet["max_steps"], policy=experiment.policy
        )
    team = rollout["next", "robot", "reward"].sum().item()
    optimum = warehouse.solve(warehouse.load_map(fleet["map"]).with_robots(2)).total_return
    print(
        f"BenchMARL {args.algorithm} on warehouse/fleet: greedy team return {team:g} "
        f"after {experiment.total_frames} frames, team optimum {optimum:g}"
    )


if __name__ == "__main__":
    main()
