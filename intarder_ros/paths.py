"""Where the package's data (config/, scenarios, DBC, launch/) lives.

Three installs must work:
- a source checkout or `pip install -e .` (no data_files installed): the
  `config/` folder beside the package;
- `pip install .`: data_files under `<prefix>/share/intarder_ros`;
- colcon on a real ROS 2 install: the ament index share directory.
`INTARDER_ROS_SHARE` overrides all three.
"""
from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

PACKAGE = "intarder_ros"


@lru_cache(maxsize=1)
def share_dir() -> Path:
    """Return the folder that holds `config/` (and `launch/`)."""
    env = os.environ.get("INTARDER_ROS_SHARE")
    if env:
        return Path(env)
    source = Path(__file__).resolve().parent.parent
    if (source / "config" / "scenarios").is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(PACKAGE))
    except Exception:  # not a ROS install, or package not in the index
        pass
    for prefix in (sys.prefix, sys.base_prefix):
        cand = Path(prefix) / "share" / PACKAGE
        if (cand / "config").is_dir():
            return cand
    raise FileNotFoundError(
        "cannot find the intarder_ros config folder: set INTARDER_ROS_SHARE "
        "to the folder that contains config/"
    )


def config_dir() -> Path:
    return share_dir() / "config"


def config_file(name_or_path: str | os.PathLike, folder: str, what: str) -> Path:
    """A YAML file given by path, or by name from config/<folder>/ (FileNotFoundError listing the names)."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    cand = config_dir() / folder / f"{p.name}.yaml"
    if cand.exists():
        return cand
    known = sorted(x.stem for x in (config_dir() / folder).glob("*.yaml"))
    raise FileNotFoundError(f"{what} {str(name_or_path)!r} not found: give a YAML path or one of {known}")


def scenario_path(name_or_path: str | os.PathLike) -> Path:
    """Resolve a scenario given by file path or by name (`mountain_sine`)."""
    return config_file(name_or_path, "scenarios", "scenario")


def source_commit() -> dict | None:
    """{"id": HEAD, "dirty": bool} of the source checkout the package runs from (a git clone or worktree);
    None if it is not one, or git cannot tell. The provenance of a reference run (compare/) and the line
    under a run's plots (sim/plots.py)."""
    import subprocess

    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip() != ""
    except (OSError, subprocess.SubprocessError):
        return None
    return {"id": head, "dirty": dirty}
