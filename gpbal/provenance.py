"""Where a result came from: the code's commit, recorded in every ``results.json`` (``code``) and in
``gpbal-reproduce``'s report, so a table can say which commit produced each of its numbers."""

from __future__ import annotations

import datetime as dt
import os
import platform
import subprocess

__all__ = ["code_commit", "cpu_model", "host", "provenance"]


def code_commit() -> str:
    """The short commit of the gpbal being run, ``+dirty`` when tracked files differ from it; ``"unknown"``
    outside a git checkout (an installed wheel, a copied tree)."""
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        sha = subprocess.run(["git", "-C", here, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                             check=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "-C", here, "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True, timeout=10).stdout.strip()
        return sha + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def provenance() -> dict[str, str]:
    """``{"commit": code_commit(), "utc": ISO time now}`` for a result file."""
    return {"commit": code_commit(), "utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")}


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (else ``platform.processor()``)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def host() -> dict:
    """``{"cpu", "cpus", "load_1min"}``: what a wall time was measured on, and how busy it was (other jobs share
    the cores)."""
    return {"cpu": cpu_model(), "cpus": os.cpu_count(),
            "load_1min": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None}
