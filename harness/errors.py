"""Exceptions of the harness. Library code raises these; only :mod:`harness.cli`
turns them into one-line messages and exit codes (see the README's table)."""

from __future__ import annotations

from pathlib import Path


class HarnessError(Exception):
    """Base class: a problem the user can fix, reported in one line."""


class InputError(HarnessError):
    """Bad input: a scene file, a plugin, a command-line value (exit code 2)."""


class SceneError(InputError):
    """A scene file is invalid. The message names the file and the key."""

    def __init__(self, path: str | Path, key: str, reason: str):
        self.path, self.key, self.reason = str(path), key, reason
        super().__init__(f"{self.path}: {key}: {reason}")


class ConfigError(SceneError):
    """A project's configuration (``[tool.sphere-harness]`` in its pyproject.toml) is invalid. The message
    names the file and the key."""


class OutputError(InputError):
    """An output path (``--reports``, ``--json``, ``--junit``, ``-o``) is unusable or a write to it failed
    (exit code 2). The message names the path and the option."""


class ShardError(InputError):
    """``harness merge`` was given shards that are missing, duplicated, foreign or malformed (exit code 2)."""


class StaleShard(ShardError):
    """A shard was run on a scene that has changed since (exit code 3, as a stale reference)."""


class PluginError(InputError):
    """A plugin intersector cannot be loaded or broke its contract."""


class PluginEnded(InputError):
    """A plugin ended its process, tried to end the run or outlived its time limit: it gave no answer, so
    nothing it was asked can be judged (exit code 2, whichever stage asked). Not a :class:`PluginError`: a
    stage that tolerates a broken answer (the stiff stage counts it as wrong rays) does not tolerate this."""


class ClusterError(InputError):
    """The Dask cluster of ``--dask`` cannot do the work: its scheduler cannot be reached, it has no worker,
    a worker cannot run this harness, or its workers died (exit code 2, as an unusable option)."""


class ReferenceStoreError(InputError):
    """A stored reference is missing, unreadable or stale."""

    def __init__(self, path: str | Path, reason: str, fix: str):
        self.path, self.reason, self.fix = str(path), reason, fix
        super().__init__(f"{self.path}: {reason}; {fix}")


class MissingReference(ReferenceStoreError):
    """No stored reference for a scene."""


class StaleReference(ReferenceStoreError):
    """The stored reference was rendered from a different scene content."""


class SourceError(InputError):
    """A scene source in another format (a Mitsuba 3 XML file) cannot be imported: it is malformed, or says
    something a harness scene cannot represent. The message names the file, the line and the element:
    ``scene.xml:12: <shape type="obj">: reason``."""

    def __init__(self, path: str | Path, line: int, element: str, reason: str):
        self.path, self.line, self.element, self.reason = str(path), line, element, reason
        super().__init__(f"{self.path}:{line}: {element}: {reason}")
