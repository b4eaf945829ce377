"""The bench's public datasets, read where the user fetched them: a checkout, or a git directory
(``git --git-dir GITDIR show HEAD:path``, as the search tool's fetch leaves it). Nothing is copied
into this repository."""

from __future__ import annotations

import subprocess
from pathlib import Path


def read_dataset_file(source: str, path: str, *also: str) -> bytes | None:
    """The file ``path`` of a dataset at ``source``: ``source/path`` (or ``source/a`` for each of
    ``also``) in a checkout, else ``path`` at HEAD of the git directory ``source``. None when
    neither has it (a path listed in the repository whose file is absent)."""
    root = Path(source)
    for rel in (path, *also):
        p = root / rel
        if p.is_file():
            return p.read_bytes()
    r = subprocess.run(["git", "--git-dir", source, "show", f"HEAD:{path}"], capture_output=True, check=False)
    return r.stdout if r.returncode == 0 and r.stdout else None
