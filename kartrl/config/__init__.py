"""Configuration: the DRQN's sectioned dataclasses (:mod:`kartrl.config.drqn`) and presets
(:mod:`kartrl.config.presets`), on the config engine both learners share
(:mod:`kartrl.config.engine`)."""

from kartrl.config.drqn import (
    LEGACY,
    RULES,
    Config,
    EnvConfig,
    ExploreConfig,
    LearnerConfig,
    ModelConfig,
    ReplayConfig,
    RunConfig,
)
from kartrl.config.engine import (
    Rule,
    SectionedConfig,
    check_rules,
    choice,
    parse_value,
    short_keys,
    value_text,
)
from kartrl.config.presets import (
    DEFAULT_PRESET,
    PRESETS,
    TRACK_SETTINGS,
    apply_overrides,
    build_config,
    default_preset,
    preset,
)

__all__ = [
    "DEFAULT_PRESET",
    "LEGACY",
    "PRESETS",
    "TRACK_SETTINGS",
    "RULES",
    "Config",
    "EnvConfig",
    "ExploreConfig",
    "LearnerConfig",
    "ModelConfig",
    "ReplayConfig",
    "Rule",
    "RunConfig",
    "SectionedConfig",
    "apply_overrides",
    "default_preset",
    "build_config",
    "check_rules",
    "choice",
    "parse_value",
    "preset",
    "short_keys",
    "value_text",
]
