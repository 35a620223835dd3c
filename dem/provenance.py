"""Where a result came from: engine and physics version, git commit and dirty flag, host, UTC times."""
from __future__ import annotations

import datetime as _dt
import os
import socket
import subprocess
from pathlib import Path


def git_state(path: str | Path | None = None) -> tuple[str, bool]:
    """(commit, dirty) of the git work tree holding ``path`` (default: this package).

    ``dirty`` looks at tracked files only, so that results written into the repository (store parts, run
    folders) do not change the provenance of the runs that follow. Outside a work tree the commit is
    "unknown" and dirty is True: the code cannot be traced.
    """
    path = Path(__file__).resolve().parent if path is None else Path(path)
    cwd = path if path.is_dir() else path.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True,
                                check=True, timeout=30).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd,
                                capture_output=True, text=True, check=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown", True
    return commit, bool(status.strip())


def cpu_name() -> str:
    """The CPU numba compiles the kernels for: "generic" (the baseline x86-64, the engine's default, see
    ``dem/__init__.py``) or what ``NUMBA_CPU_NAME`` names, else LLVM's name for the host's processor (e.g.
    "znver3", "rocketlake"). Code compiled for another instruction set may round differently, and the chaotic
    flow makes of it another realization (book, fidelity chapter)."""
    import numba
    forced = numba.config.CPU_NAME or os.environ.get("NUMBA_CPU_NAME")
    if forced:
        return str(forced)
    try:
        import llvmlite.binding as llvm
        return str(llvm.get_host_cpu_name())
    except (ImportError, RuntimeError, OSError):
        return "unknown"


def host_name() -> str:
    """Host name of this machine with, in brackets, the CPU the kernels are compiled for."""
    return f"{socket.gethostname()} ({cpu_name()})"


def utc_now() -> str:
    """Current UTC time, ISO 8601."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance() -> dict:
    """Engine version, physics version, git commit and dirty flag, host."""
    from . import PHYSICS_VERSION, __version__
    commit, dirty = git_state()
    return {"engine_version": __version__, "physics_version": PHYSICS_VERSION, "git_commit": commit,
            "git_dirty": dirty, "host": host_name()}
