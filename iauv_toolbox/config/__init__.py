"""Validated, frozen configuration. ``load_config()`` gives the defaults of ``default.yaml``."""

from .root import (
    DEFAULT_CONFIG_PATH,
    Config,
    ConfigError,
    config_from_dict,
    dump_config_yaml,
    load_config,
    read_yaml,
)

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "Config",
    "ConfigError",
    "config_from_dict",
    "dump_config_yaml",
    "load_config",
    "read_yaml",
]
