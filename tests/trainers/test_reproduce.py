"""``warehouse reproduce`` and ``warehouse report``: results, resume, batches of one, refusals."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch

import trainers.experiments.reproduce
from trainers import ConfigError, TrainConfig, load_agent, train
from trainers.experiments.reproduce import reproduce
from trainers.experiments.thesis import ReproduceOptions

from .helpers import read_metrics


@pytest.mark.slow
def test_reproduce_writes_results_and_resumes(tmp_path, capsys):
    options = ReproduceOptions(
        [1, 4],
        seeds=2,
        episodes=8,
        out=tmp_path / "r",
        agent=TrainConfig(buffer_size=200, batch_size=32, max_steps=60),
        jobs=1,
    )
    lines = []
    results = reproduce(options, progress=lines.append)
    assert lines[-1] == "4 simulations: 0 already finished, 4 to run"
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    assert set(data) >= {"machine", "experiments"}
    # the CPU kernels torch runs, which two hosts of one CPU name can differ in
    import torch

    assert data["machine"]["kernels"] == torch.backends.cpu.get_cpu_capability() != ""
    assert [x["never_learned"] for x in data["experiments"]] == [0, 0], "these all learned"
    assert "Warning:" not in (tmp_path / "r" / "results.md").read_text()
    first = data["experiments"][0]
    for key in (
        "id",
        "map",
        "vision",
        "simulations",
        "episodes",
        "final_mean_return",
        "final_stderr",
        "mean_time_per_simulation_s",
        "optimally_performed",
        "results",
        "thesis",
    ):
        assert key in first
    assert (first["id"], first["map"], first["vision"], first["simulations"]) == (
        1,
        "simple_1",
        3,
        2,
    )
    assert first["thesis"] == {
        "final_mean_return": 165.4,
        "stderr": 19.2,
        "time_s": 388,
        "note": "",
    }
    assert data["experiments"][1]["thesis"]["note"] == "did not converge"
    assert len(first["results"]) == 2
    for name in ("results.md", "figure_returns.png", "figure_epsilon.png"):
        assert (tmp_path / "r" / name).exists()
    sims = tmp_path / "r" / "simulations"
    # a kept simulation optimally performed (8 episodes learn none): its file as one says it
    data = json.loads((sims / "exp1-seed0.json").read_text())
    data["greedy"]["result"] = "optimally performed"
    (sims / "exp1-seed0.json").write_text(json.dumps(data))
    kept = (sims / "exp1-seed0.json").read_text()
    redo = sims / "exp4-seed1.json"
    before = json.loads(redo.read_text())
    redo.unlink()
    lines.clear()
    capsys.readouterr()
    again = reproduce(options, progress=lines.append)
    assert lines[-1] == "4 simulations: 3 already finished, 1 to run"
    # the progress line counts the kept simulations' optimal results with the new one's
    optimal = sum(
        json.loads(path.read_text())["greedy"]["result"] == "optimally performed"
        for path in sims.glob("*.json")
    )
    assert optimal >= 1
    final = capsys.readouterr().err.strip().splitlines()[-1]
    assert final.startswith(f"4/4 simulations, {optimal} optimal,"), final
    assert (tmp_path / "r" / "simulations" / "exp1-seed0.json").read_text() == kept
    assert json.loads(redo.read_text())["returns"] == before["returns"]
    assert (
        again["experiments"][1]["final_mean_return"]
        == results["experiments"][1]["final_mean_return"]
    )
    first_segment = results["wall_time_s"]
    assert again["wall_time_s"] > first_segment, "the resumed segment adds to the first"
    ledger = json.loads((tmp_path / "r" / "wall_time.json").read_text())["wall_time_s"]
    assert ledger == again["wall_time_s"]
    other = ReproduceOptions([1], seeds=2, episodes=9, out=tmp_path / "r")
    with pytest.raises(ConfigError, match="holds a reproduction with other settings"):
        reproduce(other, progress=lines.append)


@pytest.mark.slow
def test_reproduce_and_report_command_lines(tmp_path, cli):
    out = tmp_path / "rep"
    code, stdout, err = cli(
        "reproduce", "--experiments", "3,8", "--seeds", "2", "--episodes", "3", "--out", out,
        "--jobs", "1",  # the pool is tested by the progress test below
    )  # fmt: skip
    assert code == 0, err
    assert "| 3 | simple_3 | 3x3 |" in stdout and "| 8 | complex_4 | none |" in stdout
    # 3 episodes never fill the thesis's memory of 10,000: said on stderr and in results.md
    assert "4 of 4 simulations never made a learning update" in err
    results_md = (out / "results.md").read_text()
    assert "Episodes per simulation: 3 (the thesis's: 500)." in results_md
    assert "Warning: 4 of 4 simulations never made a learning update" in results_md
    notes = tmp_path / "notes.md"
    notes.write_text("Some notes.")
    report = tmp_path / "docs" / "REPRODUCTION.md"
    code, _, err = cli("report", f"thesis={out}", "--out", report, "--notes", notes)
    assert code == 0, err
    text = report.read_text()
    assert "Some notes." in text and "## thesis" in text and "| 8 | complex_4 | none |" in text
    assert (report.parent / "reproduction" / "thesis" / "figure_returns.png").exists()
    code, _, err = cli("report", f"thesis={out}", "--out", report)
    assert code == 0, "a report it wrote itself is replaced"
    code, stdout, _ = cli("report", f"thesis={out}")
    assert code == 0 and (out / "REPORT.md").exists(), "the default is inside the folder"
    foreign = tmp_path / "README.md"
    foreign.write_text("# mine\n")
    code, _, err = cli("report", f"thesis={out}", "--out", foreign)
    assert code == 2 and "was not written by warehouse report" in err
    assert foreign.read_text() == "# mine\n", "a file it did not write is never replaced"
    assert cli("report", f"thesis={out}", "--out", foreign, "--force")[0] == 0
    code, stdout, err = cli("evaluate", out / "simulations" / "exp3-seed1.pt")
    assert code == 0 and "episode 1:" in stdout, err


@pytest.mark.parametrize(
    "args, message",
    [
        (["reproduce", "--experiments", "9"], "experiments must be ids"),
        (["reproduce", "--experiments", "x"], "--experiments must be ids"),
        (["reproduce", "--seeds", "0"], "seeds must be an integer >= 1"),
        (["reproduce", "--batch-size", "0"], "simulations_per_batch must be an integer >= 1"),
        (["reproduce", "--simulations-per-batch", "0"], "simulations_per_batch must be"),
        (["reproduce", "--checkpoint-every", "0"], "checkpoint_every must be an integer >= 1"),
        (
            ["reproduce", "--suite", "fleets", "--preset", "strong"],
            "the strong preset is for agent = dqn; these fleets",
        ),
        (["report", "nolabel"], "LABEL=DIR"),
        (["report", "a=/nonexistent"], "no results.json"),
    ],
)
def test_bad_reproduce_and_report_arguments_exit_2_with_one_line(cli, args, message):
    code, _, err = cli(*args)
    assert code == 2 and message in err, (args, err)
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "line, field",
    [
        ('map = "simple_3"', "map"),
        ("vision = 5", "vision"),
        ("seed = 4", "seed"),
        ("n_robots = 2", "n_robots"),
        ("episodes = 20", "episodes"),
        ('agent = "tabular"', "agent"),
        ("checkpoint_every = 3", "checkpoint_every"),
    ],
)
def test_reproduce_config_refuses_fields_it_decides_itself(tmp_path, cli, line, field):
    path = tmp_path / "agent.toml"
    path.write_text(line + "\n")
    code, _, err = cli("reproduce", "--config", path, "--out", tmp_path / "r")
    assert code == 2 and f"{path}: {field} cannot be set for a reproduction" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists(), "nothing is written"


@pytest.mark.slow
def test_batches_of_one_equal_warehouse_train_simulation_by_simulation(tmp_path):
    agent = TrainConfig(buffer_size=100, batch_size=32, max_steps=60)  # learning from episode 2
    options = ReproduceOptions(
        [1, 6],
        seeds=2,
        episodes=5,
        out=tmp_path / "r",
        agent=agent,
        simulations_per_batch=1,
        jobs=1,
    )
    reproduce(options, progress=lambda line: None)
    for experiment, map_name, vision in [(1, "simple_1", 3), (6, "complex_2", 0)]:
        for seed in (0, 1):
            run = train(
                agent.replace(
                    map=map_name, vision=vision, seed=seed, episodes=5, quiet=True,
                    out=str(tmp_path / f"t{experiment}-{seed}"),
                )
            )  # fmt: skip
            sim = json.loads(
                (tmp_path / "r/simulations" / f"exp{experiment}-seed{seed}.json").read_text()
            )
            rows = read_metrics(run.run_dir)
            assert sum(float(r["mean_loss"]) == float(r["mean_loss"]) for r in rows) >= 3  # learned
            assert sim["returns"] == [float(r["return"]) for r in rows]
            assert sim["steps"] == [int(r["steps"]) for r in rows]
            assert sim["greedy"] == run.summary["greedy"]
            weights = torch.load(run.run_dir / "checkpoint.pt", weights_only=True)["network"]
            pt = tmp_path / "r/simulations" / f"exp{experiment}-seed{seed}.pt"
            kept = torch.load(pt, weights_only=True)["network"]
            assert all(torch.equal(weights[k], kept[k]) for k in weights)
            agent_back = load_agent(pt)
            assert (agent_back.config.map, agent_back.config.seed) == (map_name, seed)


@pytest.mark.slow
def test_reproduce_shows_progress_in_logs_and_logs_each_simulation_to_tensorboard(
    tmp_path, capsys, monkeypatch
):
    options = ReproduceOptions(
        [1, 2], seeds=2, episodes=5, out=tmp_path / "r", jobs=2, tensorboard=True,
        agent=TrainConfig(buffer_size=200, batch_size=32, max_steps=60),
        simulations_per_batch=2,
    )  # fmt: skip
    reproduce(options, progress=lambda line: None)
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("4/4 simulations, ")
    assert "20/20 episodes" in err[-1] and "elapsed" in err[-1] and "optimal" in err[-1]
    logged = sorted(p.name for p in (tmp_path / "r" / "tensorboard").iterdir())
    assert logged == ["exp1-seed0", "exp1-seed1", "exp2-seed0", "exp2-seed1"]

    # one job: the same two batches one after the other in this process (no pool is
    # started), the same results
    def no_pool(*args, **kwargs):
        raise AssertionError("--jobs 1 started a process pool")

    monkeypatch.setattr(trainers.experiments.reproduce, "worker_pool", no_pool)
    one = dataclasses.replace(options, jobs=1, tensorboard=False, out=tmp_path / "one")
    reproduce(one, progress=lambda line: None)
    assert "4/4 simulations, " in capsys.readouterr().err
    for path in sorted((tmp_path / "r" / "simulations").glob("*.json")):
        pool, here = (
            json.loads(p.read_text()) for p in (path, tmp_path / "one/simulations" / path.name)
        )
        assert {k: v for k, v in pool.items() if not k.endswith("_s")} == {
            k: v for k, v in here.items() if not k.endswith("_s")
        }, path.name


def test_fleet_suite_lists_every_bundled_fleet_map_with_each_learner():
    """The four fleets of up to four robots with every Q-learner keep experiments 1-12 (older
    folders resume by id); the larger bundled fleets follow with IPPO over 16 worlds and four
    times the episodes, then the four fleets with the actor-critics."""
    import warehouse
    from trainers.experiments.thesis import suite

    fleets = sorted(m for m in warehouse.bundled_maps() if warehouse.load_map(m).n_robots > 1)
    small = [m for m in fleets if warehouse.load_map(m).n_robots <= 4]
    large = [m for m in fleets if warehouse.load_map(m).n_robots > 4]
    assert small == ["fleet_3", "fleet_4", "fleet_corridor", "fleet_split"] and large
    table = suite("fleets")
    assert [(x.map, x.agent) for x in table.values()] == [
        (m, a) for m in small for a in ("dqn", "vdn", "qmix")
    ] + [(m, "ippo") for m in sorted(large, key=lambda m: warehouse.load_map(m).n_robots)] + [
        (m, a) for m in small for a in ("ippo", "mappo")
    ]
    assert [(x.envs, x.episodes_scale) for x in table.values() if x.map in large] == [(16, 4)] * 2
    assert {(x.envs, x.episodes_scale) for x in table.values() if x.map not in large} == {(None, 1)}
    assert list(table) == list(range(1, len(table) + 1))
    with pytest.raises(ConfigError, match="experiments must be ids from 1 to"):
        ReproduceOptions([len(table) + 1], suite="fleets").validate()


@pytest.mark.slow
def test_fleet_suite_writes_team_results_and_resumes(tmp_path, cli):
    import warehouse
    from trainers.experiments.thesis import FLEET_AGENTS, suite

    table = suite("fleets")
    ids = [i for i, x in table.items() if x.map == "fleet_corridor" and x.agent in FLEET_AGENTS]
    args = ["reproduce", "--suite", "fleets", "--experiments", ",".join(map(str, ids))]
    args += ["--seeds", "2", "--episodes", "3", "--out", tmp_path / "f", "--jobs", "1"]
    config = tmp_path / "agent.toml"
    config.write_text("buffer_size = 100\nbatch_size = 16\nmax_steps = 30\ntarget = 'hard'\n")
    code, out, err = cli(*args, "--config", config)
    assert code == 0, err
    assert "| learner |" in out and "fleet_corridor | 2 | qmix |" in out
    data = json.loads((tmp_path / "f" / "results.json").read_text())
    assert data["suite"] == "fleets" and data["settings"]["suite"] == "fleets"
    optimum = warehouse.solve("fleet_corridor")
    rows = data["experiments"]
    assert [r["agent"] for r in rows] == ["dqn", "vdn", "qmix"]
    for row in rows:
        assert row["optimal_return"] == optimum.total_return == 380
        assert row["optimal_makespan"] == optimum.makespan and row["optimum_exact"]
        assert row["robots"] == 2 and len(row["results"]) == 2
        assert row["greedy_mean_makespan"] <= 30 and row["final_robot_blocks_per_episode"] >= 0
        # the team's gamma ceiling at the suite's gamma 0.95 is the team optimum here
        assert (row["ceiling_return"], row["ceiling_makespan"]) == (380.0, 11)
        at = sum(r >= 380 for r in row["greedy_returns"])
        assert f"| {row['optimally_performed']} of 2 | {at} of 2 | " in out
    assert "| at the gamma ceiling |" in out
    sims = sorted(p.name for p in (tmp_path / "f" / "simulations").glob("*.json"))
    assert len(sims) == 6
    saved = json.loads((tmp_path / "f" / "simulations" / f"exp{ids[2]}-seed1.json").read_text())
    assert len(saved["robot_blocks"]) == 3 and "robot_blocks" in saved["greedy"]
    agent = load_agent(tmp_path / "f" / "simulations" / f"exp{ids[2]}-seed1.pt")
    assert agent.config.agent == "qmix" and agent.config.map == "fleet_corridor"
    code, out, err = cli(*args, "--config", config)  # again: everything is kept
    assert code == 0 and "6 simulations: 6 already finished, 0 to run" in out + err
    code, out, err = cli(*args)  # other agent settings: refused, nothing touched
    assert code == 2 and "holds a reproduction with other settings" in err


def test_a_folder_written_before_new_agent_fields_still_resumes(tmp_path):
    """settings.json of an older version lacks the fields added since (agent_id, ...): they
    had their defaults then, so the folder is the same reproduction."""
    options = ReproduceOptions(
        [1], seeds=1, episodes=2, out=tmp_path / "r",
        agent=TrainConfig(buffer_size=100, batch_size=16, max_steps=20),
    )  # fmt: skip
    reproduce(options, progress=lambda line: None)
    settings = tmp_path / "r" / "settings.json"
    data = json.loads(settings.read_text())
    del data["agent"]["agent_id"], data["agent"]["mixing_embed"], data["agent"]["mixing_state"]
    settings.write_text(json.dumps(data))
    lines = []
    reproduce(options, progress=lines.append)
    assert lines[-1] == "1 simulations: 1 already finished, 0 to run"
    changed = ReproduceOptions(
        [1], seeds=1, episodes=2, out=tmp_path / "r",
        agent=TrainConfig(buffer_size=100, batch_size=16, max_steps=20, agent_id=True),
    )  # fmt: skip
    with pytest.raises(ConfigError, match="other settings"):
        reproduce(changed, progress=lambda line: None)


def test_a_qmix_folder_written_before_mixing_state_keeps_whole_observations(tmp_path):
    """QMIX read whole observations before ``mixing_state`` existed: a fleets folder (it has
    QMIX experiments) or a QMIX run saved without the field is that, not the new default."""
    options = ReproduceOptions(
        [9], suite="fleets", seeds=1, episodes=1, out=tmp_path / "f",
        agent=TrainConfig(buffer_size=100, batch_size=16, max_steps=10),
    )  # fmt: skip
    reproduce(options, progress=lambda line: None)
    settings = tmp_path / "f" / "settings.json"
    data = json.loads(settings.read_text())
    del data["agent"]["mixing_state"]
    settings.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match="other settings"):
        reproduce(options, progress=lambda line: None)
    before = options.agent.replace(mixing_state="observations")
    lines = []
    reproduce(ReproduceOptions([9], suite="fleets", seeds=1, episodes=1, out=tmp_path / "f",
                               agent=before), progress=lines.append)  # fmt: skip
    assert lines[-1] == "1 simulations: 1 already finished, 0 to run"
    saved = torch.load(tmp_path / "f" / "simulations" / "exp9-seed0.pt", weights_only=False)
    assert saved["config"]["mixing_state"] == "compact", "what it trained with"
    thesis = TrainConfig(mixing_state="observations")
    with pytest.raises(ConfigError, match="mixing_state is used by agent = qmix only; this sui"):
        ReproduceOptions([1], agent=thesis).validate()
    ReproduceOptions([7], suite="fleets", agent=thesis).validate()  # an old folder's dqn rows
    both = ReproduceOptions([7, 9], suite="fleets", agent=thesis).validate()
    assert both.agent.for_agent("dqn").mixing_state == "compact", "dqn does not carry it"
    assert TrainConfig.from_saved({"agent": "qmix"}).mixing_state == "observations"
    assert TrainConfig.from_saved({"agent": "dqn"}).mixing_state == "compact"
    saved = {"agent": "qmix", "mixing_state": "compact"}
    assert TrainConfig.from_saved(saved).mixing_state == "compact"


def test_fleet_batches_run_the_dearest_first():
    """More robots first, QMIX first among maps of as many robots (the bundled fleets:
    fleet_3 is experiments 1-3, fleet_4 4-6, fleet_corridor 7-9, fleet_split 10-12)."""
    from trainers.experiments.reproduce import _groups

    pending = [(e, s) for e in range(1, 13) for s in range(3)]
    groups = _groups(pending, jobs=2, per_batch=None, suite_name="fleets")
    assert [g[0][0] for g in groups] == [6, 4, 5, 3, 1, 2, 9, 12, 7, 8, 10, 11]
    assert all(len(g) == 3 and len({e for e, _ in g}) == 1 for g in groups)
    # the larger fleets' rows (four times the episodes) before every other, most robots first;
    # the actor-critics' rows of the small fleets last
    pending = [(e, 0) for e in (1, 13, 14, 15, 6)]
    groups = _groups(pending, jobs=2, per_batch=None, suite_name="fleets")
    assert [g[0][0] for g in groups] == [14, 13, 6, 1, 15]


@pytest.mark.slow
def test_a_report_of_several_reproductions_starts_with_their_overview(tmp_path, cli):
    a, b = tmp_path / "a", tmp_path / "b"
    common = ["--seeds", "2", "--episodes", "2", "--jobs", "1"]
    assert cli("reproduce", "--experiments", "1,2", *common, "--out", a)[0] == 0
    assert cli("reproduce", "--experiments", "2", "--preset", "strong", *common, "--out", b)[0] == 0
    report = tmp_path / "R.md"
    code, _, err = cli("report", f"thesis={a}", f"strong={b}", "--out", report)
    assert code == 0, err
    lines = report.read_text().splitlines()
    rows = [line for line in lines if line.startswith("| ") and not line.startswith("| ---")]
    assert "## Overview (thesis suite)" in lines
    assert rows[0] == "| run | settings | exp 1 | exp 2 | wall s |"

    def optimal(folder, experiment):
        return sum(
            json.loads((folder / "simulations" / f"exp{experiment}-seed{s}.json").read_text())[
                "greedy"
            ]["result"]
            == "optimally performed"
            for s in range(2)
        )

    assert rows[1].startswith(f"| thesis | the thesis's | {optimal(a, 1)}/2 | {optimal(a, 2)}/2 |")
    assert rows[2].startswith("| strong | the strong preset (updates_per_step = 1, batch_size")
    assert f"| - | {optimal(b, 2)}/2 |" in rows[2]
    # the report rebuilt from the copies it keeps beside itself (the runs may be gone)
    kept = tmp_path / "reproduction"
    code, _, err = cli("report", f"thesis={kept / 'thesis'}", f"strong={kept / 'strong'}",
                       "--out", report)  # fmt: skip
    assert code == 0, err
    assert report.read_text().splitlines() == lines


def test_batch_checkpoints_are_named_by_digest_and_older_names_still_resume(tmp_path):
    from trainers.experiments.reproduce import _group_checkpoint, _saved_groups

    big = [(e, s) for e in range(1, 41) for s in range(3)]
    path = _group_checkpoint(tmp_path, big)
    assert len(path.name) < 40 and json.loads(path.with_suffix(".json").read_text()) == {
        "simulations": [list(p) for p in sorted(big)]
    }
    path.write_bytes(b"x")
    assert _saved_groups(tmp_path, [(40, 2)]) == [sorted(big)]
    older = tmp_path / "checkpoints" / "batch-1.0-1.1.pt"
    older.write_bytes(b"x")
    assert _group_checkpoint(tmp_path, [(1, 1), (1, 0)]) == older, "an interrupted older batch"
    assert [(1, 0), (1, 1)] in _saved_groups(tmp_path, [(1, 1)])


@pytest.mark.slow
def test_s_simulations_of_e_worlds_each_train_as_one_batch_equal_to_warehouse_train(tmp_path):
    """Agent settings with ``envs = 2``: the S simulations train as one batch of the batched
    engine, each member over two copies of its world, and each equals ``warehouse train
    --envs 2`` with the simulation's map, vision and seed (the many-maps engine): the same
    episodes and greedy result, the weights up to the float rounding of a batch's matmuls."""
    agent = TrainConfig(buffer_size=100, batch_size=32, max_steps=60, envs=2, update_every=2)
    options = ReproduceOptions([1], seeds=2, episodes=4, out=tmp_path / "r", agent=agent, jobs=1)
    reproduce(options, progress=lambda line: None)
    for seed in (0, 1):
        run = train(agent.replace(map="simple_1", vision=3, seed=seed, episodes=4, quiet=True,
                                  out=str(tmp_path / f"t{seed}")))  # fmt: skip
        sim = json.loads((tmp_path / f"r/simulations/exp1-seed{seed}.json").read_text())
        rows = read_metrics(run.run_dir)
        assert run.summary["engine"] == "many-maps" and sim["simulations_in_batch"] == 2
        assert sim["returns"] == [float(r["return"]) for r in rows] and len(rows) == 4
        assert sim["env_steps"] == int(rows[-1]["env_steps"])  # up to its last episode
        assert sim["greedy"] == run.summary["greedy"]
        weights = torch.load(run.run_dir / "checkpoint.pt", weights_only=True)["network"]
        pt = tmp_path / f"r/simulations/exp1-seed{seed}.pt"
        kept = torch.load(pt, weights_only=True)["network"]
        assert weights.keys() == kept.keys()
        for key in weights:
            torch.testing.assert_close(kept[key], weights[key], rtol=1e-4, atol=1e-5)


def test_a_simulation_already_written_is_not_written_or_counted_again(tmp_path):
    """A batch resumed from a checkpoint older than one of its simulations' files trains that
    simulation again; its files are kept as they were and its "finished" is not sent twice
    (the progress showed 5 of 4 simulations)."""
    import queue

    from trainers.experiments.reproduce import _run_group
    from trainers.experiments.results import sim_file

    agent = TrainConfig(buffer_size=100, batch_size=32, max_steps=40, episodes=3).to_dict()
    out = tmp_path / "r"
    written = sim_file(out, 1, 0)
    written.parent.mkdir(parents=True)
    written.write_text('{"kept": true}')
    events = queue.Queue()
    _run_group([(1, 0), (1, 1)], agent, str(out), events)
    assert written.read_text() == '{"kept": true}'
    assert not sim_file(out, 1, 0, ".pt").exists()
    assert json.loads(sim_file(out, 1, 1).read_text())["spec"]["seed"] == 1
    sent = [events.get_nowait() for _ in range(events.qsize())]
    assert sum(kind == "finished" for kind, _ in sent) == 1


class Stop(Exception):
    """Raised from a batch's callback: the command stops there, as a killed one would."""


def test_a_resumed_batch_counts_its_trained_episodes_in_the_progress(tmp_path, monkeypatch, capsys):
    """A reproduction stopped inside a batch resumes it from its checkpoint: the progress
    counts the episodes that batch had trained as done, so its last line reaches the total
    (it stopped short by them before)."""
    import trainers.engines.batched as batched

    options = ReproduceOptions(
        [1], seeds=2, episodes=12, out=tmp_path / "r", checkpoint_every=2, jobs=1,
        agent=TrainConfig(buffer_size=200, batch_size=32, max_steps=40),
    )  # fmt: skip
    real = batched.train_simulations
    seen = []

    def stopping(specs, config, **kwargs):
        checkpoint, on_episode = kwargs["checkpoint"], kwargs["on_episode"]

        def stop_after_a_checkpoint(i, row, updates):
            on_episode(i, row, updates)
            seen.append(i)
            if len(seen) >= 14 and checkpoint.exists():
                raise Stop

        return real(specs, config, **{**kwargs, "on_episode": stop_after_a_checkpoint})

    monkeypatch.setattr(batched, "train_simulations", stopping)
    with pytest.raises(Stop):
        reproduce(options, progress=lambda line: None)
    monkeypatch.setattr(batched, "train_simulations", real)
    assert not list((tmp_path / "r" / "simulations").glob("*.json")), "stopped mid-batch"
    capsys.readouterr()
    lines = []
    reproduce(options, progress=lines.append)
    assert "resuming 1 interrupted batch(es) from their checkpoints" in lines
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert "2/2 simulations" in last and "24/24 episodes" in last, last
