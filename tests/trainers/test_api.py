"""The trainers package's public names."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_trainers_lists_and_loads_its_lazy_names():
    code = (
        "import sys, trainers; assert 'torch' not in sys.modules; "
        "names = dir(trainers); "
        "assert {'train', 'resume', 'TrainResult', 'load_agent', 'LoadedAgent'} <= set(names); "
        "assert callable(trainers.resume) and isinstance(trainers.LoadedAgent, type); "
        "assert 'torch' in sys.modules"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_train_config_from_toml_reads_a_file_and_names_a_bad_field(tmp_path):
    import pytest

    from trainers import TrainConfig
    from trainers.config import ConfigError

    path = tmp_path / "run.toml"
    path.write_text('preset = "strong"\nmap = "complex_4"\nepisodes = 7\n')
    config = TrainConfig.from_toml(path, seed=5)
    assert (config.map, config.episodes, config.seed) == ("complex_4", 7, 5)
    assert config.target == TrainConfig.preset("strong").target != TrainConfig().target
    path.write_text("episodes = 0\n")
    with pytest.raises(ConfigError, match="episodes must be an integer >= 1"):
        TrainConfig.from_toml(path)
    path.write_text("epsiodes = 3\n")
    with pytest.raises(ConfigError, match=r"run.toml: unknown config field 'epsiodes'"):
        TrainConfig.from_toml(path)


def test_a_world_table_is_the_flat_world_fields_and_bad_ones_name_the_field(tmp_path, cli):
    """``[world]`` holds the world's fields: the same config as the flat file, on the command
    line too; a key that is no world field, one given twice, or a world that is no table,
    is one error naming it; a saved config with a world table loads (the one upgrade)."""
    import pytest

    from trainers import TrainConfig
    from trainers.config import WORLD_FIELDS, ConfigError

    flat, nested = tmp_path / "flat.toml", tmp_path / "nested.toml"
    flat.write_text('agent = "ippo"\nepisodes = 3\nmap = "fleet_3"\nvision = 5\nmax_steps = 40\n')
    nested.write_text(
        'agent = "ippo"\nepisodes = 3\n\n[world]\nmap = "fleet_3"\nvision = 5\nmax_steps = 40\n'
    )
    config = TrainConfig.from_toml(nested)
    assert config == TrainConfig.from_toml(flat)
    assert (config.map, config.vision, config.max_steps) == ("fleet_3", 5, 40)
    assert set(config.world_table()) == set(WORLD_FIELDS) and "agent" not in WORLD_FIELDS
    for text, message in [
        ("[world]\nepisodes = 3\n", "[world] has no field 'episodes' (a top-level field"),
        ("[world]\nmapp = 'x'\n", "[world] has no field 'mapp'"),
        ("map = 'simple_1'\n[world]\nmap = 'simple_3'\n", "map is given both in [world]"),
        ("world = 3\n", "world must be a table of world fields"),
    ]:
        nested.write_text(text)
        with pytest.raises(ConfigError, match=re.escape(message)):
            TrainConfig.from_toml(nested)
        code, _, err = cli("train", "--config", nested)
        assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err
    saved = {**TrainConfig(map="fleet_3").to_dict()}
    world = {name: saved.pop(name) for name in ("map", "vision")}
    assert TrainConfig.from_saved({**saved, "world": world}) == TrainConfig(map="fleet_3")


def test_the_config_holds_the_world_as_one_field():
    """``TrainConfig.world`` is one WorldSettings: built from the flat keywords or given
    whole, read through by each world field, replaced as a whole or field by field; the
    flat dict (config.json) and the flags list every field once, the world's included."""
    import dataclasses

    import pytest

    from trainers import TrainConfig
    from trainers.config import FIELD_ORDER, WORLD_FIELDS, WorldSettings, config_fields

    config = TrainConfig(map="fleet_3", vision=5, episodes=3)
    assert config.world == WorldSettings(map="fleet_3", vision=5)
    assert config == TrainConfig(world=WorldSettings(map="fleet_3", vision=5), episodes=3)
    assert config == TrainConfig(world={"map": "fleet_3", "vision": 5}, episodes=3)
    assert TrainConfig(world=config.world, vision=3).world == WorldSettings(map="fleet_3")
    moved = config.replace(max_steps=40)
    assert moved.world == dataclasses.replace(config.world, max_steps=40) and moved.episodes == 3
    assert config.replace(world=WorldSettings()).map == "simple_3"
    assert "world" not in config.to_dict() and list(config.to_dict()) == list(FIELD_ORDER)
    assert [f.name for f in config_fields()] == list(FIELD_ORDER)
    assert set(WORLD_FIELDS) == {f.name for f in dataclasses.fields(WorldSettings)}
    assert TrainConfig.from_saved(config.to_dict()) == config
    with pytest.raises(TypeError, match="unexpected keyword argument 'mapp'"):
        TrainConfig(mapp="x")


def test_out_is_a_string_and_empty_means_the_default_folder(tmp_path, monkeypatch):
    import pytest

    from trainers import TrainConfig, train
    from trainers.config import ConfigError

    path = tmp_path / "bad.toml"
    path.write_text("out = 5\n")
    with pytest.raises(ConfigError, match="out must be a folder path"):
        TrainConfig.from_toml(path)
    monkeypatch.chdir(tmp_path)
    run = train(TrainConfig(map="simple_1", episodes=1, max_steps=5, out="", quiet=True))
    assert run.run_dir.parent.name == "runs" and not (tmp_path / "metrics.csv").exists()


def test_a_runs_settings_note_points_to_the_doc_of_its_preset():
    from trainers.cli import settings_note

    assert settings_note({"preset": "thesis"}) == "the thesis's (docs/RULES.md section 7)"
    assert settings_note({"preset": "strong"}) == "the strong preset (docs/SCIENCE.md)"
    assert settings_note({"preset": "fleets"}) == "the fleets preset (docs/FLEETS.md)"
    from trainers.presets import PRESET_NAMES

    root = Path(__file__).resolve().parents[2]
    for name in set(PRESET_NAMES) - {"thesis"}:  # each names the doc that shows its use
        doc = settings_note({"preset": name}).split("(")[1].rstrip(")").split(" section")[0]
        text = (root / doc).read_text()
        assert f"--preset {name}" in text or f"the {name} preset" in text, (name, doc)


def test_every_writer_of_a_trained_policy_writes_the_one_format(tmp_path):
    """Both engines' run checkpoints hold the entries ``policy_entries`` writes, and
    ``policy_network`` reads them back into the same Q-values."""
    import torch

    from trainers import TrainConfig, train
    from trainers.network import QNetwork, policy_entries
    from trainers.q_networks import policy_network

    net = QNetwork([7], [3], 5)
    back = policy_network(policy_entries(net.member_state(0)), TrainConfig(hidden=5))
    x = torch.rand(1, 4, 7)
    assert torch.equal(back(x), net(x))
    for engine in ("pettingzoo", "batched"):
        run = train(
            TrainConfig(map="simple_1", episodes=2, max_steps=10, engine=engine, quiet=True,
                        out=str(tmp_path / engine))
        ).run_dir  # fmt: skip
        data = torch.load(run / "checkpoint.pt", weights_only=False)
        entries = policy_entries(data["network"])
        assert data["n_inputs"] == entries["n_inputs"] == 30, engine
        assert set(data["network"]) == {"w1", "b1", "w2", "b2"}


def test_a_run_off_a_terminal_prints_a_progress_line_every_interval():
    import io

    from trainers.runs.progress import Progress

    stream = io.StringIO()  # not a terminal: plain lines, no bar
    progress = Progress(4, initial=1, interval=0.0, stream=stream)
    for i in range(3):
        progress.update({"return": 10.0 * i, "epsilon": 0.5, "pieces": i})
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 3 and lines[-1].startswith("episode 4/4: return 20, epsilon 0.500")
    quiet = io.StringIO()
    Progress(4, enabled=False, interval=0.0, stream=quiet).update(
        {"return": 1.0, "epsilon": 1.0, "pieces": 0}
    )
    assert quiet.getvalue() == ""


def test_the_eta_follows_the_recent_pace_and_ppo_shows_no_epsilon(monkeypatch):
    """A run whose first episodes were fast (a warm-up) and later ones slow: the ETA reads
    the last 30 s, not the whole run's average."""
    import io
    import time

    from trainers.runs.progress import Progress

    clock = [0.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    stream = io.StringIO()
    progress = Progress(200, interval=5.0, stream=stream, epsilon=False)
    row = {"return": 1.0, "epsilon": 0.3, "pieces": 0}
    for _ in range(100):  # 100 episodes in 10 s
        clock[0] += 0.1
        progress.update(row)
    for _ in range(20):  # then 2 s each: 40 s
        clock[0] += 2.0
        progress.update(row)
    last = stream.getvalue().splitlines()[-1]
    # 81 episodes left at 2 s each; the whole run's average (119 in 48 s) would say 33 s
    assert last == "episode 119/200: return 1, pieces 0, 48 s elapsed, ETA 162 s", last


def test_a_reproductions_eta_follows_the_recent_pace(monkeypatch):
    """The suites' and sweeps' line likewise: a fleet's first episodes run to the step limit
    (slow), its later ones are short; the ETA reads the last 30 s."""
    import io
    import time

    from trainers.runs.progress import BatchProgress

    clock = [0.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    stream = io.StringIO()
    progress = BatchProgress(2, 500, interval=5.0, stream=stream)
    for _ in range(20):  # 10 episodes in 5 s, 20 times: 200 episodes in 100 s
        clock[0] += 5.0
        progress.update(episodes=10)
    for _ in range(8):  # then 100 episodes in 5 s: 800 in 40 s
        clock[0] += 5.0
        progress.update(episodes=100)
    last = stream.getvalue().splitlines()[-1]
    # 0 of 1,000 left at 20 a second; the whole run's average (1,000 in 140 s) would say 0
    # too, so read the line before: 900 done, 100 left at 20 a second = 5 s (average: 15 s)
    before = stream.getvalue().splitlines()[-2]
    assert before == "0/2 simulations, 0 optimal, 900/1,000 episodes, 135 s elapsed, ETA 5 s"
    assert last.endswith("1,000/1,000 episodes, 140 s elapsed, ETA 0 s"), last


def test_the_eta_leaves_out_the_start_up_before_the_first_episodes(monkeypatch):
    """A reproduction that took 6 s to start (imports, worlds, a first collector batch)
    before its first episode: the line says "ETA unknown" until the pace is known, then
    counts from the first episodes, not from the start (which said 225,204 s for 40,000
    episodes after one)."""
    import io
    import time

    from trainers.runs.progress import BatchProgress

    clock = [0.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])
    stream = io.StringIO()
    progress = BatchProgress(80, 500, interval=5.0, stream=stream)
    clock[0] = 6.0
    progress.update(episodes=1)
    first = stream.getvalue().splitlines()[-1]
    assert first == "0/80 simulations, 0 optimal, 1/40,000 episodes, 6 s elapsed, ETA unknown"
    for _ in range(2):  # then 100 episodes a second
        clock[0] += 5.0
        progress.update(episodes=500)
    last = stream.getvalue().splitlines()[-1]
    # 38,999 left at 100 a second (from the start it would be 1,001 in 16 s: 623 s)
    assert last == "0/80 simulations, 0 optimal, 1,001/40,000 episodes, 16 s elapsed, ETA 390 s"


def test_validating_a_one_map_config_leaves_the_world_package_unimported():
    """config.py imports the world only where a setting needs it (layouts, the agnostic
    observation's limits): the thesis's and the strong preset's settings validate without it,
    a layouts setting imports it."""
    code = (
        "import sys; from trainers.config import TrainConfig; "
        "TrainConfig().validate(); TrainConfig.preset('strong', map='complex_4').validate(); "
        "assert 'warehouse' not in sys.modules, 'imported by a one-map config'; "
        "TrainConfig(layouts='generated:5x5:p1', observation='agnostic').validate(); "
        "assert 'warehouse' in sys.modules"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
