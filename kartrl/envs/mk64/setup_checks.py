"""Finding gym-mupen64plus and checking the emulator setup it needs.

:func:`mupen64plus_config` reads gym-mupen64plus' own config files; :func:`check_mk64_setup`
imports the old ``gym`` and ``gym_mupen64plus`` and checks the emulator, the input plugin,
the ROM and Xvfb, failing with one :class:`~kartrl.errors.KartrlError` line that names what is
missing and points to :data:`DOCS`.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
from pathlib import Path

from kartrl.errors import KartrlError

DOCS = "docs/mk64.md"
"""The setup page that the package's error messages point to."""

_CONFIG_DEFAULTS = {
    "MUPEN_CMD": "mupen64plus",
    "INPUT_DRIVER_PATH": "/usr/local/lib/mupen64plus/mupen64plus-input-bot.so",
    "USE_XVFB": True,
    "XVFB_CMD": "Xvfb",
    "VGLRUN_CMD": "vglrun",
    "ROM_NAME": "marioKart.n64",
}


def _read_flat_yaml(path: Path) -> dict:
    """``KEY: value`` lines of gym-mupen64plus' config files (PyYAML when it is installed)."""
    try:
        import yaml  # lazy: optional, gym-mupen64plus' dependency, not kartrl's

        return dict(yaml.safe_load(path.read_text()) or {})
    except ImportError:
        pass
    out: dict = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if ":" not in line:
            continue
        key, value = (s.strip() for s in line.split(":", 1))
        value = value.strip("'\"")
        out[key] = {"true": True, "false": False}.get(value.lower(), value)
    return out


def mupen64plus_config(package_dir: Path) -> dict:
    """gym-mupen64plus' settings, from its ``envs/config.yml`` and ``mario_kart_config.yml``."""
    config = dict(_CONFIG_DEFAULTS)
    for part in ("envs/config.yml", "envs/MarioKart64/mario_kart_config.yml"):
        path = package_dir / part
        if path.is_file():
            config.update(_read_flat_yaml(path))
    if "ROM_PATH" in config and "ROM_NAME" not in config:  # older layout
        config["ROM_NAME"] = Path(str(config["ROM_PATH"])).name
    return config


def _missing(what: str) -> KartrlError:
    return KartrlError(f"Mario Kart 64 is not set up: {what}; see {DOCS}")


def check_mk64_setup():
    """Import the old ``gym`` and ``gym_mupen64plus`` and check what the emulator launch needs.

    Checked, in order: the ``gym`` package (gym-mupen64plus' 0.7.4 API), ``gym_mupen64plus``,
    then, unless ``EXTERNAL_EMULATOR`` is set (its docker-compose setup), the emulator command
    (``MUPEN_CMD``), the input-bot plugin (``INPUT_DRIVER_PATH``), the ROM
    (``gym_mupen64plus/ROMs/<ROM_NAME>``) and, with ``USE_XVFB``, ``Xvfb`` and ``vglrun``.

    Returns:
        the imported old ``gym`` module, to ``make`` envs with.

    Raises:
        KartrlError: one line naming everything missing, pointing to ``docs/mk64.md``.
    """
    if importlib.util.find_spec("gym_mupen64plus") is None:
        raise _missing(
            "gym-mupen64plus is not installed (install it from its repository, "
            "github.com/bzier/gym-mupen64plus)"
        )
    if importlib.util.find_spec("gym") is None:
        raise _missing("gym-mupen64plus needs the old 'gym' package (gym==0.7.4), not installed")
    try:
        gym_old = importlib.import_module("gym")  # lazy: optional, gym-mupen64plus' gym 0.7.4
        package = importlib.import_module("gym_mupen64plus")  # lazy: optional emulator package
    except Exception as exc:  # an old package on a new Python fails in many ways
        first = (str(exc).strip() or type(exc).__name__).splitlines()[0]
        raise _missing(f"gym-mupen64plus does not import ({type(exc).__name__}: {first})") from None

    if os.environ.get("EXTERNAL_EMULATOR"):
        return gym_old
    package_dir = Path(package.__file__).resolve().parent
    config = mupen64plus_config(package_dir)
    problems = []
    if shutil.which(str(config["MUPEN_CMD"])) is None:
        problems.append(f"the emulator {config['MUPEN_CMD']!r} is not on PATH")
    plugin = Path(os.path.expanduser(str(config["INPUT_DRIVER_PATH"])))
    if not plugin.is_file():
        problems.append(f"the input plugin {plugin} is missing (mupen64plus-input-bot)")
    rom = package_dir / "ROMs" / str(config["ROM_NAME"])
    if not rom.is_file():
        problems.append(f"the ROM {rom} is missing")
    if config.get("USE_XVFB", True):
        for key in ("XVFB_CMD", "VGLRUN_CMD"):
            if shutil.which(str(config[key])) is None:
                problems.append(f"{config[key]!r} is not on PATH")
    if problems:
        raise _missing("; ".join(problems))
    return gym_old
