"""The run's policy picked by its greedy episodes (``TrainConfig.greedy_every``).

A Q-learner's final weights are not always its best greedy policy: on a fleet, a team whose
exploring episodes deliver every piece can, played greedily, walk two robots into each other
until the step limit (docs/FLEETS.md, "Larger fleets"). With ``greedy_every = K`` every
simulation plays one greedy episode (on a fresh copy of its map, reset with seed 0, as the
final greedy episode) after each collector batch in which its K-th, 2K-th, ... episode ended,
with the weights of that moment (every episode that ended counts, so a run's last batch
may pass a multiple after its last episode: the final weights then play once more, and a tie
goes to them), and keeps the weights of the best greedy return so far
(a later episode wins a tie: it has learned more). At the end the run's policy (the weights
it saves as its ``network``, the summary's greedy episode and its result) is the better of
those kept weights and the final ones (the final ones win a tie), as Stable-Baselines3's
``EvalCallback`` keeps its best model. Training itself is unchanged: the greedy episodes
draw from no generator of the run (the copy of the network they play initialises its layers
inside ``torch.random.fork_rng``) and store nothing in its memory, so ``metrics.csv`` is
the run's without them. They are interaction with the world all the same, which the run's
``env_steps`` does not count: the greedy dict counts them as ``selection_episodes`` and
``selection_env_steps``.

The kept weights are part of every checkpoint (``selection``), keyed by the simulation's
index in its batch's specs, so a resumed run, a batch whose members left and a run
extended with ``--resume --episodes`` pick as the uninterrupted run does.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

import warehouse

from ..evaluation import greedy_actor, run_greedy_episode
from ..network import policy_entries, robot_ids
from ..runs.checkpoint import CheckpointError


class GreedySelection:
    """The best greedy weights so far of each simulation of a batch (``simulations``), one
    greedy episode every ``every`` of its episodes; ``every`` = 0 keeps nothing and picks
    the final weights. ``worlds(i)`` builds a fresh PettingZoo env of simulation ``i``'s
    map; ``agent_id``: whether the network reads each robot's one-hot id
    (``TrainConfig.agent_id``)."""

    def __init__(
        self,
        every: int,
        simulations: int,
        worlds: Callable[[int], warehouse.WarehouseEnv],
        agent_id: bool = False,
    ) -> None:
        self.every, self.worlds, self.agent_id = every, worlds, agent_id
        #: per simulation: None, or {"episode", "greedy" (a GreedyEpisode dict), "network"}
        self.best: list[dict | None] = [None] * simulations
        #: per simulation: the selection's greedy episodes played so far and their env steps
        #: (extra interaction with the world that the run's ``env_steps`` does not count)
        self.played: list[list[int]] = [[0, 0] for _ in range(simulations)]

    def due(self, before: int, after: int) -> int:
        """The last multiple of ``every`` that episode counts ``before`` -> ``after`` of one
        batch passed (the episode a greedy episode is played after), else 0."""
        if self.every == 0 or after // self.every == before // self.every:
            return 0
        return after // self.every * self.every

    def play(self, i: int, net: torch.nn.Module) -> dict:
        """Simulation ``i``'s greedy episode of ``net`` (a one-member network) as a dict."""
        world = self.worlds(i)
        ids = robot_ids(self.agent_id, len(world.possible_agents))
        episode = run_greedy_episode(world, greedy_actor(net, ids))
        return episode.as_dict()

    def consider(self, i: int, episode: int, net: torch.nn.Module, state: dict) -> None:
        """Play simulation ``i``'s greedy episode with ``net`` after its ``episode``-th
        episode and keep ``state`` (``net``'s one-member state dict) if it is the best so far."""
        greedy = self.play(i, net)
        self.played[i][0] += 1
        self.played[i][1] += int(greedy["steps"])
        best = self.best[i]
        if best is None or greedy["return"] >= best["greedy"]["return"]:
            network = {key: value.detach().clone() for key, value in state.items()}
            self.best[i] = {"episode": int(episode), "greedy": greedy, "network": network}

    def consider_member(self, i: int, episode: int, net, k: int) -> None:
        """:meth:`consider` for member ``k`` of the ensemble ``net`` (a network of the
        batch's members), its one-member copy built under ``fork_rng``: the copy's layers
        draw their initial weights, which must not move torch's generator for training."""
        with torch.random.fork_rng(devices=[]):
            self.consider(i, episode, net.member(k), net.member_state(k))

    def choose_member(self, i: int, net, k: int) -> tuple[dict, dict]:
        """:meth:`choose` over the final weights of member ``k`` of the ensemble ``net``."""
        return self.choose(i, self.play(i, net.member(k)), net.member_state(k))

    def choose(self, i: int, greedy: dict, network: dict) -> tuple[dict, dict]:
        """``(greedy, network)`` of simulation ``i``'s policy: its final ``greedy`` episode
        and weights ``network``, or the kept ones where their greedy return is higher (the
        greedy dict then names the episode after which they were kept,
        ``selected_after_episode``, and the final weights' greedy return,
        ``final_return``). With ``every`` > 0 the greedy dict also counts the selection's
        greedy episodes (``selection_episodes``) and their env steps
        (``selection_env_steps``)."""
        best = self.best[i]
        if self.every:
            episodes, steps = self.played[i]
            greedy = {**greedy, "selection_episodes": episodes, "selection_env_steps": steps}
        if best is None or best["greedy"]["return"] <= greedy["return"]:
            return greedy, network
        kept = {**greedy, **best["greedy"], "selected_after_episode": best["episode"],
                "final_return": greedy["return"]}  # fmt: skip
        return kept, best["network"]

    def state_dict(self) -> dict:
        return {"best": list(self.best), "played": [list(p) for p in self.played]}

    def load_state_dict(self, state: dict | None) -> None:
        """A checkpoint's ``selection`` (None, from a checkpoint without one: nothing kept)."""
        if state is None:
            return
        if not isinstance(state, dict) or set(state) != {"best", "played"}:
            raise CheckpointError("the checkpoint's selection is not a greedy selection's state")
        if len(state["best"]) != len(self.best) or len(state["played"]) != len(self.best):
            raise CheckpointError(
                f"the checkpoint's selection holds {len(state['best'])} simulations, not "
                f"{len(self.best)}"
            )
        self.best = list(state["best"])
        self.played = [[int(a), int(b)] for a, b in state["played"]]


class RunPolicy:
    """The policy of one simulation driven by :func:`~trainers.engines.worlds_loop.run_worlds`
    (the PettingZoo engine, the many-maps engine on one map): its :class:`GreedySelection`
    over ``spec``'s map (a :class:`~trainers.worlds.WorldSpec`), restored from ``resume``,
    and the final pick, computed once when the run has finished."""

    def __init__(self, config, spec, parts, resume: dict | None = None) -> None:
        self.parts = parts
        self.selection = GreedySelection(config.greedy_every, 1, lambda i: spec.build(),
                                         config.agent_id)  # fmt: skip
        if resume is not None:
            self.selection.load_state_dict(resume.get("selection"))
        self._pick: tuple[dict, dict] | None = None

    def after_batch(self, before: int, done: int) -> None:
        """:attr:`WorldsLearner.after_batch`: the greedy episode due after this batch."""
        episode = self.selection.due(before, done)
        if episode:
            self.selection.consider_member(0, episode, self.parts.net, 0)

    def pick(self) -> tuple[dict, dict]:
        """``(greedy, network)`` of the finished run (:meth:`GreedySelection.choose` over
        its final weights)."""
        if self._pick is None:
            self._pick = self.selection.choose_member(0, self.parts.net, 0)
        return self._pick

    def entries(self, entries: dict, finished: bool) -> dict:
        """A checkpoint's ``entries`` with the selection's state and, once ``finished``, the
        picked policy as its ``network``."""
        if finished:
            entries.update(policy_entries(self.pick()[1], self.parts.net.widths[0]))
        if self.selection.every:
            entries["selection"] = self.selection.state_dict()
        return entries


__all__ = ["GreedySelection", "RunPolicy"]
