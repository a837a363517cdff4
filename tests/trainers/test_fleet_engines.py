"""The fleet engines: the batched fleet env against the PettingZoo wrapper, team rows, both
engines computing the same run, a batch against separate runs, and a short learning run of
every fleet learner."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import warehouse
from trainers import TrainConfig, train
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.engines.batched_env import BatchedEnv
from trainers.engines.rows import team_rows
from trainers.engines.wrapper import make_env
from trainers.worlds import WorldSpec

from .helpers import metrics_without_wall

FLEET_TINY = dict(episodes=6, buffer_size=200, batch_size=16, max_steps=60, quiet=True)
#: Two robots, two pieces, 3 steps and 4 steps apart from the goal (team optimum 393).
TWO_ROOMS = "SP.G\nS.P.\n"


def _same_entries(ours, theirs, where) -> None:
    for key in theirs.keys(True, True):
        expected = theirs.get(key)
        got = ours.get(key)[0]
        assert torch.equal(got.to(expected.dtype), expected), (where, key)


@pytest.mark.parametrize("state", [False, True])
@pytest.mark.parametrize(
    "world", [WorldSpec("fleet_3", max_steps=40), WorldSpec("fleet_corridor", 5, max_steps=25)]
)
@pytest.mark.slow
def test_batched_fleet_env_gives_what_the_pettingzoo_wrapper_gives(world, state):
    """Entry for entry, resets included; with ``state`` also the world's state, which the
    wrapper takes from the PettingZoo env's ``state()``."""
    wrapped = make_env(world.build(), seed=0, return_state=state)
    batched = BatchedEnv([world], world_state=state)
    check_env_specs(batched)
    assert ("state" in list(wrapped.observation_spec.keys())) == state
    a, b = wrapped.reset(), batched.reset()
    _same_entries(b, a, "reset")
    rng = np.random.default_rng(3)
    for t in range(300):
        action = torch.as_tensor(rng.integers(0, 4, size=world.layout().n_robots))
        a.set(("robot", "action"), action)
        b.set(("robot", "action"), action[None])
        a, b = wrapped.step(a), batched.step(b)
        _same_entries(b["next"], a["next"], t)
        if bool(a["next", "done"]):
            a, b = wrapped.reset(), batched.reset()
            _same_entries(b, a, f"reset after {t}")
        else:
            a, b = a["next"], b["next"]


def test_batched_fleet_env_resets_only_the_finished_worlds():
    env = BatchedEnv([WorldSpec("fleet_corridor", max_steps=4)] * 3)
    td = env.reset()
    td.set(("robot", "action"), torch.tensor([[0, 0], [3, 2], [0, 0]]))
    out = env.step(td)["next"]
    out.set("_reset", torch.tensor([[True], [False], [False]]))
    after = env.reset(out)
    position = ("robot", "info", "position")
    assert after[position][1].tolist() == out[position][1].tolist(), "world 1 goes on"
    assert after[position][0].tolist() == [[0, 0], [0, 12]], "world 0 starts afresh"


def test_team_rows_of_a_scripted_episode():
    """fleet_corridor: robot 0 walks right along the top row onto the junction and down to
    the goal; robot 1 bumps against the border until the step limit."""
    world = WorldSpec("fleet_corridor", max_steps=12)
    env = BatchedEnv([world])
    td = env.reset()
    steps = []
    plan = [3, 3, 3, 3, 3, 3, 1, 1, 1] + [0] * 3  # robot 0; robot 1 always up (a bump)
    for action in plan:
        td.set(("robot", "action"), torch.tensor([[action, 0]]))
        step = env.step(td)
        steps.append(step.clone())
        td = step["next"].exclude(("robot", "reward"))
    rows = team_rows(torch.stack(steps), truncation_as_terminal=False)[:, 0]  # [T]
    assert rows["mask"][:, 0].tolist() == [True] * 9 + [False] * 3
    assert rows["next", "robot_terminated"][:, 0, 0].tolist() == [False] * 8 + [True] + [False] * 3
    assert rows["next", "mask"][:, 0].tolist() == [True] * 8 + [False] * 4
    assert rows["next", "mask"][:, 1].all(), "a robot cut off by the limit still bootstraps"
    per_robot = rows["next", "robot_reward"].squeeze(-1)
    assert torch.equal(rows["next", "reward"].squeeze(-1), per_robot.sum(-1))
    assert per_robot[:, 1].tolist() == [-11.0] * 12
    # robot 0: the piece at (0, 3) on step 3, the goal with it on step 9, then nothing
    assert per_robot[:, 0].tolist() == [-1, -1, 99, -1, -1, -1, -1, -1, 99, 0, 0, 0]
    assert rows["next", "done"].squeeze(-1).tolist() == [False] * 11 + [True]
    assert not rows["next", "terminated"].any(), "robot 1 was truncated: the team bootstraps"
    thesis = team_rows(torch.stack(steps), truncation_as_terminal=True)
    assert thesis[-1, 0]["next", "terminated"].item()
    assert thesis[-1, 0]["next", "robot_terminated"][1].item()


@pytest.mark.parametrize(
    "agent, extra",
    [
        ("dqn", {}),
        ("dqn", {"agent_id": True, "target": "hard", "double": True, "updates_per_step": 2}),
        ("vdn", {"target": "soft"}),
        ("qmix", {"target": "hard", "target_interval": 7, "agent_id": True}),
        ("qmix", {"target": "soft", "mixing_state": "world"}),
        ("vdn", {"capacity": 1}),  # docs/RULES.md section 10.5, through the rules
    ],
)
@pytest.mark.slow
def test_fleet_engines_compute_the_same_run(agent, extra, tmp_path):
    runs = []
    for engine in ("pettingzoo", "batched"):
        out = tmp_path / engine
        config = TrainConfig(
            map="fleet_corridor", agent=agent, engine=engine, out=str(out), **FLEET_TINY, **extra
        )
        runs.append(train(config))
    pettingzoo, batched = (metrics_without_wall(tmp_path / e) for e in ("pettingzoo", "batched"))
    assert pettingzoo == batched
    assert runs[0].summary["greedy"] == runs[1].summary["greedy"]
    first, second = (torch.load(r.run_dir / "checkpoint.pt", weights_only=False) for r in runs)
    # the engine that wrote each checkpoint, and the learner (a QMIX run's says "qmix")
    assert (first["kind"], first["agent"]) == ("pettingzoo", agent)
    assert (second["kind"], second["agent"]) == ("batched", agent)
    for key, value in first["network"].items():
        assert torch.equal(value, second["network"][key]), key


@pytest.mark.slow
def test_a_fleet_with_a_capacity_is_graded_against_its_team_optimum(tmp_path):
    config = TrainConfig(
        map="fleet_split", agent="qmix", capacity=1, out=str(tmp_path), **FLEET_TINY
    )
    summary = train(config).summary
    optimum = warehouse.solve("fleet_split", capacity=1)
    assert optimum.exact and optimum.total_return < warehouse.solve("fleet_split").total_return
    assert summary["optimal"]["return"] == optimum.total_return
    ceiling = warehouse.gamma_ceiling("fleet_split", config.gamma, capacity=1)
    assert summary["ceiling"]["return"] == ceiling.total_return


@pytest.mark.parametrize("agent", ["dqn", "qmix"])
@pytest.mark.slow
def test_a_fleet_batch_equals_its_simulations_run_apart(agent):
    config = TrainConfig(agent=agent, target="hard", **FLEET_TINY)
    specs = [SimulationSpec(WorldSpec("fleet_split", max_steps=60), seed) for seed in (0, 4, 9)]
    together = train_simulations(specs, config)
    for spec in specs:
        (alone,) = train_simulations([spec], config)
        (mine,) = [r for r in together if r.spec == spec]
        assert [r.total_return for r in mine.rows] == [r.total_return for r in alone.rows]
        assert [r.robot_blocks for r in mine.rows] == [r.robot_blocks for r in alone.rows]
        for key, value in alone.network.items():
            assert torch.allclose(value, mine.network[key], atol=1e-5), key


def test_a_fleet_batch_must_share_one_world():
    specs = [SimulationSpec(WorldSpec("fleet_split")), SimulationSpec(WorldSpec("fleet_3"))]
    with pytest.raises(ValueError, match="shares one world"):
        train_simulations(specs, TrainConfig(**FLEET_TINY))


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["dqn", "vdn", "qmix"])
def test_every_fleet_learner_learns_the_team_optimum_of_a_small_map(agent, tmp_path):
    path = tmp_path / "two_rooms.txt"
    path.write_text(TWO_ROOMS)
    optimum = warehouse.solve(warehouse.load_map(str(path)))
    # settings under which each learner was optimally performed in seeds 0-3 (QMIX with a
    # hard target every 50 updates and lr 0.005 was only in 1 of 4)
    config = TrainConfig(
        map=str(path), agent=agent, episodes=300, buffer_size=1000, batch_size=64,
        max_steps=40, eps_decay=0.96, eps_min=0.05, target="soft", lr=0.001,
        engine="batched", out=str(tmp_path / "run"), quiet=True,
    )  # fmt: skip
    summary = train(config).summary
    assert summary["optimal"]["return"] == optimum.total_return
    assert summary["greedy"]["result"] == "optimally performed", summary["greedy"]


@pytest.mark.parametrize("world", [WorldSpec("fleet_split", 5), WorldSpec("fleet_4", 3)])
def test_the_compact_mixing_state_is_each_robots_pieces_array_and_position(world):
    """QMIX's compact state (``mixing_state = "compact"``) skips ``vision_columns`` columns of
    each observation; what is left must be the robot's pieces array (1 its own, 0.5
    another's, 0 on the floor) and its position over (M - 1, N - 1), computed here from the
    world's state."""
    from trainers.engines.network_parts import vision_columns

    env = BatchedEnv([world] * 2)
    layout = env.layout
    skip = vision_columns(env.robots, env.config)
    assert skip == 4 * world.vision**2
    rng = np.random.default_rng(0)
    td = env.reset()
    owners_seen = set()
    for _ in range(60):
        state = env._world.state
        obs = td["robot", "observation"].numpy()
        for s in range(2):
            for i in np.flatnonzero(state.active[s]):
                owner = state.owner[s]
                pieces = [1.0 if o == i else 0.5 if o >= 0 else 0.0 for o in owner]
                row, col = state.positions[s, i]
                place = [row / (layout.height - 1), col / (layout.width - 1)]
                assert obs[s, i, skip:].tolist() == pytest.approx(pieces + place)
                owners_seen.update(owner.tolist())
        td.set(("robot", "action"), torch.from_numpy(rng.integers(0, 4, (2, layout.n_robots))))
        td = env.step_and_maybe_reset(td)[1]
    assert len(owners_seen) > 1, "some piece was collected on the way"


def test_evaluate_shows_a_fleets_robots_at_the_goal_and_refused_moves(tmp_path):
    """``warehouse evaluate`` on a fleet run: each episode line says how many robots reached
    the goal and how many moves another robot refused, matching the greedy episode."""
    from trainers import TrainConfig, train
    from trainers.cli import evaluate_run

    run = train(
        TrainConfig(map="fleet_corridor", episodes=2, max_steps=15, quiet=True,
                    out=str(tmp_path / "f"))
    )  # fmt: skip
    greedy = run.summary["greedy"]
    line = [x for x in evaluate_run(run.run_dir) if x.startswith("episode 1")][0]
    assert f"{greedy['robots_at_goal']} of 2 robots at the goal" in line
    blocks = greedy["robot_blocks"]
    assert f"{blocks} move{'' if blocks == 1 else 's'} refused by another robot" in line
    solo = train(TrainConfig(map="simple_1", episodes=1, max_steps=5, quiet=True,
                             out=str(tmp_path / "s")))  # fmt: skip
    assert "robots at the goal" not in next(iter(evaluate_run(solo.run_dir)))


def test_a_fleet_beyond_the_exact_search_trains_and_reports_its_plan_and_bound(tmp_path, cli):
    """Seven robots: the solver gives a plan and a bound; a run finishes, grades against both
    and says so (the generated map is none of the bundled ones)."""
    import json

    import warehouse

    layout = warehouse.generate_map(8, 8, 3, robots=7, walls=0.1, seed=3)
    path = tmp_path / "seven.txt"
    path.write_text(warehouse.format_layout(layout))
    plan = warehouse.solve(layout)
    assert not plan.exact and plan.bound > plan.total_return
    out = tmp_path / "run"
    code, stdout, err = cli("train", "--map", path, "--agent", "qmix", "--preset", "fleets",
                            "--vision", "5", "--episodes", "1", "--max-steps", "20",
                            "--out", out, "--quiet")  # fmt: skip
    assert code == 0, err
    optimal = json.loads((out / "summary.json").read_text())["optimal"]
    assert (optimal["return"], optimal["bound"], optimal["exact"]) == (
        plan.total_return, plan.bound, False
    )  # fmt: skip
    assert f"best team plan found {plan.total_return:g} in" in stdout
    assert f"the optimum at most {plan.bound:g}" in stdout
