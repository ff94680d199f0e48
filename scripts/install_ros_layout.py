#!/usr/bin/env python3
"""Lay out the workspace's Python packages in a prefix the way `ros2 run` expects.

`pip install -e` puts console scripts in <prefix>/bin and installs no data files, but
`ros2 run PKG EXE` looks for <prefix>/lib/PKG/EXE and the ament index marker
<prefix>/share/ament_index/resource_index/packages/PKG. This writes, for every
package under src/ with a setup.py:
  - <prefix>/lib/PKG/EXE: a small sh wrapper that starts the venv's console script
    (works whatever python is first on PATH),
  - the ament index marker and <prefix>/share/PKG/package.xml,
  - <prefix>/share/exo_rig/config -> the workspace's config/ (a link, so edits apply).
Safe to run again: it rewrites the same files.
"""
import argparse
import importlib.metadata
import os
import shutil
import stat
import sys
from pathlib import Path

WRAPPER = """#!/bin/sh
# Entry point of `ros2 run {package} {name}` in this venv (written by scripts/install_ros_layout.py).
exec "{target}" "$@"
"""


def console_scripts(package: str) -> list[str]:
    """Names of the console scripts that the installed distribution `package` declares."""
    dist = importlib.metadata.distribution(package)
    return sorted(ep.name for ep in dist.entry_points if ep.group == "console_scripts")


def lay_out(prefix: Path, root: Path) -> None:
    index = prefix / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True, exist_ok=True)
    for setup_py in sorted(root.glob("src/*/setup.py")):
        package = setup_py.parent.name
        (index / package).touch()
        share = prefix / "share" / package
        share.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(setup_py.parent / "package.xml", share / "package.xml")
        lib = prefix / "lib" / package
        lib.mkdir(parents=True, exist_ok=True)
        for name in console_scripts(package):
            target = prefix / "bin" / name
            if not target.exists():
                sys.exit(f"console script {target} is missing: is {package} installed in {prefix}?")
            wrapper = lib / name
            wrapper.write_text(WRAPPER.format(package=package, name=name, target=target))
            wrapper.chmod(wrapper.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    config_link = prefix / "share" / "exo_rig" / "config"
    if config_link.is_symlink() or config_link.is_file():
        config_link.unlink()
    elif config_link.is_dir():
        shutil.rmtree(config_link)
    os.symlink(root / "config", config_link)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", type=Path, required=True, help="install prefix (the venv)")
    parser.add_argument("--root", type=Path, required=True, help="workspace root (holds src/ and config/)")
    args = parser.parse_args()
    lay_out(args.prefix.resolve(), args.root.resolve())


if __name__ == "__main__":
    main()
