"""Where an installed configuration file is: the one lookup rule of all HEXO packages.

`config_file(package, name)` is `share/<package>/config/<name>` of the installed workspace (found
through the ament index, as `ros2 run` would), unless `$HEXO_CONFIG_DIR` is set: then
`$HEXO_CONFIG_DIR/<name>` (a test or a deployment pointing every package at one folder). No
machine-specific absolute path is ever assumed: without an install (running from a source
checkout, ament index absent), the repository's own `config/` folder next to `src/` is used.
"""
from __future__ import annotations

import os
import pathlib

ENV_CONFIG_DIR = "HEXO_CONFIG_DIR"


class ConfigNotFoundError(FileNotFoundError):
    """A configuration file that is in none of the places the lookup rule allows."""


def source_config_dir() -> pathlib.Path:
    """The repository's config/ when this module runs from a source checkout
    (src/hexo_common/hexo_common/config_paths.py -> <repo>/config); may not exist."""
    return pathlib.Path(__file__).resolve().parents[3] / "config"


def _installed_share(package: str) -> pathlib.Path | None:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None
    try:
        return pathlib.Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, LookupError):
        return None


def config_candidates(package: str, name: str) -> list[pathlib.Path]:
    """The places looked at for config file `name` of `package`, in order."""
    env = os.environ.get(ENV_CONFIG_DIR)
    if env:
        return [pathlib.Path(env) / name]
    out = []
    share = _installed_share(package)
    if share is not None:
        out.append(share / "config" / name)
    out.append(source_config_dir() / name)
    return out


def config_file(package: str, name: str, *, must_exist: bool = True) -> pathlib.Path:
    """The config file `name` (e.g. "hexo.dbc", "foxglove/hexo.json") of `package`.

    Order: `$HEXO_CONFIG_DIR/<name>` alone when that variable is set; else the installed
    `share/<package>/config/<name>`; else the source checkout's `config/<name>`. The first that
    exists is returned. Raises ConfigNotFoundError listing every place looked at when none exists
    and `must_exist` (else the first candidate is returned, for a file about to be written)."""
    candidates = config_candidates(package, name)
    for path in candidates:
        if path.is_file():
            return path
    if not must_exist:
        return candidates[0]
    raise ConfigNotFoundError(f"config file {name!r} of package {package} not found (looked in "
                              f"{', '.join(str(c) for c in candidates)}; set ${ENV_CONFIG_DIR} to a folder holding it)")
