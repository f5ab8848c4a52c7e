"""The config engine both of kartrl's learners use: sectioned dataclasses, presets, overrides.

A kartrl config is a dataclass whose fields are a ``preset`` name and a few *sections*, each
itself a dataclass of plain fields (``int``, ``float``, ``bool``, ``str``, ``None``-able ones and
tuples). :class:`SectionedConfig` gives such a class everything it needs beyond its fields:

* :meth:`~SectionedConfig.to_dict` / :meth:`~SectionedConfig.from_dict`: a JSON-able dict and
  back, every value converted to its declared type; unknown sections and fields raise
  :class:`ValueError` naming them;
* :meth:`~SectionedConfig.build`: a named preset with ``"section.field=value"`` overrides applied
  (a bare ``"field=value"`` is accepted when the name is unique across sections);
* ``LEGACY``: old ``"section.field"`` names that still read (a field that moved to another
  section keeps working on the command line and in files written before the move);
* :class:`Rule` and :func:`check_rules`: range and choice checks, one line per rule.

Example::

    cfg = Config.build("cpu", ["learner.lr=1e-3", "model.head=dueling"])
    assert Config.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
"""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, ClassVar, Union

__all__ = ["Rule", "SectionedConfig", "check_rules", "choice", "parse_value"]


@dataclass(frozen=True)
class Rule:
    """One check of a config value: ``test(value)`` must hold, else ``"key=value: <need>"``
    (``need`` may be a function, for a message that reads a registry when it is shown)."""

    key: str
    test: Callable[[Any], bool]
    need: str | Callable[[], str]


def choice(key: str, allowed: Iterable[str]) -> Rule:
    """The rule that ``key`` is one of ``allowed``, a tuple or a registry dict (read when
    checked, so a registry that grows later is honoured)."""
    return Rule(key, lambda v: v in tuple(allowed), lambda: f"expected one of {tuple(allowed)}")


def check_rules(cfg: Any, rules: Iterable[Rule]) -> None:
    """Raise :class:`ValueError` for the first rule ``cfg`` breaks."""
    for rule in rules:
        section, _, name = rule.key.partition(".")
        value = getattr(getattr(cfg, section), name)
        if not rule.test(value):
            need = rule.need() if callable(rule.need) else rule.need
            raise ValueError(f"{rule.key}={value!r}: {need}")


class SectionedConfig:
    """Mixin for a dataclass made of a ``preset`` name and section dataclasses.

    Subclasses set ``PRESETS`` (name -> zero-argument factory), optionally ``LEGACY`` (old
    ``"section.field"`` -> new ``"section.field"``) and ``PRESET_WORD`` (how errors name a
    preset: ``"supervised preset"``).
    """

    PRESETS: ClassVar[dict[str, Callable[[], Any]]] = {}
    LEGACY: ClassVar[dict[str, str]] = {}
    PRESET_WORD: ClassVar[str] = "preset"

    # --- structure -------------------------------------------------------------------------
    @classmethod
    def section_names(cls) -> tuple[str, ...]:
        """The sections, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "preset")

    @classmethod
    def section_type(cls, section: str) -> type:
        """The dataclass of ``section``."""
        return typing.get_type_hints(cls)[section]

    @classmethod
    def field_names(cls, section: str) -> set[str]:
        """The fields of ``section``."""
        return {f.name for f in dataclasses.fields(cls.section_type(section))}

    # --- dicts -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (tuples become lists)."""
        return dataclasses.asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        """Inverse of :meth:`to_dict`. Old layouts (``LEGACY`` names) are read into the new one;
        unknown names raise :class:`ValueError`."""
        sections: dict[str, dict[str, Any]] = {name: {} for name in cls.section_names()}
        kwargs: dict[str, Any] = {}
        for key, value in data.items():
            if key == "preset":
                kwargs["preset"] = str(value)
                continue
            if not isinstance(value, dict):
                raise ValueError(f"config section {key!r} is not a mapping")
            for name, raw in value.items():
                section, field = cls.resolve_key(f"{key}.{name}")
                sections[section][field] = raw
        for section, values in sections.items():
            section_cls = cls.section_type(section)
            hints = typing.get_type_hints(section_cls)
            fields = {n: _coerce(v, hints[n], f"{section}.{n}") for n, v in values.items()}
            kwargs[section] = section_cls(**fields)
        return cls(**kwargs)

    # --- presets and overrides -------------------------------------------------------------
    @classmethod
    def from_preset(cls, name: str):
        """A fresh copy of the named preset; unknown names raise :class:`ValueError`."""
        try:
            return cls.PRESETS[name]()
        except KeyError:
            raise ValueError(
                f"unknown {cls.PRESET_WORD} {name!r}: expected one of {sorted(cls.PRESETS)}"
            ) from None

    @classmethod
    def build(cls, preset_name: str, overrides: Iterable[str] = ()):
        """The named preset with ``"key=value"`` overrides applied (what the CLI calls)."""
        cfg = cls.from_preset(preset_name).with_overrides(overrides)
        cfg.preset = preset_name
        return cfg

    def with_overrides(self, overrides: Iterable[str]):
        """A copy with ``"section.field=value"`` (or unique ``"field=value"``) applied."""
        data = self.to_dict()
        for item in overrides:
            key, sep, raw = item.partition("=")
            key = key.strip()
            if not sep or not key:
                raise ValueError(f"override {item!r} is not of the form key=value")
            section, name = self.resolve_key(key)
            hints = typing.get_type_hints(self.section_type(section))
            data[section][name] = parse_value(raw.strip(), hints[name], f"{section}.{name}")
        return type(self).from_dict(data)

    @classmethod
    def resolve_key(cls, key: str) -> tuple[str, str]:
        """``(section, field)`` for ``"section.field"``, a ``LEGACY`` name or a unique bare
        field name; :class:`ValueError` names what is wrong."""
        key = cls.LEGACY.get(key, key)
        sections = cls.section_names()
        if "." in key:
            section, _, name = key.partition(".")
            if section not in sections:
                raise ValueError(f"unknown config section {section!r} in {key!r}: use {sections}")
            names = cls.field_names(section)
            if name not in names:
                raise ValueError(f"unknown config field {key!r}; {section} has {sorted(names)}")
            return section, name
        matches = [s for s in sections if key in cls.field_names(s)]
        if not matches:
            raise ValueError(f"unknown config field {key!r}")
        if len(matches) > 1:
            raise ValueError(f"ambiguous config field {key!r}: prefix it with one of {matches}")
        return matches[0], key


def short_keys(keys: Iterable[str]) -> list[str]:
    """Each ``"section.field"`` key as its bare field name, or whole where two of ``keys``
    share that field name: the names of arms in a sweep and in a comparison
    (``["model.head", "learner.lr"]`` -> ``["head", "lr"]``)."""
    keys = list(keys)
    fields = [k.rpartition(".")[2] for k in keys]
    return [f if fields.count(f) == 1 else k for f, k in zip(fields, keys, strict=True)]


def value_text(value: Any) -> str:
    """A typed config value as ``--set`` text that reads back as the same value (``true``,
    ``none``, ``32,64,64,64``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "none"
    if isinstance(value, list | tuple):
        return ",".join(value_text(v) for v in value)
    return str(value)


def parse_value(raw: str, hint: Any, where: str) -> Any:
    """Convert the text of an override to a value of type ``hint``."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (Union, types.UnionType):
        if raw.lower() in ("none", "null") and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return parse_value(raw, inner, where)
    if origin is tuple:
        parts = [p for p in raw.strip("()[] ").split(",") if p.strip()]
        return tuple(parse_value(p.strip(), args[0], where) for p in parts)
    if hint is bool:
        low = raw.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"{where}: cannot read {raw!r} as a bool")
    try:
        if hint is int:
            return int(float(raw)) if "e" in raw.lower() else int(raw.replace("_", ""))
        if hint is float:
            return float(raw)
    except ValueError:
        raise ValueError(f"{where}: cannot read {raw!r} as {hint.__name__}") from None
    return raw


def _coerce(value: Any, hint: Any, where: str) -> Any:
    """Convert a JSON-decoded value to type ``hint`` (lists to tuples, ints to floats)."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (Union, types.UnionType):
        if value is None:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(value, inner, where)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ValueError(f"{where}: expected a list, got {value!r}")
        return tuple(_coerce(v, args[0], where) for v in value)
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if hint in (int, float, bool, str) and not isinstance(value, hint):
        raise ValueError(f"{where}: expected {hint.__name__}, got {value!r}")
    if hint is int and isinstance(value, bool):
        raise ValueError(f"{where}: expected int, got {value!r}")
    return value
