"""The dynamic warehouse (docs/RULES.md section 10): layouts as data, a new layout every
episode, the agnostic observation, moving pieces and the collect action."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils.conversions import parallel_to_aec

import warehouse
from warehouse import rules
from warehouse.layouts import TEST_SEED_BASE, layout_source
from warehouse.types import ABSENT, LayoutSet, ObservationConfig, Rewards

SPEC = "generated:5-7x5-7:p1-3:w0.2"
MIXED = ["simple_1", "simple_3", "complex_2", "complex_4", "warehouse_10x12"]


def _random_batch(layouts, rng, steps, collect, config):
    """Step a mixed batch of layouts and each layout alone with the same actions; yield both."""
    layout_set = LayoutSet(layouts)
    ids = np.arange(len(layouts))
    batch = rules.initial_state(layout_set, layout_id=ids)
    alone = [rules.initial_state(one) for one in layouts]
    for _ in range(steps):
        actions = rng.integers(0, warehouse.n_actions(collect), (len(layouts), 1))
        batch, out = rules.step(layout_set, batch, actions, Rewards(), 60, collect)
        obs = rules.observe(layout_set, batch, config)
        for i, one in enumerate(layouts):
            alone[i], one_out = rules.step(
                one, alone[i], actions[i : i + 1], Rewards(), 60, collect
            )
            yield i, one, batch, out, obs, alone[i], one_out


@pytest.mark.parametrize("collect", ["step", "action"])
def test_a_mixed_batch_steps_each_world_as_its_layout_alone(collect):
    rng = np.random.default_rng(0)
    layouts = [warehouse.load_map(name) for name in MIXED]
    config = ObservationConfig(vision=3)
    for i, one, batch, out, obs, alone, one_out in _random_batch(layouts, rng, 80, collect, config):
        assert (batch.positions[i] == alone.positions[0]).all()
        assert (batch.active[i] == alone.active[0]).all()
        p = one.n_pieces
        assert (batch.owner[i, :p] == alone.owner[0]).all() and (batch.owner[i, p:] == ABSENT).all()
        for field in ("reward", "terminated", "truncated", "blocked", "collected"):
            assert getattr(out, field)[i, 0] == getattr(one_out, field)[0, 0], field
        single = rules.observe(one, alone, config)[0, 0]
        width = 27
        assert (obs[i, 0, :width] == single[:width]).all()  # vision
        assert (obs[i, 0, width : width + p] == single[width : width + p]).all()  # pieces array
        assert (obs[i, 0, width + p : -2] == 0).all()  # padding slots of a smaller layout
        assert (obs[i, 0, -2:] == single[-2:]).all()  # the world's own map scales the position


def test_collect_action_rules_by_hand():
    """simple_3: robot at (0,0), a piece at (0,4); stepping onto a piece no longer collects."""
    layout = warehouse.load_map("simple_3")
    state = rules.initial_state(layout)
    state.positions[0, 0] = (1, 4)
    after, out = rules.step(layout, state, [[warehouse.UP]], collect="action")
    assert tuple(after.positions[0, 0]) == (0, 4) and not out.collected[0, 0]
    assert out.reward[0, 0] == -1 and (after.owner == -1).all()
    after2, out2 = rules.step(layout, after, [[warehouse.COLLECT]], collect="action")
    assert out2.collected[0, 0] and out2.reward[0, 0] == 99 and after2.owner[0, 0] == 0
    after3, out3 = rules.step(layout, after2, [[warehouse.COLLECT]], collect="action")
    assert not out3.collected[0, 0] and out3.reward[0, 0] == -1  # nothing left here: energy
    assert tuple(after3.positions[0, 0]) == (0, 4) and not out3.blocked[0, 0]
    with pytest.raises(ValueError, match=r"3 \(right\)$"):
        rules.step(layout, state, [[4]])  # COLLECT does not exist under the thesis's rule
    _, thesis = rules.step(layout, state, [[warehouse.UP]])
    assert thesis.collected[0, 0] and thesis.reward[0, 0] == 99


def test_a_collecting_robot_blocks_who_aims_at_its_cell():
    layout = warehouse.parse_map("S.S\n...\n.PG", name="two")
    state = rules.initial_state(layout)  # robots at (0,0) and (0,2)
    state.positions[0, 0] = (2, 1)  # robot 0 on the piece, robot 1 comes down at it
    state.positions[0, 1] = (1, 1)
    after, out = rules.step(layout, state, [[warehouse.COLLECT, warehouse.DOWN]], collect="action")
    assert out.collected[0, 0] and not out.blocked[0, 0]
    assert out.blocked[0, 1] and tuple(after.positions[0, 1]) == (1, 1)


@pytest.mark.parametrize("seed", range(6))
def test_the_collect_action_costs_one_step_per_piece(seed):
    """Independent of the solver's search: the plans that visit every piece are the same under
    both rules, and the collect action adds exactly one step per piece."""
    layout = warehouse.generate_map(6, 6, 1 + seed % 3, seed=seed)
    step_mode = warehouse.solve(layout)
    action_mode = warehouse.solve(layout, collect="action")
    assert action_mode.total_return == step_mode.total_return - layout.n_pieces
    env = warehouse.parallel_env(map=layout, collect="action")
    env.reset()
    total = sum(env.step({"robot_0": a})[1]["robot_0"] for a in action_mode.actions)
    assert total == action_mode.total_return and not env.agents
    assert warehouse.Action.COLLECT in action_mode.actions


def test_moving_pieces_keep_their_rule():
    """p = 1: every piece with a free neighbour moves one cell; never onto a wall, the goal,
    a robot or another piece; the same seed gives the same motion."""
    layout = warehouse.generate_map(7, 7, 4, seed=3)
    logs = []
    for _ in range(2):
        env = warehouse.parallel_env(map=layout, piece_motion=1.0)
        env.reset(seed=11)
        log, rng = [], np.random.default_rng(5)
        while env.agents:
            before = env.state_arrays
            env.step({"robot_0": int(rng.integers(4))})
            after = env.state_arrays
            log.append(after.pieces.copy())
            cells = [tuple(c) for c, o in zip(after.pieces[0], after.owner[0]) if o == -1]
            assert len(set(cells)) == len(cells)
            for (r, c), (r0, c0), o in zip(after.pieces[0], before.pieces[0], after.owner[0]):
                if o != -1:
                    continue
                assert abs(r - r0) + abs(c - c0) <= 1
                assert not layout.walls[r, c] and (r, c) != layout.goal
                assert not (after.active[0, 0] and (r, c) == tuple(after.positions[0, 0]))
        logs.append(np.array(log))
    assert np.array_equal(logs[0], logs[1])
    assert np.abs(np.diff(logs[0], axis=0)).sum() > 0  # they do move


def test_no_motion_is_the_static_world():
    layout = warehouse.load_map("complex_4")
    plan = warehouse.solve(layout).actions
    for p in (0.0,):
        env = warehouse.parallel_env(map=layout, piece_motion=p)
        env.reset(seed=1)
        assert sum(env.step({"robot_0": a})[1]["robot_0"] for a in plan) == 774


def test_layout_draws_are_seeded_and_the_splits_disjoint():
    def names(split, seed):
        env = warehouse.parallel_env(layouts=SPEC, split=split, layout_info=True)
        first = env.reset(seed=seed)[1]["robot_0"]["layout"]
        return [first] + [env.reset()[1]["robot_0"]["layout"] for _ in range(30)]

    train, test = names("train", 0), names("test", 0)
    assert train == names("train", 0) and train != names("train", 1)
    seeds = lambda drawn: [int(n.rsplit("-s", 1)[1]) for n in drawn]  # noqa: E731
    assert all(s < TEST_SEED_BASE for s in seeds(train))
    assert all(s >= TEST_SEED_BASE for s in seeds(test))
    grids = {warehouse.load_map(n).rows for n in train}
    assert not grids & {warehouse.load_map(n).rows for n in test}
    for name in train[:5]:  # every drawn name loads, with the optimum the infos state
        layout = warehouse.load_map(name)
        assert 5 <= layout.height <= 7 and 1 <= layout.n_pieces <= 3
    env = warehouse.parallel_env(layouts=SPEC, layout_info=True)
    info = env.reset(seed=3)[1]["robot_0"]
    assert info["optimum"] == warehouse.solve(info["layout"]).total_return == env.optimum()
    plain = warehouse.parallel_env(layouts=SPEC)  # the default: the level only, no solver run
    info = plain.reset(seed=3)[1]["robot_0"]
    assert set(info) == {"position", "carrying", "blocked", "bumped", "steps", "level"}
    assert plain.layout == env.layout and plain.optimum() == env.optimum()


def test_a_list_of_maps_and_a_folder_are_sources(tmp_path):
    for name in ("simple_1", "simple_3"):
        (tmp_path / f"{name}.txt").write_text(warehouse.format_layout(warehouse.load_map(name)))
    for spec in (["simple_1", "simple_3"], str(tmp_path), "simple_1,simple_3"):
        env = warehouse.parallel_env(layouts=spec, layout_info=True)
        env.reset(seed=0)
        seen = {env.reset()[1]["robot_0"]["optimum"] for _ in range(20)}
        assert seen == {188.0, 584.0}
        assert env.observation_space("robot_0").shape == (3 * 9 + 3 + 2,)  # padded to 3 pieces


def _agnostic_by_hand(layout, robot, pieces_left, carrying, rows, cols, max_pieces):
    """The agnostic view built cell by cell (docs/RULES.md section 10.4)."""
    vr, vc = 2 * rows - 1, 2 * cols - 1
    walls, goal, pieces = np.ones((vr, vc)), np.zeros((vr, vc)), np.zeros((vr, vc))
    for i in range(vr):
        for j in range(vc):
            r, c = robot[0] + i - (rows - 1), robot[1] + j - (cols - 1)
            if 0 <= r < layout.height and 0 <= c < layout.width:
                walls[i, j] = layout.walls[r, c]
                goal[i, j] = (r, c) == layout.goal
                pieces[i, j] = (r, c) in pieces_left
    return np.concatenate([walls.ravel(), goal.ravel(), pieces.ravel(), [carrying / max_pieces]])


def test_the_agnostic_observation_is_the_whole_map_around_the_robot():
    env = warehouse.parallel_env(layouts=SPEC, observation="agnostic", observation_max=(7, 7, 3))
    assert env.observation_space("robot_0").shape == (3 * 13 * 13 + 1,)
    obs, infos = env.reset(seed=2)
    rng = np.random.default_rng(0)
    for _ in range(200):
        if not env.agents:
            obs, infos = env.reset()
        state = env.state_arrays
        left = {p for p, o in zip(env.layout.pieces, state.owner[0]) if o == -1}
        expected = _agnostic_by_hand(
            env.layout, tuple(infos["robot_0"]["position"]), left, infos["robot_0"]["carrying"],
            7, 7, 3,
        )  # fmt: skip
        assert np.array_equal(obs["robot_0"], expected.astype(np.float32))
        obs, _, _, _, infos = env.step({"robot_0": int(rng.integers(4))})


def test_api_checkers_pass_with_a_new_layout_every_episode():
    for kwargs in (
        dict(layouts=SPEC),
        dict(layouts=SPEC, observation="agnostic", observation_max=(7, 7, 3), collect="action"),
        dict(layouts="generated:5x6:p2:w0.1:r2", piece_motion=0.2),
    ):
        parallel_api_test(warehouse.parallel_env(**kwargs), num_cycles=300)
        api_test(parallel_to_aec(warehouse.parallel_env(**kwargs)), num_cycles=300)
    from gymnasium.utils.env_checker import check_env

    check_env(gymnasium.make(warehouse.ENV_ID, layouts=SPEC, observation="agnostic").unwrapped)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(layouts="generated:2x2:p5"), "need 7"),
        (dict(layouts="generated:5x5:p1:w0.99"), "no solvable"),
        (dict(layouts="generated:5x5"), "names no piece count"),
        (dict(map="simple_3", piece_motion=1.5), "piece_motion"),
        (dict(map="simple_3", collect="grab"), "collect must be"),
        (dict(map="warehouse_10x12", observation="agnostic"), "larger than the agnostic"),
        (
            dict(layouts="generated:8x8:p2", observation="agnostic", observation_max="7x7:p3"),
            "beyond",
        ),
        (dict(map="simple_3", split="holdout"), "split"),
        (dict(layouts=SPEC, backend="table"), "does not serve"),
    ],
)
def test_bad_dynamic_options_get_one_clear_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        warehouse.parallel_env(**kwargs)


def test_layout_source_specs_read_back():
    source = layout_source("generated:5-7x6:p1-3:w0.3:r2:n10")
    assert source.spec == "generated:5-7x6:p1-3:w0.3:r2:n10"
    assert layout_source(source.spec) == source
    table = {"rows": [5, 7], "cols": 6, "pieces": "1-3", "walls": 0.3, "robots": 2, "levels": 10}
    assert layout_source(table) == source


def test_rendering_draws_pieces_where_they_moved():
    layout = warehouse.load_map("complex_4")
    env = warehouse.parallel_env(map=layout, piece_motion=1.0, render_mode="ansi")
    env.reset(seed=4)
    for _ in range(6):
        env.step({"robot_0": warehouse.UP})
    state = env.state_arrays
    grid = env.render().splitlines()[: layout.height]
    drawn = {(r, c) for r, row in enumerate(grid) for c, ch in enumerate(row) if ch == "P"}
    lying = {tuple(p) for p, o in zip(state.pieces[0].tolist(), state.owner[0]) if o == -1}
    assert drawn == lying and drawn != set(layout.pieces)
    image = warehouse.parallel_env(map=layout, piece_motion=1.0, render_mode="rgb_array")
    image.reset(seed=4)
    assert image.render().shape == (layout.height * 24, layout.width * 24, 3)


def test_torchrls_wrapper_takes_a_new_layout_every_episode_with_numeric_infos():
    """TorchRL's PettingZooWrapper, with its defaults, keeps numeric infos only: the env's
    default (layout_info=False) leaves the name out and keeps the level, from which the same
    layout is rebuilt."""
    pytest.importorskip("torchrl")
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    base = warehouse.parallel_env(layouts=SPEC, max_steps=20)
    env = PettingZooWrapper(base)
    env.set_seed(0)
    rollout = env.rollout(60, break_when_any_done=False)
    levels = rollout.get(("next", "robot", "info", "level"))[:, 0].unique()
    assert len(levels) >= 3  # 60 steps of episodes of at most 20 steps: several layouts
    source = layout_source(SPEC)
    for level in levels.tolist():
        layout = source.layout(int(level))
        assert warehouse.load_map(layout.name) == layout
    info = warehouse.parallel_env(layouts=SPEC, layout_info=True).reset(seed=5)[1]["robot_0"]
    assert info["layout"] == source.layout(info["level"]).name
