"""The engines: the wrapped PettingZoo env, the batched env, and that both engines compute
exactly the same run; the batched engine's own rules, each broken rule failing a test."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import warehouse
from trainers import TrainConfig, train
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.engines.batched_env import BatchedEnv
from trainers.engines.rows import step_arrays, team_rows
from trainers.engines.wrapper import make_env
from trainers.q_learner import ROBOT_ROW_KEYS
from trainers.worlds import WorldSpec, make_world

from .helpers import TINY, metrics_without_wall, read_metrics

WORLDS = [
    WorldSpec("simple_3"),
    WorldSpec("complex_4", 0),
    WorldSpec("simple_1", 5),
    WorldSpec("complex_2", 3, pieces_array=False),
]
SMALL = TrainConfig(episodes=10, buffer_size=300, batch_size=32, max_steps=80)


# -- the wrapped PettingZoo env -------------------------------------------------------------


@pytest.mark.parametrize("map_name, n_robots", [("simple_3", 1), ("fleet_3", 3)])
def test_wrapped_env_passes_check_env_specs_with_pinned_keys(map_name, n_robots):
    env = make_env(make_world(TrainConfig(map=map_name, n_robots=n_robots)), seed=0)
    check_env_specs(env)
    td = env.rollout(5)
    width = env.observation_spec["robot", "observation"].shape[-1]
    assert td["robot", "observation"].shape[-2:] == (n_robots, width)
    assert td["robot", "action"].shape[-1] == n_robots
    assert td["next", "robot", "reward"].shape[-2:] == (n_robots, 1)
    for key in ("done", "terminated", "truncated"):
        assert ("next", "robot", key) in td.keys(True)
    for key in ("position", "carrying", "blocked", "bumped", "steps"):
        assert ("robot", "info", key) in td.keys(True)
    assert (("robot", "mask") in td.keys(True)) == (n_robots > 1)


def test_lean_step_gives_what_torchrls_own_wrapper_gives():
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    for n_robots in (1, 3):
        config = TrainConfig(map="fleet_3", n_robots=n_robots, max_steps=60)
        fleet = n_robots > 1
        ours = make_env(make_world(config), seed=0)
        theirs = PettingZooWrapper(
            make_world(config), use_mask=fleet, done_on_any=False if fleet else None, seed=0
        )
        ours.set_seed(0)
        a, b = ours.reset(), theirs.reset()
        rng = np.random.default_rng(1)
        for _ in range(120):
            action = torch.as_tensor(rng.integers(0, 4, size=n_robots))
            a.set(("robot", "action"), action)
            b.set(("robot", "action"), action.clone())
            a, b = ours.step(a), theirs.step(b)
            for key in b["next"].keys(True, True):
                assert torch.equal(a["next", key], b["next", key]), key
            if bool(b["next", "done"]):
                a, b = ours.reset(), theirs.reset()
            else:
                a, b = a["next"].clone(), b["next"].clone()


def test_one_robot_rows_are_its_transitions_and_apply_the_truncation_switch():
    """The wrapper's one-robot steps (no mask: the robot acts at every step) as team rows of
    n = 1: each row holds the step's own transition, and only the thesis switch stops the
    step limit from bootstrapping."""
    env = make_env(make_world(TrainConfig(map="simple_1", max_steps=3)), seed=0)
    td = env.rollout(3).unsqueeze(1)  # [T=3, S=1], truncated at step 3
    rows = team_rows(td, truncation_as_terminal=False, keys=ROBOT_ROW_KEYS)
    assert rows.batch_size == (3, 1)
    assert torch.equal(rows["observation"], td["robot", "observation"])
    assert torch.equal(rows["next", "robot_reward"], td["next", "robot", "reward"])
    assert set(rows.keys(True, True)) == set(ROBOT_ROW_KEYS)
    assert rows["next", "robot_done"][-1].all() and not rows["next", "robot_done"][:-1].any()
    assert not rows["next", "robot_terminated"].any(), "the step limit bootstraps"
    thesis = team_rows(td, truncation_as_terminal=True)
    assert thesis["next", "robot_terminated"][-1].all() and thesis["next", "terminated"][-1]
    assert thesis["mask"].all(), "one robot without a mask acts at every step"


# -- the batched env ------------------------------------------------------------------------


def test_batched_env_specs_and_padding():
    env = BatchedEnv([WorldSpec(**{**w.__dict__, "max_steps": 30}) for w in WORLDS])
    check_env_specs(env)
    assert env.obs_widths == [32, 6, 3 * 25 + 1 + 2, 3 * 9 + 2]
    assert env.observation_spec["robot", "observation"].shape == (4, 1, 78), "n = 1"


def test_batched_env_matches_the_pettingzoo_env_world_by_world():
    env = BatchedEnv([WorldSpec(**{**w.__dict__, "max_steps": 25}) for w in WORLDS])
    worlds = [
        warehouse.parallel_env(
            map=w.map,
            vision=w.vision,
            max_steps=25,
            pieces_array=w.pieces_array,
            position=w.position,
        )  # fmt: skip
        for w in WORLDS
    ]
    td = env.reset()
    for w in worlds:
        w.reset()
    rng = np.random.default_rng(0)
    for _ in range(200):
        actions = torch.as_tensor(rng.integers(0, 4, size=len(WORLDS)))
        td.set(("robot", "action"), actions[:, None])
        out = env.step(td)["next"]
        robot = out["robot"][:, 0]
        for i, w in enumerate(worlds):
            obs, r, term, trunc, info = w.step({"robot_0": int(actions[i])})
            width = env.obs_widths[i]
            assert torch.equal(robot["observation"][i, :width], torch.from_numpy(obs["robot_0"]))
            assert not robot["observation"][i, width:].any(), "padding stays zero"
            assert robot["reward"][i, 0].item() == r["robot_0"]
            assert robot["terminated"][i, 0].item() == term["robot_0"]
            assert robot["truncated"][i, 0].item() == trunc["robot_0"]
            assert out["done"][i, 0].item() == (term["robot_0"] or trunc["robot_0"])
            for key in ("carrying", "steps", "blocked", "bumped"):
                assert robot["info", key][i].item() == info["robot_0"][key], key
            assert robot["info", "position"][i].tolist() == list(info["robot_0"]["position"])
            assert robot["mask"][i].item() == bool(w.agents)
            if not w.agents:
                w.reset()
        reset = out["done"].clone()
        td = env.reset(out.set("_reset", reset)) if reset.any() else out


def test_batched_engine_stores_truncation_as_terminal_only_when_asked():
    env = BatchedEnv([WorldSpec("simple_1", 3, max_steps=4)])
    steps = env.rollout(4, break_when_any_done=False)  # [S=1, T]: truncated at step 4
    steps = steps.transpose(0, 1)
    assert steps["next", "truncated"][-1].all()
    plain = team_rows(steps, truncation_as_terminal=False, keys=ROBOT_ROW_KEYS)
    thesis = team_rows(steps, truncation_as_terminal=True, keys=ROBOT_ROW_KEYS)
    assert not plain["next", "robot_terminated"][-1].any(), "the step limit bootstraps"
    assert thesis["next", "robot_terminated"][-1].all(), "the thesis's terminal step limit"


def test_both_engines_give_the_same_rows_and_episode_arrays_for_one_robot():
    """One robot through the PettingZoo wrapper and through the batched env (S = 1): the
    same actions give the same stored rows and the same episode arrays, entry for entry."""
    config = TrainConfig(map="simple_3", max_steps=12)
    wrapped = make_env(make_world(config), seed=0)
    batched = BatchedEnv([WorldSpec.of(config)])
    rng = np.random.default_rng(3)
    a, b = wrapped.reset(), batched.reset()
    steps_a, steps_b = [], []
    for _ in range(40):
        action = torch.as_tensor(rng.integers(0, 4, size=1))
        a.set(("robot", "action"), action)
        b.set(("robot", "action"), action[None])
        a, b = wrapped.step(a), batched.step(b)
        a.set("epsilon", torch.ones(1))
        b.set("epsilon", torch.ones(1, 1))
        kept = (("robot", "observation"), ("robot", "action"), ("robot", "mask"), "next")
        steps_a.append(a.select(*kept, "epsilon", strict=False).clone())
        steps_b.append(b.select(*kept, "epsilon", strict=False).clone())
        done = bool(a["next", "done"])
        assert done == bool(b["next", "done"])
        a = wrapped.reset() if done else a["next"].clone()
        b = batched.reset() if done else b["next"].clone()
    wrapped_steps = torch.stack(steps_a).unsqueeze(1)  # [T, 1]
    batched_steps = torch.stack(steps_b)  # [T, S=1]
    for thesis in (False, True):
        ra, rb = (team_rows(s, thesis) for s in (wrapped_steps, batched_steps))
        for key in ra.keys(True, True):
            assert torch.equal(ra[key], rb[key]), key
    for x, y in zip(step_arrays(wrapped_steps), step_arrays(batched_steps), strict=True):
        assert np.array_equal(np.asarray(x), np.asarray(y))


# -- the engines agree ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"target": "hard", "target_interval": 50, "double": True, "updates_per_step": 2},
        {"target": "soft", "tau": 0.05, "truncation_as_terminal": True, "max_steps": 40},
        {"map": "complex_2", "vision": 0, "frames_per_batch": 7, "checkpoint_every": 4},
        {"map": "simple_3", "capacity": 1, "max_steps": 60},  # the rules, both engines
    ],
)
@pytest.mark.slow
def test_batched_engine_writes_exactly_the_run_of_the_pettingzoo_engine(tmp_path, changes):
    config = TrainConfig(**{**TINY, "episodes": 10, **changes})
    runs = {
        engine: train(config.replace(engine=engine, out=str(tmp_path / engine)))
        for engine in ("pettingzoo", "batched")
    }
    a, b = (runs[e].run_dir for e in ("pettingzoo", "batched"))
    assert metrics_without_wall(a) == metrics_without_wall(b)
    assert len(read_metrics(a)) == 10
    wa = torch.load(a / "checkpoint.pt", weights_only=True)["network"]
    wb = torch.load(b / "checkpoint.pt", weights_only=True)["network"]
    assert all(torch.equal(wa[k], wb[k]) for k in wa), "identical final weights"
    sa, sb = (runs[e].summary for e in ("pettingzoo", "batched"))
    for key in ("env_steps", "updates", "greedy", "network_layers", "optimal"):
        assert sa[key] == sb[key], key


@pytest.mark.slow
def test_a_batch_of_k_simulations_equals_k_runs_of_the_pettingzoo_engine(tmp_path):
    seeds = (0, 1, 2)
    specs = [SimulationSpec(WorldSpec("simple_1", 3, max_steps=80), seed) for seed in seeds]
    together = train_simulations(specs, SMALL)
    assert [r.spec for r in together] == specs
    for seed, result in zip(seeds, together):
        alone = train(
            SMALL.replace(map="simple_1", seed=seed, quiet=True, out=str(tmp_path / str(seed)))
        )
        rows = read_metrics(alone.run_dir)
        assert [r.total_return for r in result.rows] == [float(r["return"]) for r in rows]
        assert [f"{r.epsilon:.6g}" for r in result.rows] == [r["epsilon"] for r in rows]
        assert [r.steps for r in result.rows] == [int(r["steps"]) for r in rows]
        assert result.greedy == alone.summary["greedy"]
        assert result.env_steps == alone.summary["env_steps"]
    assert together[0].rows != together[1].rows, "seeds differ"


@pytest.mark.slow
def test_s_simulations_of_e_worlds_in_one_batch_equal_s_runs_over_e_worlds(tmp_path):
    """``envs = 4`` in the batched engine (a QMIX fleet; the reproduction's test has one
    robot): every member steps four copies of its world, and each equals ``warehouse train
    --envs 4`` of its seed (the many-maps engine): a batch of one bit for bit, a batch of
    two episode by episode, its weights up to the float rounding of a larger batch's
    matmuls."""
    config = TrainConfig(map="fleet_corridor", agent="qmix", envs=4, episodes=16,
                         buffer_size=300, batch_size=32, max_steps=60, quiet=True,
                         plot=False)  # fmt: skip
    alone = {}
    for seed in (0, 1):
        run = train(config.replace(seed=seed, out=str(tmp_path / str(seed))))
        assert run.summary["engine"] == "many-maps"
        weights = torch.load(run.run_dir / "checkpoint.pt", weights_only=True)["network"]
        alone[seed] = (read_metrics(run.run_dir), run.summary, weights)
    specs = [SimulationSpec(WorldSpec.of(config), seed) for seed in (0, 1)]
    (single,) = train_simulations(specs[:1], config)
    batch = train_simulations(specs, config)
    assert [r.spec for r in batch] == specs
    for result in [single, *batch]:
        rows, summary, weights = alone[result.spec.seed]
        assert [r.episode for r in result.rows] == [int(r["episode"]) for r in rows]
        assert [r.total_return for r in result.rows] == [float(r["return"]) for r in rows]
        assert [r.env_steps for r in result.rows] == [int(r["env_steps"]) for r in rows]
        assert [f"{r.epsilon:.6g}" for r in result.rows] == [r["epsilon"] for r in rows]
        assert result.greedy == summary["greedy"]
        for key, value in weights.items():
            if result is single:
                assert torch.equal(result.network[key], value), key
            else:
                torch.testing.assert_close(result.network[key], value, rtol=1e-3, atol=1e-2)
    assert batch[0].rows != batch[1].rows, "seeds differ"


@pytest.mark.slow
def test_mixed_maps_and_widths_in_one_batch_give_the_same_episodes():
    specs = [
        SimulationSpec(WorldSpec("simple_1", 3, max_steps=80), 0),
        SimulationSpec(WorldSpec("complex_2", 0, max_steps=80), 1),
        SimulationSpec(WorldSpec("simple_3", 3, max_steps=80), 2),
    ]
    together = train_simulations(specs, SMALL)
    for spec, result in zip(specs, together):
        alone = train_simulations([spec], SMALL)[0]
        assert [_row(r) for r in result.rows] == [_row(r) for r in alone.rows]
        assert result.greedy == alone.greedy


def _row(row) -> tuple:
    """A row as ``metrics.csv`` writes it (6 significant digits; NaN equal to NaN)."""
    return tuple(f"{v:.6g}" if isinstance(v, float) else v for v in row.as_metrics().values())


# -- the batched engine's rules -----------------------------------------------------------------


@pytest.mark.parametrize("updates_per_step", [1, 3])
@pytest.mark.slow
def test_batched_engine_learns_only_once_the_memory_is_full(updates_per_step):
    config = SMALL.replace(updates_per_step=updates_per_step, frames_per_batch=4)
    specs = [SimulationSpec(WorldSpec("simple_1", 3, max_steps=80), s) for s in (0, 1)]
    for result in train_simulations(specs, config):
        collected = math.ceil(result.env_steps / 4) * 4  # the finishing batch's last step
        assert result.updates == (collected - config.buffer_size + 1) * updates_per_step
        for row in result.rows:
            if row.env_steps < config.buffer_size:
                assert math.isnan(row.mean_loss) and row.epsilon == 1.0
        assert any(not math.isnan(r.mean_loss) for r in result.rows)
