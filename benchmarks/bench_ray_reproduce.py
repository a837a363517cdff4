"""A reproduction on a local Ray cluster against the same reproduction in the process pool.

    python benchmarks/bench_ray_reproduce.py [--suite thesis|fleets] [--experiments 1,2]
                                             [--seeds 4] [--episodes 100] [--jobs 2]
                                             [--preset thesis|strong|fleets]

Runs ``warehouse reproduce`` twice into temporary folders: with ``--jobs`` local processes,
then with ``--address`` on a Ray head node this script starts on this machine (``ray start
--head``, as many CPUs as ``--jobs``) and stops afterwards. The batches are the same (``--jobs``
decides them), so the results must be too: the script checks that, and prints both wall
times (the cluster's includes its driver's start, not the head node's), their ratio and the
machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from trainers.runs.provenance import machine


def _without_times(data):
    if isinstance(data, dict):
        return {k: _without_times(v) for k, v in data.items() if not k.endswith("_s")}
    if isinstance(data, list):
        return [_without_times(x) for x in data]
    return data


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--suite", default="thesis", choices=("thesis", "fleets"))
    parser.add_argument("--experiments", default="1,2")
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--preset", choices=("thesis", "strong", "fleets"))
    args = parser.parse_args()
    from trainers import TrainConfig
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions
    from trainers.presets import SUITE_PRESETS, preset_fields

    preset = args.preset or SUITE_PRESETS.get(args.suite)
    agent = TrainConfig(**preset_fields(preset)) if preset else TrainConfig()

    def options(out: Path, address: str | None = None) -> ReproduceOptions:
        return ReproduceOptions(
            [int(x) for x in args.experiments.split(",")], suite=args.suite,
            seeds=args.seeds, episodes=args.episodes, out=out, agent=agent, jobs=args.jobs,
            address=address,
        )  # fmt: skip

    ray = shutil.which("ray", path=os.path.dirname(sys.executable))
    if ray is None:
        sys.exit("bench_ray_reproduce: Ray is missing: pip install -e '.[distributed]'")
    env = {**os.environ, "RAY_AUTH_MODE": "disabled"}
    os.environ["RAY_AUTH_MODE"] = "disabled"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    quiet = lambda line: None  # noqa: E731
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        local = reproduce(options(Path(tmp) / "pool"), progress=quiet)
        pool_s = time.perf_counter() - start
        temp = tempfile.mkdtemp(prefix="wh-rb-")
        subprocess.run(
            [ray, "start", "--head", "--port", str(port), "--num-cpus", str(args.jobs),
             "--node-ip-address", "127.0.0.1", "--include-dashboard", "false",
             "--disable-usage-stats", "--temp-dir", temp],
            check=True, capture_output=True, env=env,
        )  # fmt: skip
        try:
            start = time.perf_counter()
            remote = reproduce(options(Path(tmp) / "ray", f"127.0.0.1:{port}"), progress=quiet)
            ray_s = time.perf_counter() - start
        finally:
            subprocess.run([ray, "stop", "--force"], capture_output=True, env=env)
            shutil.rmtree(temp, ignore_errors=True)
    same = json.dumps(_without_times(local)) == json.dumps(_without_times(remote))
    simulations = len(args.experiments.split(",")) * args.seeds
    print(
        f"{args.suite} suite, experiments {args.experiments}, {simulations} simulations x "
        f"{args.episodes} episodes, preset {preset or 'thesis'}, --jobs {args.jobs}"
    )
    print("| how | wall s |")
    print("| --- | --- |")
    print(f"| process pool ({args.jobs} processes) | {pool_s:.1f} |")
    print(f"| local Ray cluster ({args.jobs} CPUs) | {ray_s:.1f} |")
    print(f"cluster / pool: {ray_s / pool_s:.2f}; identical results: {'yes' if same else 'NO'}")
    print(f"machine: {json.dumps(machine())}")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
