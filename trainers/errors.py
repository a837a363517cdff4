"""The trainers' error for a bad setting, at the bottom of the package so that every module
(the config, its presets, the files it reads) can raise it without importing the others."""


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the field."""


__all__ = ["ConfigError"]
