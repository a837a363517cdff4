"""Greedy policy selection (``greedy_every``): training unchanged, the pick equal to an
independent computation from plain runs, every engine and a resumed run picking alike."""

from __future__ import annotations

import pytest
import torch

from trainers import ConfigError, TrainConfig, resume, train
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.worlds import WorldSpec

from .helpers import TINY, metrics_without_wall

#: simple_1, seed 0: its greedy episodes after episodes 2, 4, ... differ, and one before the
#: last is better than the final weights' (the selection has something to pick).
PICKING = TrainConfig(**{**TINY, "episodes": 12, "seed": 0, "greedy_every": 2})


def _network(run) -> dict:
    return torch.load(run.run_dir / "checkpoint.pt", weights_only=True)["network"]


def _rows(result) -> list[str]:
    """A simulation's episode rows as text (NaN, a loss before learning, equal to NaN)."""
    return [repr(row) for row in result.rows]


def _equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module")
def picked(tmp_path_factory):
    """The run with selection, the same run without it, and a plain run of every multiple."""
    root = tmp_path_factory.mktemp("selection")
    run = train(PICKING.replace(out=str(root / "picked")))
    plain = {
        m: train(PICKING.replace(greedy_every=0, episodes=m, out=str(root / f"plain{m}")))
        for m in range(2, PICKING.episodes + 1, 2)
    }
    return run, plain


@pytest.mark.slow
def test_selection_leaves_training_as_it_was_and_picks_what_plain_runs_say(picked):
    run, plain = picked
    final = plain[PICKING.episodes]
    assert metrics_without_wall(run.run_dir) == metrics_without_wall(final.run_dir)
    # A plain run of m episodes ends with the weights the selection played after episode m.
    returns = {m: r.summary["greedy"]["return"] for m, r in plain.items()}
    best = max(returns.values())
    expected = max(m for m, value in returns.items() if value == best)  # a later one wins a tie
    if returns[PICKING.episodes] == best:
        expected = PICKING.episodes
    assert expected != PICKING.episodes, f"the fixture must pick an earlier policy: {returns}"
    greedy = run.summary["greedy"]
    assert greedy["selected_after_episode"] == expected
    assert greedy["return"] == best > returns[PICKING.episodes]
    assert greedy["final_return"] == returns[PICKING.episodes]
    own = ("selected_after_episode", "final_return", "selection_episodes", "selection_env_steps")
    assert {k: v for k, v in greedy.items() if k not in own} == plain[expected].summary["greedy"]
    # the selection's own greedy episodes, one after each multiple: extra env steps, counted
    assert greedy["selection_episodes"] == len(plain)
    assert greedy["selection_env_steps"] == sum(
        r.summary["greedy"]["steps"] for r in plain.values()
    )
    assert _equal(_network(run), _network(plain[expected])), "the picked weights are saved"


@pytest.mark.slow
def test_the_saved_policy_replays_the_summarys_greedy_episode(picked, cli):
    run, _ = picked
    code, stdout, stderr = cli("evaluate", str(run.run_dir))
    assert code == 0, stderr
    assert f"return {run.summary['greedy']['return']:g} in" in stdout, stdout


@pytest.mark.slow
def test_without_selection_the_final_weights_are_the_policy(picked):
    _, plain = picked
    final = plain[PICKING.episodes]
    assert "selected_after_episode" not in final.summary["greedy"]
    state = torch.load(final.run_dir / "checkpoint.pt", weights_only=True)
    assert "selection" not in state
    assert _equal(state["network"], state["training"]["learner"]["network"])


@pytest.mark.slow
def test_the_batched_engine_and_a_batch_of_simulations_pick_as_the_pettingzoo_engine(
    picked, tmp_path
):
    run, _ = picked
    batched = train(PICKING.replace(engine="batched", out=str(tmp_path / "b")))
    assert metrics_without_wall(batched.run_dir) == metrics_without_wall(run.run_dir)
    assert batched.summary["greedy"] == run.summary["greedy"]
    assert _equal(_network(batched), _network(run))
    specs = [SimulationSpec(WorldSpec.of(PICKING), seed) for seed in (0, 1, 2)]
    together = train_simulations(specs, PICKING.replace(quiet=True))
    plain = train_simulations(specs, PICKING.replace(quiet=True, greedy_every=0))
    assert [_rows(r) for r in together] == [_rows(r) for r in plain], "training unchanged"
    for result in together:  # the weights up to the float rounding of a larger batch
        seed = result.spec.seed
        alone = (
            run if seed == 0 else train(PICKING.replace(seed=seed, out=str(tmp_path / str(seed))))
        )
        assert result.greedy == alone.summary["greedy"], seed
        weights = _network(alone)
        for key, value in result.network.items():
            torch.testing.assert_close(value, weights[key], rtol=1e-3, atol=1e-2)


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["pettingzoo", "batched"])
def test_a_run_extended_by_resume_picks_as_the_uninterrupted_run(picked, engine, tmp_path):
    run, _ = picked
    short = train(PICKING.replace(engine=engine, episodes=6, out=str(tmp_path / "run")))
    assert "selection" in torch.load(short.run_dir / "checkpoint.pt", weights_only=True)
    extended = resume(short.run_dir, episodes=PICKING.episodes)
    assert metrics_without_wall(extended.run_dir) == metrics_without_wall(run.run_dir)
    assert extended.summary["greedy"] == run.summary["greedy"]
    assert _equal(_network(extended), _network(run))


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"greedy_every": -1}, "greedy_every must be an integer >= 0"),
        ({"greedy_every": 1.5}, "greedy_every must be an integer"),
        ({"agent": "ippo"}, "greedy_every is not used by agent = ippo"),
        ({"agent": "tabular"}, "greedy_every is not used by agent = tabular"),
        (
            {
                "layouts": "generated:4x4:p1:w0",
                "observation": "agnostic",
                "observation_max": "4x4:p1",
            },
            "a layouts run is graded on held-out layouts",
        ),  # fmt: skip
    ],
)
def test_bad_greedy_every_settings_are_refused_by_name(changes, message):
    with pytest.raises(ConfigError, match=message):
        TrainConfig(map="simple_1", greedy_every=5).replace(**changes).validate()


def test_the_command_line_refuses_a_negative_greedy_every_in_one_line(cli):
    code, _, stderr = cli("train", "--map", "simple_1", "--greedy-every", "-1")
    assert code == 2
    assert stderr.strip() == "warehouse: error: greedy_every must be an integer >= 0, got -1"


@pytest.mark.slow
def test_a_fleet_on_four_worlds_picks_alike_on_the_many_maps_and_batched_engines(tmp_path):
    """QMIX on fleet_corridor, ``envs = 4``, seed 1: a policy kept after episode 8 beats the
    final one on both engines (the episodes of four worlds counted in the order they end)."""
    config = TrainConfig(map="fleet_corridor", agent="qmix", envs=4, episodes=24, seed=1,
                         buffer_size=300, batch_size=32, max_steps=60, quiet=True, plot=False,
                         greedy_every=4)  # fmt: skip
    run = train(config.replace(out=str(tmp_path / "run")))
    assert run.summary["engine"] == "many-maps"
    assert run.summary["greedy"]["selected_after_episode"] == 8
    plain = train(config.replace(greedy_every=0, out=str(tmp_path / "plain")))
    assert metrics_without_wall(run.run_dir) == metrics_without_wall(plain.run_dir)
    (member,) = train_simulations([SimulationSpec(WorldSpec.of(config), 1)], config)
    assert member.greedy == run.summary["greedy"]
    assert _equal(member.network, _network(run))
    # 10 episodes (not a multiple of 4; its last batch ends more), extended to 24
    short = train(config.replace(episodes=10, out=str(tmp_path / "short")))
    extended = resume(short.run_dir, episodes=config.episodes)
    assert metrics_without_wall(extended.run_dir) == metrics_without_wall(run.run_dir)
    assert extended.summary["greedy"] == run.summary["greedy"]
    assert _equal(_network(extended), _network(run))


@pytest.mark.parametrize("name", ["thesis", "fleets"])
def test_a_reproductions_page_says_which_weights_its_greedy_episodes_play(name):
    import json
    from pathlib import Path

    from trainers.experiments.results import results_markdown

    path = Path(__file__).resolve().parents[2] / "docs" / "reproduction" / name / "results.json"
    results = json.loads(path.read_text())
    assert "argmax after the last training episode" in results_markdown(results)
    results["settings"]["agent"]["greedy_every"] = 50
    page = results_markdown(results)
    assert "argmax after the last training episode" not in page
    assert "the best of those played greedily every 50 episodes (`greedy_every`" in page


def test_a_checkpoints_selection_of_another_batch_or_kind_is_refused_by_name():
    from trainers.engines.selection import GreedySelection
    from trainers.runs.checkpoint import CheckpointError

    selection = GreedySelection(5, 2, lambda i: None)
    with pytest.raises(CheckpointError, match="selection holds 3 simulations, not 2"):
        selection.load_state_dict({"best": [None] * 3, "played": [[0, 0]] * 3})
    with pytest.raises(CheckpointError, match="not a greedy selection's state"):
        selection.load_state_dict([None, None])
    selection.load_state_dict({"best": [None, None], "played": [[1, 7], [2, 9]]})
    assert selection.played == [[1, 7], [2, 9]]
