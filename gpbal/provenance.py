"""Where a result came from: the code's commit, recorded in every ``results.json`` (``code``) and in
``gpbal-reproduce``'s report, so a table can say which commit produced each of its numbers."""

from __future__ import annotations

import datetime as dt
import os
import subprocess

__all__ = ["code_commit", "provenance"]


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
