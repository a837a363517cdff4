"""How a config differs: from the thesis's defaults (``changed_settings``) and from the
named preset it is closest to (``matching_preset``, ``preset_entries``), for summaries and
reports. Above both :mod:`trainers.config` and :mod:`trainers.presets`, which it reads."""

from __future__ import annotations

from typing import Any

from .config import TrainConfig, fields_where, supervised_reads
from .presets import PRESETS, without_unread

#: Fields that do not decide what is learnt (where files go, logging, the engine, which gives
#: the same numbers) and the world's own settings, printed separately.
NOT_SETTINGS = fields_where("experiment") + fields_where("run")


def changed_settings(config) -> dict:
    """The training fields of ``config`` that differ from the thesis's defaults."""
    defaults = TrainConfig()
    return {
        k: v
        for k, v in config.to_dict().items()
        if k not in NOT_SETTINGS and getattr(defaults, k) != v
    }


def matching_preset(config) -> tuple[str, dict[str, Any]]:
    """The preset ``config`` is closest to and the fields it changes from it: the named
    preset from whose settings it differs in the fewest fields ("thesis" on a tie), a changed
    field of the preset counted as one; a preset's world and run fields (the general preset's
    layouts and episodes) may differ."""
    defaults = TrainConfig()
    best = ("thesis", changed_settings(config))
    for name, fields in PRESETS.items():
        if name == "thesis":
            continue
        # as the preset serves this agent (the supervised learner reads fewer fields)
        fields = without_unread({**fields, "agent": config.agent}, name, supervised_reads())
        changes = {
            k: v
            for k, v in config.to_dict().items()
            if k not in NOT_SETTINGS and fields.get(k, getattr(defaults, k)) != v
        }
        if len(changes) < len(best[1]):
            best = (name, changes)
    return best


def preset_entries(config) -> dict:
    """``preset``: the named preset the run's fields follow (trainers.presets), and
    ``preset_changes``: the fields it changes from that preset."""
    name, changes = matching_preset(config)
    return {"preset": name, "preset_changes": changes}


__all__ = ["NOT_SETTINGS", "changed_settings", "matching_preset", "preset_entries"]
