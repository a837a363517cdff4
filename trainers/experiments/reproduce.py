"""``warehouse reproduce``: a suite of experiments (the thesis's Table 4.2, the fleets, or
generated maps), batched, with table and figures.

Every simulation (experiment x seed) is a :class:`~trainers.engines.batched.SimulationSpec`;
pending ones are split into batches (thesis and generated: vision and no-vision runs apart,
since their lengths and widths differ; fleets: one experiment per batch, since a fleet batch
shares one world and one learner; at most ``simulations_per_batch`` each when given), each
batch trained as one batched computation, in a pool of ``jobs`` processes. A finished
simulation is written at once to ``DIR/simulations/exp<id>-seed<k>.json`` (its episodes and
greedy result) and ``.pt`` (its weights, which ``warehouse evaluate`` loads); running the
command again skips
those, and a batch that was interrupted resumes from its checkpoint in ``DIR/checkpoints/``.
``results.json``, ``results.md`` and the figures are then rebuilt from the files
(:mod:`.results`).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

from ..config import FORMER_DEFAULTS, PPO_AGENTS, ConfigError, TrainConfig
from ..runs.files import write_json
from ..runs.progress import BatchProgress
from .ray_cluster import run_tasks
from .results import gather_results, plot_figures, results_markdown, sim_file
from .thesis import GENERATED_MAPS, LARGE_FLEET_ROWS, ReproduceOptions, suite
from .workers import spawn_context, worker_pool

Pair = tuple[int, int]  # (experiment id, seed)


#: The wall time of a reproduction's segments so far (it may be killed and resumed).
WALL_FILE = "wall_time.json"


def _add_wall_time(out: Path, seconds: float) -> float:
    """Add one segment's ``seconds`` to ``out``'s running wall time; returns the total."""
    path = out / WALL_FILE
    try:
        total = float(json.loads(path.read_text())["wall_time_s"]) if path.exists() else 0.0
    except (ValueError, KeyError, TypeError):  # a damaged ledger: this segment alone
        total = 0.0
    total += seconds
    write_json(path, {"wall_time_s": total})
    return total


def _groups(
    pending: list[Pair],
    jobs: int,
    per_batch: int | None,
    suite_name: str = "thesis",
    maps: int = GENERATED_MAPS,
    one_world: bool = False,
) -> list[list[Pair]]:
    """Split (experiment, seed) pairs into batches: thesis, vision and no vision apart when
    there are two or more jobs (their episode lengths and widths differ most), into ``jobs``
    batches (the generated suite likewise); fleets, one batch per experiment; either into
    batches of at most ``per_batch`` when given. ``one_world``: a batch holds one
    experiment's seeds only (a trail: the batched rules step one world per batch)."""
    if not pending:
        return []
    table = suite(suite_name, maps)
    if one_world:
        parts = [[p for p in pending if p[0] == e] for e in dict.fromkeys(e for e, _ in pending)]
        return _at_most(parts, per_batch)
    if suite_name == "fleets":
        # the dearest batches first, so that the pool's last batches are short ones: more
        # robots, then QMIX (its hypernetworks), before fewer; the actor-critics' batches
        # last, to fill the pool's gaps
        ids = sorted(
            dict.fromkeys(e for e, _ in pending),
            key=lambda e: (
                table[e].episodes_scale == 1,  # a row of more episodes is the dearest
                table[e].agent in PPO_AGENTS,
                -_robots(table[e].map),
                table[e].agent != "qmix",
                e,
            ),
        )
        return _at_most([[p for p in pending if p[0] == e] for e in ids], per_batch)
    vision = [p for p in pending if table[p[0]].vision > 0]
    blind = [p for p in pending if table[p[0]].vision == 0]
    parts = [g for g in (vision, blind) if g] if jobs >= 2 or per_batch else [pending]
    if per_batch is not None:
        return _at_most(parts, per_batch)
    while len(parts) < min(jobs, len(pending)):
        parts.sort(key=len)
        largest = parts.pop()
        parts += [largest[::2], largest[1::2]]
    return parts


def _at_most(parts: list[list[Pair]], per_batch: int | None) -> list[list[Pair]]:
    """``parts`` cut into batches of at most ``per_batch`` (None: as they are)."""
    if per_batch is None:
        return parts
    return [g[i : i + per_batch] for g in parts for i in range(0, len(g), per_batch)]


@contextlib.contextmanager
def _terminate_raises():
    """While the pool runs, SIGTERM (``kill``, a scheduler's stop) ends the command as a
    Ctrl-C does: the exception unwinds the pool, which terminates its workers, instead of
    leaving them running as orphans. Exit status 143.

    Yields ``started()``, to call once the pool exists: a SIGTERM or Ctrl-C that comes while
    the pool is being made is held until then and takes effect there, where leaving the pool
    terminates every worker (unwinding from inside ``Pool()`` could leave a worker started
    and not terminated)."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    held: list[int] = []
    armed = [False]

    def stop(signum, frame):
        if not armed[0]:
            held.append(signum)
            return
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        print(
            "warehouse: terminated; finished simulations are kept, the same command resumes",
            file=sys.stderr,
        )
        raise SystemExit(128 + signal.SIGTERM)

    def started() -> None:
        armed[0] = True
        if held:
            stop(held[0], None)

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield started
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _robots(map_name: str) -> int:
    import warehouse

    return warehouse.load_map(map_name).n_robots


def _group_checkpoint(out: Path, group: list[tuple[int, int]]) -> Path:
    """Where batch ``group`` keeps its checkpoint: ``batch-<digest>.pt``, with the list of its
    (experiment, seed) pairs in ``batch-<digest>.json`` beside it (a name listing them all
    would outgrow a file name's 255 bytes for large batches)."""
    import hashlib

    pairs = sorted(group)
    older = out / "checkpoints" / ("batch-" + "-".join(f"{e}.{s}" for e, s in pairs) + ".pt")
    if len(older.name) <= 255 and older.exists():  # written before the listings: keep using it
        return older
    digest = hashlib.sha1(json.dumps(pairs).encode()).hexdigest()[:16]
    path = out / "checkpoints" / f"batch-{digest}.pt"
    listing = path.with_suffix(".json")
    if not listing.exists():
        listing.parent.mkdir(parents=True, exist_ok=True)
        write_json(listing, {"simulations": pairs})
    return path


def _saved_groups(out: Path, pending: list[tuple[int, int]] | None) -> list[list[tuple[int, int]]]:
    """Batches that were interrupted with a simulation of ``pending`` (None: every one): the
    listing beside each checkpoint names its simulations (checkpoints written before the
    listings name them in the file name)."""
    groups = []
    for path in sorted((out / "checkpoints").glob("batch-*.pt")):
        if ".prev" in path.name:
            continue
        listing = path.with_suffix(".json")
        if listing.exists():
            group = [tuple(p) for p in json.loads(listing.read_text())["simulations"]]
        else:
            group = [
                tuple(int(x) for x in item.split("."))
                for item in path.stem.removeprefix("batch-").split("-")
            ]
        if pending is None or any(tuple(g) in pending for g in group):
            groups.append([tuple(g) for g in group])
    return groups


def _trained_episodes(out: Path, group: list[tuple[int, int]]) -> int:
    """The episodes an interrupted batch's members had trained by its checkpoint (those
    still in the batch; a member that left has its simulation file)."""
    from ..runs.checkpoint import CheckpointError, load_latest

    path = _group_checkpoint(out, group)
    if not path.exists():
        return 0
    try:
        state = load_latest(path)
    except CheckpointError:  # the batch itself says so when it resumes
        return 0
    counts = (state.get("member_episodes") or {}).get("count")
    if counts is not None:
        return int(sum(counts))
    return int(state.get("episodes", 0)) * len(state.get("members", group))


class _Direct:
    """Events of a batch run in this process, straight to the progress display."""

    def __init__(self, progress) -> None:
        self.progress = progress

    def put(self, event: tuple[str, int]) -> None:
        _apply(self.progress, event)


def _optimally_performed(path: Path) -> bool:
    """Whether the finished simulation in ``path`` (its ``.json``) was optimally performed."""
    return json.loads(path.read_text())["greedy"]["result"] == "optimally performed"


def _apply(progress, event: tuple[str, int]) -> None:
    kind, value = event
    if kind == "episodes":
        progress.update(episodes=value)
    else:
        progress.update(finished=1, optimal=value)


def _run_group(
    group: list[Pair],
    agent: dict,
    out: str,
    events=None,
    tensorboard: bool = False,
    suite_name: str = "thesis",
    maps: int = GENERATED_MAPS,
    ppo_agent: dict | None = None,
) -> float:
    """Train one batch (:func:`~trainers.engines.batched.train_simulations`: S simulations
    of ``envs`` = E worlds each; an actor-critic experiment's with ``ppo_agent``'s
    settings); ``events`` (a queue) receives ``("episodes", n)`` about twice a second and
    ``("finished", 1 if optimally performed else 0)`` per simulation."""
    from ..engines.batched import SimulationSpec, train_simulations
    from ..network import policy_entries
    from ..runs.checkpoint import run_entries, save_checkpoint
    from ..runs.scalars import log_scalars

    table = suite(suite_name, maps)
    learners = {table[e].agent for e, _ in group}
    if len(learners) != 1:
        raise ValueError(f"a batch trains one learner; got {sorted(learners)}")
    learner = learners.pop()
    config = TrainConfig(**agent).for_agent(learner)
    kind = "batched"
    if learner in PPO_AGENTS:
        if ppo_agent is None:
            raise ValueError("the actor-critic rows need their settings (ppo_agent)")
        config, kind = TrainConfig(**ppo_agent).replace(agent=learner), "ppo"
    rows = [table[e].settings(config) for e, _ in group]  # each row's worlds and episodes
    if any(row != rows[0] for row in rows):
        raise ValueError("a batch trains rows of the same worlds and episodes")
    config = rows[0]
    specs = [SimulationSpec(table[e].world(config), seed, tag=str(e)) for e, seed in group]
    start = time.perf_counter()
    pending = {"episodes": 0, "sent": time.perf_counter()}
    loggers: dict[int, object] = {}

    def logger(i: int):
        if i not in loggers:
            from torchrl.record.loggers import TensorboardLogger

            e, seed = group[i]
            loggers[i] = TensorboardLogger(
                exp_name=f"exp{e}-seed{seed}", log_dir=str(Path(out) / "tensorboard")
            )
        return loggers[i]

    def on_episode(i: int, row, updates: int) -> None:
        if tensorboard:
            log_scalars(logger(i), row.as_metrics(), updates)
        pending["episodes"] += 1
        now = time.perf_counter()
        if events is not None and now - pending["sent"] > 0.5:
            events.put(("episodes", pending["episodes"]))
            pending["episodes"], pending["sent"] = 0, now

    def save(result) -> None:
        experiment, seed = int(result.spec.tag), result.spec.seed
        if sim_file(Path(out), experiment, seed).exists():
            # written before an interruption, trained again from an older checkpoint of its
            # batch (a resume is exact: the same files): written and counted once
            return
        world = result.spec.world
        simulation = config.replace(map=world.map, vision=world.vision, seed=seed)
        save_checkpoint(
            sim_file(Path(out), experiment, seed, ".pt"),
            {  # a policy-only checkpoint (no training, no worlds): the simulation has finished
                **run_entries(
                    kind,
                    simulation,
                    policy_entries(result.network, result.layers[0]),
                    None,
                    None,
                ),  # fmt: skip
                "episodes": len(result.rows),
                "unlogged": [],
                "wall_s": result.wall_s,
            },
        )
        data = result.as_dict()
        data["experiment"] = experiment
        data["simulations_in_batch"] = len(group)
        write_json(sim_file(Path(out), experiment, seed), data)
        if events is not None:
            events.put(("episodes", pending["episodes"]))
            pending["episodes"] = 0
            events.put(("finished", int(result.greedy["result"] == "optimally performed")))

    checkpoint = _group_checkpoint(Path(out), group)
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    train_simulations(
        specs,
        config,
        on_finish=save,
        checkpoint=checkpoint,
        on_episode=on_episode,
        tensorboard=logger if tensorboard else None,
    )
    return time.perf_counter() - start


#: In a worker of the pool: the queue its batches' progress events go to.
_POOL_EVENTS = None


def _join_pool(events) -> None:
    """A pool worker's start: keep the pool's event queue (a queue reaches a worker only as
    it starts, not with each task)."""
    global _POOL_EVENTS
    _POOL_EVENTS = events


def _run_group_in_pool(group: list[Pair], agent: dict, out: str, *run_args) -> float:
    """:func:`_run_group` in a worker of the pool, its events to the pool's queue."""
    return _run_group(group, agent, out, _POOL_EVENTS, *run_args)


class _Kept:
    """Events of a batch run in a Ray task, kept to be sent back with its result."""

    def __init__(self) -> None:
        self.events: list[tuple[str, int]] = []

    def put(self, event: tuple[str, int]) -> None:
        self.events.append(event)


def run_batch_task(group: list, agent: dict, out: str, run_args: list) -> dict:
    """One batch, in a Ray worker (``reproduce --address``): what ``_run_group`` computes in
    a process of the pool, its progress events returned instead of queued."""
    kept = _Kept()
    wall = _run_group([tuple(p) for p in group], agent, out, kept, *run_args)
    return {"events": kept.events, "wall_s": wall}


def _run_on_ray(groups, agent: dict, out: Path, run_args, address: str, display) -> None:
    """Run ``groups`` as Ray tasks on the cluster at ``address``; each finished batch's
    events reach ``display``. A batch that is stopped keeps its checkpoint, and the next run
    resumes it, as in the pool."""
    tasks = [
        {
            "function": "trainers.experiments.reproduce:run_batch_task",
            "args": [group, agent, str(out.resolve()), list(run_args)],
        }
        for group in groups
    ]

    def on_result(result: dict) -> None:
        for kind, value in result.get("events", []):
            _apply(display, (kind, value))

    run_tasks("warehouse reproduce --address", tasks, out, address, on_result)


def _drain(events, display, timeout: float) -> bool:
    """Apply every event waiting in ``events`` (waiting up to ``timeout`` for the first);
    whether there was any."""
    import queue

    any_event = False
    try:
        event = events.get(timeout=timeout) if timeout else events.get_nowait()
        while True:
            _apply(display, event)
            any_event = True
            event = events.get_nowait()
    except queue.Empty:
        pass
    return any_event


def reproduce(options: ReproduceOptions, progress=print) -> dict:
    """Run (or resume) the reproduction into ``options.out``; returns ``results.json``'s dict."""
    options.validate()
    out = Path(options.out)
    (out / "simulations").mkdir(parents=True, exist_ok=True)
    settings_file = out / "settings.json"
    if settings_file.exists():
        previous = json.loads(settings_file.read_text())
        upgraded = False
        # fields added since the folder was written had their defaults then (or the value
        # that reproduces how it trained, FORMER_DEFAULTS)
        defaults = TrainConfig()
        learners = {x.agent for x in options.table.values()}
        for name in set(options.settings()["agent"]) - set(previous.get("agent", {})):
            value = getattr(defaults, name)
            if name in FORMER_DEFAULTS and learners & set(FORMER_DEFAULTS[name][1]):
                value = FORMER_DEFAULTS[name][0]
            previous.setdefault("agent", {})[name] = value
        if "ppo_agent" in options.settings():  # folders from before the actor-critic rows
            previous.setdefault("ppo_agent", options.settings()["ppo_agent"])
        if "large_fleets" in options.settings() and "large_fleets" not in previous:
            # folders from before the larger fleets' rows had their own: their rows 13 and
            # 14 trained QMIX, so such a folder continues only if it holds none of them
            ids = [e for e, x in options.table.items() if (x.map, x.agent) in LARGE_FLEET_ROWS]
            if any(any((out / "simulations").glob(f"exp{e}-seed*.json")) for e in ids) or any(
                e in ids for g in _saved_groups(out, None) for e, _ in g
            ):
                raise ConfigError(
                    f"out: {out} holds experiments 13 and 14 as QMIX trained them before "
                    "they became IPPO rows; remove its simulations/exp13-* and exp14-* files "
                    "and the batch checkpoints that list them, or choose another --out"
                )
            previous["large_fleets"] = options.settings()["large_fleets"]
            upgraded = True
        if previous != options.settings():
            raise ConfigError(
                f"out: {out} holds a reproduction with other settings; choose another --out"
            )
        if upgraded:  # written, so that its own new simulations of 13 and 14 are not refused
            write_json(settings_file, options.settings())
    else:
        write_json(settings_file, options.settings())
    maps = options.maps or GENERATED_MAPS
    wanted = [(e, s) for e in options.experiments for s in range(options.seeds)]
    pending = [p for p in wanted if not sim_file(out, *p).exists()]
    done = len(wanted) - len(pending)
    progress(f"{len(wanted)} simulations: {done} already finished, {len(pending)} to run")
    resumed = _saved_groups(out, pending)
    in_resumed = {p for g in resumed for p in g}
    groups = resumed + _groups(
        [p for p in pending if p not in in_resumed],
        options.jobs,
        options.simulations_per_batch,
        options.suite,
        maps,
        one_world=options.agent.trail > 0,
    )
    if resumed:
        progress(f"resuming {len(resumed)} interrupted batch(es) from their checkpoints")
    agent = options.agent.to_dict()
    start = time.perf_counter()
    display = None
    if pending:  # the kept simulations count as done, and their optimal results as found
        optimal = sum(_optimally_performed(sim_file(out, *p)) for p in wanted if p not in pending)
        length = {e: options.episodes * options.table[e].episodes_scale for e, _ in wanted}
        episodes = (  # done: the finished simulations' and the interrupted batches' so far
            sum(length[e] for e, s in wanted if (e, s) not in pending)
            + sum(_trained_episodes(out, g) for g in resumed),
            sum(length[e] for e, _ in wanted),
        )
        display = BatchProgress(
            len(wanted), options.episodes, done=done, optimal=optimal, episodes=episodes
        )
    tb = options.tensorboard
    ppo = options.ppo_agent.to_dict() if options.ppo_agent is not None else None
    run_args = (tb, options.suite, maps, ppo)
    try:
        if options.address is not None and groups:
            try:
                _run_on_ray(groups, agent, out, run_args, options.address, display)
            except ConfigError:  # no cluster: its one line, not the progress's closing one
                if display is not None:
                    display.close(final_line=False)
                display = None
                raise
        elif len(groups) == 1 or options.jobs == 1:
            # in this process, batch after batch: a pool of one worker would only add its
            # start (a fresh interpreter importing torch and TorchRL, seconds)
            for group in groups:
                _run_group(group, agent, str(out), _Direct(display), *run_args)
        elif groups:
            # The pool's resource tracker (a separate process) would print a warning about
            # semaphores that TorchRL's collectors leave to it at exit; it is harmless.
            os.environ.setdefault("PYTHONWARNINGS", "ignore:resource_tracker:UserWarning")
            events = spawn_context().Queue()  # handed to each worker as it starts
            jobs = min(len(groups), options.jobs)
            with (
                _terminate_raises() as started,
                worker_pool(jobs, initializer=_join_pool, initargs=(events,)) as pool,
            ):
                started()
                waits = [
                    pool.apply_async(_run_group_in_pool, (g, agent, str(out), *run_args))
                    for g in groups
                ]
                while not all(w.ready() for w in waits):
                    _drain(events, display, timeout=0.5)
                # a worker's last events travel through its queue's feeder thread and may
                # arrive after its result: apply them until the queue stays quiet
                while _drain(events, display, timeout=0.5):
                    pass
                for wait in waits:
                    wait.get()
    finally:
        if display is not None:
            display.close()
        if pending:  # this segment's time counts, even when it was interrupted
            wall = _add_wall_time(out, time.perf_counter() - start)
    if not pending:  # a rebuild keeps the time of the run that trained them, if it knew it
        previous = out / "results.json"
        wall = json.loads(previous.read_text()).get("wall_time_s") if previous.exists() else None
    results = gather_results(options, out, wall)
    write_json(out / "results.json", results)
    (out / "results.md").write_text(results_markdown(results))
    plot_figures(results, options, out)
    return results
