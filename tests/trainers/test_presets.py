"""Presets: ``TrainConfig.preset``, TOML ``preset = ...``, ``--preset``, and what runs report."""

from __future__ import annotations

import json

import pytest

from trainers import ConfigError, TrainConfig, train
from trainers.experiments.sweep import load_grid
from trainers.presets import PRESETS

from .helpers import TINY

#: The strong preset as docs/SCIENCE.md states it (written out, not read from the code).
STRONG = {"updates_per_step": 1, "batch_size": 400, "lr": 0.02, "target": "hard",
          "target_interval": 25, "double": True, "gamma": 0.98,
          "warmup_episodes": 100}  # fmt: skip


def test_presets_set_exactly_their_fields_and_keep_the_network_and_budget():
    assert TrainConfig.preset("thesis") == TrainConfig()
    strong = TrainConfig.preset("strong")
    assert PRESETS["strong"] == STRONG
    changed = {k: v for k, v in strong.to_dict().items() if v != getattr(TrainConfig(), k)}
    assert {k: getattr(strong, k) for k in STRONG} == STRONG
    assert changed == {k: v for k, v in STRONG.items() if k != "updates_per_step"}, "the rest"
    assert (strong.hidden, strong.episodes, strong.max_steps) == (50, 500, 500)
    assert TrainConfig.preset("strong", gamma=0.95, map="complex_4").gamma == 0.95
    strong.validate()
    names = "thesis, strong, fleets, general, ppo"
    with pytest.raises(ConfigError, match=f"preset must be one of {names}; got"):
        TrainConfig.preset("best")


#: The general preset as docs/GENERALISATION.md states it (written out, not read from the code).
GENERAL = {"layouts": "generated:5-7x5-7:p1-4:w0.2", "observation": "agnostic",
           "observation_max": "7x7:p4", "envs": 32, "episodes": 12_000, "max_steps": 80,
           "network": "cnn", "hidden": 256, "hidden_layers": 2, "activation": "relu",
           "lr": 0.001, "buffer_size": 50_000, "batch_size": 128, "update_every": 8,
           "eps_decay": 0.9995, "eps_min": 0.05, "target": "hard", "target_interval": 500,
           "double": True}  # fmt: skip


def test_the_general_preset_in_python_toml_and_flags(tmp_path, cli):
    from trainers.cli import config_from_args
    from warehouse.cli import build_parser

    general = TrainConfig.preset("general").validate()
    assert {k: getattr(general, k) for k in GENERAL} == GENERAL
    changed = {k for k, v in general.to_dict().items() if v != getattr(TrainConfig(), k)}
    assert changed == set(GENERAL), "it sets exactly its fields"
    assert general.gamma == 0.95, "the thesis's discount"
    path = tmp_path / "general.toml"
    path.write_text('preset = "general"\nenvs = 16\n')
    from_file = TrainConfig.from_toml(path)
    assert from_file == general.replace(envs=16)
    parsed = build_parser().parse_args(["train", "--preset", "general", "--hidden", "64"])
    assert config_from_args(parsed) == general.replace(hidden=64)
    from trainers.settings import matching_preset

    longer = general.replace(episodes=24_000, layouts="generated:8x8:p2")
    assert matching_preset(longer) == ("general", {}), "its layouts and budget may change"
    assert matching_preset(general.replace(tau=0.05)) == ("general", {"tau": 0.05})
    # a field of the preset changed, even back to the thesis's value: one change of the preset
    wider = general.replace(observation_max="9x9:p4", network="mlp")
    assert matching_preset(wider) == ("general", {"observation_max": "9x9:p4", "network": "mlp"})
    code, _, err = cli("train", "--preset", "general", "--agent", "vdn")
    assert code == 2 and "the general preset is for agent = dqn" in err


def test_precedence_defaults_preset_file_flags(tmp_path, cli):
    from trainers.cli import config_from_args
    from warehouse.cli import build_parser

    path = tmp_path / "run.toml"
    path.write_text('preset = "strong"\nlr = 0.001\n')

    def config(*args):
        return config_from_args(build_parser().parse_args(["train", *map(str, args)]))

    from_file = config("--config", path)
    assert (from_file.gamma, from_file.batch_size, from_file.lr) == (0.98, 400, 0.001)
    flagged = config("--config", path, "--gamma", "0.9", "--lr", "0.002")
    assert (flagged.gamma, flagged.batch_size, flagged.lr) == (0.9, 400, 0.002)
    replaced = config("--config", path, "--preset", "thesis")
    assert (replaced.gamma, replaced.batch_size, replaced.lr) == (0.95, 100, 0.001)
    assert config("--preset", "strong") == TrainConfig.preset("strong").validate()
    own = tmp_path / "own.toml"
    own.write_text('preset = "strong"\ngamma = 0.9\nupdates_per_step = 2\n')
    mine = config("--config", own)
    assert (mine.gamma, mine.updates_per_step, mine.double) == (0.9, 2, True), "file wins"
    path.write_text('preset = "best"\n')
    code, _, err = cli("train", "--config", path)
    assert code == 2 and f"{path}: preset must be one of thesis, strong, fleets, general" in err
    assert len(err.strip().splitlines()) == 1
    code, _, err = cli("train", "--preset", "best")
    assert code == 2 and "--preset" in err and len(err.strip().splitlines()) == 1
    code, _, err = cli("train", "--preset", "strong", "--agent", "tabular")
    assert code == 2 and "the strong preset is for agent = dqn" in err
    path.write_text('preset = "strong"\nagent = "tabular"\n')
    code, _, err = cli("train", "--config", path)
    assert code == 2 and "the strong preset is for agent = dqn" in err


@pytest.mark.slow
def test_a_run_says_which_preset_it_followed(tmp_path, capsys):
    from trainers.cli import settings_note

    result = train(TrainConfig.preset("strong", **TINY, out=str(tmp_path / "s")))
    summary = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summary["preset"] == "strong"
    assert summary["preset_changes"] == {"buffer_size": 300, "batch_size": 32, "max_steps": 100}
    assert settings_note(result.summary).startswith("the strong preset except max_steps = 100")
    thesis = train(TrainConfig(**TINY, out=str(tmp_path / "t")))
    assert thesis.summary["preset"] == "thesis"
    assert settings_note(thesis.summary).startswith("the thesis's except max_steps = 100")
    exact = {"preset": "strong", "preset_changes": {}, "changed_settings": STRONG}
    assert settings_note(exact) == "the strong preset (docs/SCIENCE.md)"


def test_reproduce_with_the_preset_records_its_fields(tmp_path, cli):
    out = tmp_path / "r"
    code, stdout, err = cli("reproduce", "--preset", "strong", "--experiments", "1",
                            "--seeds", "1", "--episodes", "2", "--out", out)  # fmt: skip
    assert code == 0, err
    agent = json.loads((out / "settings.json").read_text())["agent"]
    assert {k: agent[k] for k in STRONG} == STRONG
    settings = "Settings: the strong preset (updates_per_step = 1, batch_size = 400, lr = 0.02"
    assert settings in (out / "results.md").read_text()
    code, _, err = cli("reproduce", "--experiments", "1", "--seeds", "1", "--episodes", "2",
                       "--out", out)  # fmt: skip
    assert code == 2 and "other settings" in err, "the thesis's settings cannot resume it"


def test_the_fleets_preset_is_the_fleet_suites_default_and_serves_every_learner(tmp_path, cli):
    from trainers.cli import config_from_args
    from warehouse.cli import build_parser

    assert PRESETS["fleets"] == {"target": "soft", "agent_id": True}
    for agent in ("dqn", "vdn", "qmix"):
        args = ["train", "--map", "fleet_corridor", "--agent", agent, "--preset", "fleets"]
        config = config_from_args(build_parser().parse_args(args))
        assert (config.target, config.agent_id, config.agent) == ("soft", True, agent)
    path = tmp_path / "short.toml"
    path.write_text("max_steps = 20\nbuffer_size = 100\nbatch_size = 16\n")
    out = tmp_path / "f"
    args = ["reproduce", "--suite", "fleets", "--experiments", "9", "--seeds", "1",
            "--episodes", "1", "--jobs", "1", "--out", out, "--config", path]  # fmt: skip
    code, _, err = cli(*args)
    assert code == 0, err
    agent = json.loads((out / "settings.json").read_text())["agent"]
    assert (agent["target"], agent["agent_id"], agent["max_steps"]) == ("soft", True, 20)
    assert "Settings: the fleets preset" in (out / "results.md").read_text()
    code, _, err = cli("reproduce", "--suite", "fleets", "--preset", "strong", "--out", out)
    assert code == 2 and "the strong preset is for agent = dqn; these fleets experiments" in err
    assert len(err.strip().splitlines()) == 1
    strong = tmp_path / "strong.toml"
    strong.write_text('preset = "strong"\n')
    code, _, err = cli("reproduce", "--suite", "fleets", "--config", strong, "--out", out)
    assert code == 2 and "train qmix and vdn" in err, "the file's preset, too"
    code, _, err = cli(*args, "--preset", "thesis")  # the thesis's settings: another folder
    assert code == 2 and "other settings" in err
    thesis = tmp_path / "t"
    code, _, err = cli("reproduce", "--experiments", "1", "--seeds", "1", "--episodes", "1",
                       "--out", thesis, "--config", path)  # fmt: skip
    assert code == 0, err
    agent = json.loads((thesis / "settings.json").read_text())["agent"]
    assert (agent["target"], agent["agent_id"]) == ("none", False), "the thesis suite: thesis"


def test_a_grid_may_name_a_preset_and_its_fields_still_vary(tmp_path):
    path = tmp_path / "grid.toml"
    path.write_text('preset = "strong"\nepisodes = 3\n[grid]\ngamma = [0.95, 0.99]\n')
    trials = load_grid(path).trials(tmp_path)
    assert [t.config["gamma"] for t in trials] == [0.95, 0.99]
    for t in trials:
        assert t.config["batch_size"] == 400 and t.config["double"] is True
        assert "preset" not in t.config
    path.write_text('episodes = 3\n[grid]\npreset = ["thesis", "strong"]\n')
    configs = [TrainConfig(**t.config) for t in load_grid(path).trials(tmp_path)]
    assert [c.batch_size for c in configs] == [100, 400]
    path.write_text('preset = "best"\n[grid]\ngamma = [0.9]\n')
    with pytest.raises(ConfigError, match="preset must be one of"):
        load_grid(path)


#: A map whose goal lies next to the start: random episodes take a few steps.
SHORT = "generated-6x6-p1-r1-w0.2-s1011"


@pytest.mark.parametrize("engine", ["pettingzoo", "batched"])
@pytest.mark.slow
def test_the_warm_up_starts_learning_where_the_memory_never_fills(tmp_path, engine):
    from .helpers import read_metrics

    base = dict(map=SHORT, episodes=30, quiet=True, frames_per_batch=1, engine=engine)
    thesis = train(TrainConfig(**base, out=str(tmp_path / "t")))
    assert thesis.summary["updates"] == 0, "30 short episodes never fill 10,000 transitions"
    warm = train(TrainConfig(**base, warmup_episodes=5, updates_per_step=2,
                             out=str(tmp_path / "w")))  # fmt: skip
    rows = read_metrics(tmp_path / "w")
    epsilon = [float(r["epsilon"]) for r in rows]
    assert epsilon[:5] == [1.0] * 5, "fully random during the warm-up"
    assert epsilon[5:8] == pytest.approx([1.0, 0.995, 0.995**2]), "then the thesis's decay"
    after = sum(int(r["steps"]) for r in rows[5:])
    assert warm.summary["updates"] == 2 * after, "updates_per_step for every step after it"
    assert all(r["mean_loss"] == "nan" for r in rows[:5])
    assert all(r["mean_loss"] != "nan" for r in rows[5:])


def test_warmup_episodes_must_be_a_positive_integer():
    with pytest.raises(ConfigError, match="warmup_episodes must be an integer >= 1, got 0"):
        TrainConfig(warmup_episodes=0).validate()
    with pytest.raises(ConfigError, match="warmup_episodes is for agent = dqn or tabular"):
        TrainConfig(map="fleet_split", agent="vdn", warmup_episodes=5).validate()


def test_every_config_field_has_one_role_and_the_lists_follow_from_them():
    """Each TrainConfig field declares one role and its readers (field metadata); the lists
    the code uses are derived from them, and a reproduction either takes a field from its
    agent settings or decides it itself, never both, never neither."""

    from trainers.config import (
        BOOL_FIELDS,
        NETWORK_FIELDS,
        READERS,
        ROLES,
        TABULAR_FIELDS,
        config_fields,
    )
    from trainers.experiments.thesis import AGENT_FIELDS, DECIDED_FIELDS
    from trainers.settings import NOT_SETTINGS

    fields = config_fields()
    for f in fields:
        assert f.metadata.get("role") in ROLES, f.name
        assert f.metadata.get("readers") in READERS, f.name
    names = {f.name for f in fields}
    assert set(AGENT_FIELDS) | set(DECIDED_FIELDS) == names
    assert not set(AGENT_FIELDS) & set(DECIDED_FIELDS)
    assert not set(NETWORK_FIELDS) & set(TABULAR_FIELDS)
    assert set(BOOL_FIELDS) == {f.name for f in fields if isinstance(f.default, bool)}
    learning = {f.name for f in fields if f.metadata["role"] == "learning"}
    assert not learning & set(NOT_SETTINGS), "what decides the numbers is a setting"
    assert {"map", "seed", "out", "quiet", "engine"} <= set(NOT_SETTINGS)
    assert {"tabular_lr", "tabular_init"} <= set(DECIDED_FIELDS), "no drift between them"


def test_a_run_too_short_for_its_schedule_says_what_to_scale():
    """The general preset cut to 2,500 of its 12,000 episodes ends far from its epsilon
    floor: one line names eps_decay and buffer_size with values that fit; those values, and
    the presets at their own budgets, raise nothing."""
    import re

    from trainers.schedule import schedule_fit

    def fit(config):
        return schedule_fit(
            config.episodes, config.buffer_size, config.max_steps, config.eps_init,
            config.eps_decay, config.eps_min, config.warmup_episodes,
        )  # fmt: skip

    for name in ("thesis", "strong", "general"):
        assert fit(TrainConfig.preset(name)) is None, name
    short = TrainConfig.preset("general", episodes=2500)
    line = fit(short)
    # 50,000 rows of episodes of at most 80 steps: at least 625 warm-up episodes, then 1,875
    # decays of 0.9995 from 1.0: 0.39 at the least
    assert line.startswith("--episodes 2500 is short for this schedule: epsilon ends at 0.39")
    decay, buffer = re.search(r"eps_decay to ([\d.]+) and buffer_size to (\d+)", line).groups()
    scaled = short.replace(eps_decay=float(decay), buffer_size=int(buffer))
    assert fit(scaled) is None
    assert 1.0 * float(decay) ** (2500 - int(buffer) / 80) <= 2 * short.eps_min
