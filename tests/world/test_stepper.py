"""The stepper protocol: every implementation gives the rules' transitions, on both faces."""

from __future__ import annotations

import numpy as np
import pytest

import warehouse
from warehouse import rules
from warehouse.fleet_tables import FleetStepper, fleet_tables
from warehouse.stepper import RulesStepper, TableStepper
from warehouse.types import ObservationConfig, Rewards

ONE_ROBOT = ["simple_1", "simple_3", "complex_2", "complex_4", "warehouse_10x12"]
FIELDS = ("reward", "terminated", "truncated", "blocked", "bumped", "collected")


def _reference(layout, config, actions_per_step, max_steps, collect="step"):
    """Each step's outcome and observation from rules.step / rules.observe on one layout,
    restarting the world when it has ended (the independent computation)."""
    state = rules.initial_state(layout)
    for actions in actions_per_step:
        if not state.active.any():
            state = rules.initial_state(layout)
        state, out = rules.step(layout, state, actions[None], Rewards(), max_steps, collect)
        yield out, rules.observe(layout, state, config)[0], state


@pytest.mark.parametrize("collect", ["step", "action"])
def test_table_stepper_b_worlds_equal_the_rules_world_by_world(collect):
    layouts = [warehouse.load_map(name) for name in ONE_ROBOT]
    config = ObservationConfig(3)
    table = TableStepper([(layout, config) for layout in layouts], Rewards(), 40, collect)
    rng = np.random.default_rng(0)
    steps = rng.integers(0, warehouse.n_actions(collect), (200, len(layouts), 1))
    references = [
        _reference(one, config, steps[:, b], 40, collect) for b, one in enumerate(layouts)
    ]
    for actions in steps:
        done = ~table.active
        if done.any():
            table.reset(done)
        out = table.step(actions)
        obs = table.observe()
        for b, reference in enumerate(references):
            ref_out, ref_obs, ref_state = next(reference)
            for field in FIELDS:
                assert getattr(out, field)[b, 0] == getattr(ref_out, field)[0, 0], field
            width = table.obs_widths[b]
            assert np.array_equal(obs[b, 0, :width], ref_obs[0]) and not obs[b, 0, width:].any()
            assert np.array_equal(table.state.positions[b], ref_state.positions[0])


@pytest.mark.parametrize("name", ["simple_3", "complex_4"])
@pytest.mark.parametrize("collect", ["step", "action"])
def test_the_one_world_faces_agree(name, collect):
    """TableStepper's scalar face, RulesStepper's derived face and the rules themselves."""
    layout, config = warehouse.load_map(name), ObservationConfig(3)
    table = TableStepper([(layout, config)], Rewards(), 30, collect)
    solo = TableStepper([(layout, config)], Rewards(), 30, collect)  # through step_solo
    rules_world = RulesStepper(layout, 1, Rewards(), config, 30, collect)
    rules_solo = RulesStepper(layout, 1, Rewards(), config, 30, collect)
    rng = np.random.default_rng(1)
    actions = rng.integers(0, warehouse.n_actions(collect), (300, 1))
    for (ref_out, ref_obs, ref_state), action in zip(
        _reference(layout, config, actions, 30, collect), actions
    ):
        if not table.state.active.any():
            for world in (table, solo, rules_world, rules_solo):
                world.reset()
        a, b = table.step_one(action.tolist()), rules_world.step_one(action.tolist())
        c, d = solo.step_solo(int(action[0])), rules_solo.step_solo(int(action[0]))
        for row in (a[0], b[0], c, d):
            reward, terminated, truncated, blocked, bumped, obs, info = row
            assert (reward, terminated, truncated) == (
                ref_out.reward[0, 0], ref_out.terminated[0, 0], ref_out.truncated[0, 0]
            )  # fmt: skip
            assert blocked == ref_out.blocked[0, 0] and bumped == ref_out.bumped[0, 0]
            assert np.array_equal(obs, ref_obs[0])
            assert tuple(info["position"]) == tuple(ref_state.positions[0, 0])
            assert info["steps"] == ref_state.steps[0]
            assert info["carrying"] == (ref_state.owner[0] == 0).sum()


@pytest.mark.parametrize("name", ["fleet_corridor", "fleet_3"])
def test_fleet_stepper_b_world_face_equals_the_rules(name):
    layout, config = warehouse.load_map(name), ObservationConfig(3)
    fleet = FleetStepper(fleet_tables(layout, Rewards(), config), 25)
    n = layout.n_robots
    actions = np.random.default_rng(2).integers(0, 4, (200, n))
    for (ref_out, ref_obs, ref_state), action in zip(
        _reference(layout, config, actions, 25), actions
    ):
        if not any(fleet.active):
            fleet.reset()
        before = np.array(fleet.active)
        out = fleet.step(action[None])
        for field in FIELDS[:5]:
            assert np.array_equal(
                getattr(out, field)[0, before], getattr(ref_out, field)[0, before]
            )
        assert np.array_equal(fleet.observe()[0], ref_obs)
        assert np.array_equal(fleet.state.positions, ref_state.positions)


def test_set_state_continues_an_episode():
    layout, config = warehouse.load_map("complex_2"), ObservationConfig(3)
    for make in (
        lambda: TableStepper([(layout, config)], Rewards(), 50),
        lambda: RulesStepper(layout, 1, Rewards(), config, 50),
    ):
        first, second = make(), make()
        plan = warehouse.solve(layout).actions
        for a in plan[:7]:
            first.step_one([a])
        second.set_state(first.state.copy())
        for a in plan[7:]:
            x, y = first.step_one([a]), second.step_one([a])
            assert x[0][:5] == y[0][:5] and np.array_equal(x[0][5], y[0][5])
        assert not first.state.active.any() and not second.state.active.any()


@pytest.mark.parametrize("limit", [None, 1, 7])
@pytest.mark.parametrize("name", ["complex_4", "fleet_3"])
def test_the_fast_faces_follow_a_changed_step_limit(name, limit):
    """The table and fleet steppers keep their own threshold: setting ``max_steps`` after
    construction (the env's ``max_cycles``) moves it, None never truncates; compared with
    the rules under that limit."""
    layout, config = warehouse.load_map(name), ObservationConfig(3)
    if layout.n_robots == 1:
        world = TableStepper([(layout, config)], Rewards(), 3)
    else:
        world = FleetStepper(fleet_tables(layout, Rewards(), config), 3)
    world.max_steps = limit
    actions = np.random.default_rng(4).integers(0, 4, (150, layout.n_robots))
    truncations = 0
    for (ref_out, _, _), action in zip(_reference(layout, config, actions, limit), actions):
        if not world.state.active.any():
            world.reset()
        rows = world.step_one(action.tolist())
        for i, row in enumerate(rows):
            if row is not None:
                assert row[2] == ref_out.truncated[0, i]
                truncations += row[2]
    assert (truncations > 0) == (limit is not None)


def test_the_env_shortcut_equals_its_general_path():
    """One robot on a fixed map takes the env's shortcut in step(); with the shortcut off
    the general path gives the same dicts, step by step, resets included."""
    envs = [warehouse.parallel_env(map="complex_2", max_steps=30) for _ in range(2)]
    envs[1]._solo = False  # the general path
    rng = np.random.default_rng(3)
    for env in envs:
        env.reset(seed=0)
    for a in rng.integers(0, 4, 400).tolist():
        out = [env.step({"robot_0": a}) for env in envs]
        for x, y in zip(*out):
            assert x.keys() == y.keys()
            for key in x:
                if isinstance(x[key], dict):
                    assert x[key].keys() == y[key].keys()
                    assert all(np.array_equal(x[key][k], y[key][k]) for k in x[key])
                else:
                    assert np.array_equal(x[key], y[key])
        assert envs[0].agents == envs[1].agents
        if not envs[0].agents:
            for env in envs:
                env.reset()


def test_every_info_has_robot_infos_keys():
    """TableStepper writes robot_info's dict out on its hot path: the same keys and types."""
    from warehouse.stepper import robot_info

    keys = set(robot_info(np.zeros(2, np.int64), 0, 0, 0, 0))
    for name in ("complex_4", "fleet_3"):
        for backend in ("table", "rules"):
            env = warehouse.parallel_env(map=name, backend=backend)
            _, infos = env.reset(seed=0)
            _, _, _, _, after = env.step({a: warehouse.UP for a in env.agents})
            for info in [*infos.values(), *after.values()]:
                assert set(info) == keys
                assert all(type(info[k]) is int for k in ("carrying", "blocked", "bumped", "steps"))


def test_layout_slots_step_and_observe_as_a_set_of_the_layouts_they_hold_now():
    """Slots whose layouts are replaced one by one (the vector env's worlds, each on a new
    level every episode) step, move pieces and observe, in both observation kinds, exactly
    as a LayoutSet made afresh of the layouts the slots hold at that moment."""
    from warehouse.layouts import layout_source
    from warehouse.types import LayoutSet, LayoutSlots

    source = layout_source("generated:4-7x4-7:p0-3:w0.25")
    levels = iter(range(10_000))
    slots = LayoutSlots([source.layout(next(levels)) for _ in range(5)], (7, 7), 3)
    kinds = [ObservationConfig(3), ObservationConfig(3, kind="agnostic", max_rows=7,
                                                     max_cols=7, max_pieces=3)]  # fmt: skip
    rng = np.random.default_rng(0)
    ids = np.arange(5)
    state = rules.initial_state(slots, layout_id=ids, moving_pieces=True)
    for step in range(120):
        if step % 7 == 0:  # a world's episode ends: its slot takes the next level
            slot = int(rng.integers(5))
            slots.put(slot, source.layout(next(levels)))
            fresh = rules.initial_state(slots, layout_id=ids, moving_pieces=True)
            for name in ("positions", "owner", "active", "steps", "pieces"):
                getattr(state, name)[slot] = getattr(fresh, name)[slot]
        now = LayoutSet(list(slots.layouts))
        for config in kinds:
            assert np.array_equal(rules.observe(slots, state, config),
                                  rules.observe(now, state, config)), (step, config)  # fmt: skip
        actions = rng.integers(0, 4, size=(5, 1))
        ours, out = rules.step(slots, state, actions)
        theirs, expected = rules.step(now, state, actions)
        for name in ("positions", "owner", "active", "steps"):
            assert np.array_equal(getattr(ours, name), getattr(theirs, name)), (step, name)
        assert np.array_equal(out.reward, expected.reward)
        draws = rng.random((5, 3, 2))
        state = rules.move_pieces(slots, ours, 0.3, draws)
        assert np.array_equal(state.pieces, rules.move_pieces(now, theirs, 0.3, draws).pieces)


def test_more_slot_sets_than_the_rules_caches_hold_are_each_derived_once():
    """Single envs on a layout source each keep one ``LayoutSlots``; with more of them alive
    than the rules' LRU caches hold (a ``SyncVectorEnv`` of 128 envs) every step used to
    rebuild a slot set's arrays, and every rebuilt one watched the slots again: a leak that
    grew by a watcher a step and a fifth of the step rate. Each env must still step as a
    lone env of its seed does."""
    count = rules._cached_geometry.cache_info().maxsize + 6
    settings = dict(layouts="generated:5x5:p1-2:w0.15", observation="agnostic",
                    observation_max=(5, 5, 2), max_steps=12)  # fmt: skip
    envs = [warehouse.PieceCollectEnv(**settings) for _ in range(count)]
    lone = warehouse.PieceCollectEnv(**settings)
    rng = np.random.default_rng(0)
    actions = rng.integers(4, size=(30, count))
    seen = [[env.reset(seed=i)[0]] for i, env in enumerate(envs)]
    for row in actions:
        for i, env in enumerate(envs):
            obs, _, term, trunc, _ = env.step(int(row[i]))
            seen[i].append(env.reset()[0] if term or trunc else obs)
    slots = {id(env.unwrapped._env._slot_stepper.layouts): env for env in envs}
    assert len(slots) == count
    for env in envs:
        assert len(env.unwrapped._env._slot_stepper.layouts._watchers) <= 3
    for i in (0, count - 1):  # against a lone env of the same seed and actions
        expected = [lone.reset(seed=i)[0]]
        for action in actions[:, i]:
            obs, _, term, trunc, _ = lone.step(int(action))
            expected.append(lone.reset()[0] if term or trunc else obs)
        assert all(np.array_equal(a, b) for a, b in zip(seen[i], expected, strict=True))
