"""The rows whose simulations each train as a run of their own, written as the reproduction's
simulation files: the fleets suite's actor-critic rows (the Q-learners' simulations, of one
world or of E, train as members of the batched engine's batch).

An IPPO or MAPPO simulation is on-policy (it learns from the batch it just collected, with no
replay memory to share), so it is not a member of the batched engine's batch: each is a
``warehouse train`` run in
``DIR/runs/exp<E>-seed<S>/`` (its own ``config.json``, ``metrics.csv``, checkpoints and
summary). Once it has finished, its episodes and greedy result become
``DIR/simulations/exp<E>-seed<S>.json`` and its policy ``.pt``, in the format the batched
engine writes for the Q-learners (:func:`SimulationResult.as_dict
<trainers.engines.batched.SimulationResult.as_dict>`), so results, report and ``warehouse
evaluate`` read every row alike. A run that was interrupted resumes from its checkpoint
(``trainers.resume``), exactly as an uninterrupted one would have gone.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ..config import TrainConfig
from ..runs.checkpoint import load_checkpoint, save_checkpoint
from ..runs.files import write_json
from ..training import resume, train
from .results import sim_file
from .thesis import Experiment

#: Checkpoint entries that are the run's training state, not its policy (None in the
#: simulation's ``.pt``, a policy-only checkpoint that ``warehouse evaluate`` loads).
TRAINING_STATE = ("training", "worlds")


def run_dir(out: Path, experiment: int, seed: int) -> Path:
    """Where simulation (experiment, seed) of an actor-critic row trains."""
    return out / "runs" / f"exp{experiment}-seed{seed}"


def run_simulation_as_run(
    config: TrainConfig,
    experiment: Experiment,
    seed: int,
    out: Path,
    events=None,
    tensorboard: bool = False,
) -> dict:
    """Train (or resume) simulation ``seed`` of ``experiment`` with the settings ``config``
    (an actor-critic's) and write its
    simulation files; returns the simulation file's dict.
    ``events`` receives ``("episodes", n)`` and ``("finished", 1 if optimally performed else
    0)`` once the run is done; with ``tensorboard`` the run logs to its own folder."""
    folder = run_dir(out, experiment.id, seed)
    simulation = config.replace(
        map=experiment.map, vision=experiment.vision, seed=seed, out=str(folder), quiet=True,
        tensorboard=tensorboard,
    )  # fmt: skip
    if (folder / "config.json").exists():
        summary = resume(folder).summary
    else:
        summary = train(simulation).summary
    data = _simulation_data(folder, summary, simulation, experiment)
    policy = {**load_checkpoint(folder), **dict.fromkeys(TRAINING_STATE)}
    save_checkpoint(sim_file(out, experiment.id, seed, ".pt"), policy)
    write_json(sim_file(out, experiment.id, seed), data)
    if events is not None:
        events.put(("episodes", len(data["returns"])))
        events.put(("finished", int(summary["greedy"]["result"] == "optimally performed")))
    return data


def _simulation_data(folder: Path, summary: dict, config: TrainConfig, experiment) -> dict:
    with open(folder / "metrics.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    spec = experiment.world(config)
    return {
        "spec": {"world": spec.as_dict(), "seed": config.seed, "tag": str(experiment.id)},
        "returns": [float(r["return"]) for r in rows],
        "steps": [int(r["steps"]) for r in rows],
        "pieces": [int(r["pieces"]) for r in rows],
        "reached_goal": [r["reached_goal"] == "1" for r in rows],
        "epsilon": [float(r["epsilon"]) for r in rows],
        "robot_blocks": [int(r["robot_blocks"]) for r in rows],
        # episodes that ended in a collector batch the learner learnt from (0: none)
        "learning_episodes": sum(not math.isnan(float(r["mean_loss"])) for r in rows),
        "env_steps": summary["env_steps"],
        "wall_s": summary["wall_time_s"],
        "greedy": summary["greedy"],
        "experiment": experiment.id,
        "simulations_in_batch": 1,
        "engine": summary["engine"],
    }


__all__ = ["run_dir", "run_simulation_as_run"]
