"""Run folders of complete checkpoints, so that a killed run resumes from its last one.

A checkpoint is a folder ``<run>/step_<num_timesteps>/`` holding the model zip (networks,
optimiser, return statistics and counters), optionally the replay, and ``checkpoint.json``: the
counters, the caller's metadata, and the size and SHA-256 of each file. Each file is written
atomically and the manifest last, so a checkpoint exists only once all of it is on disk; a kill at
any moment leaves the previous complete checkpoint as the newest one. One writer at a time: a run
holds ``<run>/LOCK`` (process id, host, start time) while it trains, and a second one is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import shutil
import socket
import time
import warnings
from dataclasses import dataclass
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv

from sb3_dreamer.dreamer import DreamerV3
from sb3_dreamer.files import atomic_write, is_partial
from sb3_dreamer.validation import check_int

MANIFEST, MODEL, REPLAY, LOCK = "checkpoint.json", "model.zip", "replay.pt", "LOCK"
PREFIX = "step_"


def _sha256(path: pathlib.Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as file:
        for block in iter(lambda: file.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def _read_manifest(folder: pathlib.Path) -> dict[str, Any] | None:
    """The manifest of ``folder``, or None when it is missing or not one (a save interrupted before
    its last write)."""
    try:
        manifest = json.loads((folder / MANIFEST).read_text())
        if isinstance(manifest["files"], dict) and int(manifest["counters"]["num_timesteps"]) >= 0:
            return manifest
    except (OSError, ValueError, KeyError, TypeError):
        pass
    return None


@dataclass(frozen=True)
class Checkpoint:
    """One complete checkpoint: its folder and its manifest."""

    folder: pathlib.Path
    manifest: dict[str, Any]

    @property
    def num_timesteps(self) -> int:
        return int(self.manifest["counters"]["num_timesteps"])

    @property
    def has_replay(self) -> bool:
        return REPLAY in self.manifest["files"]

    @property
    def metadata(self) -> dict[str, Any]:
        return self.manifest["metadata"]

    def verify(self) -> None:
        """Check every file against the size and SHA-256 the manifest recorded; name the first that differs."""
        for name, entry in self.manifest["files"].items():
            path = self.folder / name
            if not path.is_file() or path.stat().st_size != entry["bytes"] or _sha256(path) != entry["sha256"]:
                raise ValueError(f"checkpoint file '{path}' differs from what {self.folder / MANIFEST} recorded "
                                 "(changed or damaged after it was written)")

    def load(self, env: GymEnv | None = None, cls: type[DreamerV3] = DreamerV3, **kwargs: Any) -> DreamerV3:
        """The model (``cls.load`` with ``kwargs``) with its replay, after checking that the files are
        the ones recorded and that their counters agree with the manifest's."""
        self.verify()
        model = cls.load(self.folder / MODEL, env=env, **kwargs)
        if self.has_replay:
            model.load_replay_buffer(self.folder / REPLAY)
        if model._counters() != self.manifest["counters"]:
            raise ValueError(f"model in {self.folder} is at {model._counters()}, but its manifest records "
                             f"{self.manifest['counters']}")
        return model


class RunFolderLocked(RuntimeError):
    """Another process is writing checkpoints into the run folder."""


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        pass
    return True


class RunFolder:
    """The checkpoints of one run in ``folder``; the newest ``keep`` intact ones are kept."""

    def __init__(self, folder: str | pathlib.Path, keep: int = 2) -> None:
        self.folder = pathlib.Path(folder)
        self.keep = check_int("keep", keep, 1)

    def checkpoints(self) -> list[Checkpoint]:
        """The written checkpoints, oldest first: those with a readable manifest, which a save writes
        last (their files are checked by :meth:`Checkpoint.verify`)."""
        found = []
        for folder in self.folder.glob(f"{PREFIX}*"):
            manifest = _read_manifest(folder)
            if manifest is not None:
                found.append(Checkpoint(folder, manifest))
        return sorted(found, key=lambda c: c.num_timesteps)

    def intact(self) -> list[Checkpoint]:
        """The checkpoints whose every file matches its manifest (size and SHA-256), oldest first;
        each damaged one is skipped with a warning that names it and its first damaged file."""
        kept = []
        for checkpoint in self.checkpoints():
            try:
                checkpoint.verify()
            except ValueError as error:
                warnings.warn(f"skipping checkpoint {checkpoint.folder}: {error}", stacklevel=3)
                continue
            kept.append(checkpoint)
        return kept

    def latest(self) -> Checkpoint | None:
        """The newest intact checkpoint (see :meth:`intact`), or None when there is none: a newer
        damaged one is skipped, with a warning, in favour of the older one that verifies."""
        intact = self.intact()
        return intact[-1] if intact else None

    def acquire(self) -> None:
        """Become the folder's one writer, or raise :class:`RunFolderLocked` naming the process that is.

        The lock file appears whole or not at all (a hard link of a written file). A lock whose
        process is gone (same host, no such process id) is stale: it is removed with a warning.
        A lock this process already holds is kept.
        """
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / LOCK
        me = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.strftime("%Y-%m-%d %H:%M:%S %Z")}
        draft = self.folder / f".{LOCK}.{me['pid']}"
        draft.write_text(json.dumps(me))
        try:
            for _ in range(2):
                try:
                    os.link(draft, path)
                    return
                except FileExistsError:
                    holder = self._holder()
                if holder["pid"] == me["pid"] and holder["host"] == me["host"]:
                    return
                if holder["host"] != me["host"] or _process_alive(holder["pid"]):
                    raise RunFolderLocked(
                        f"run folder {self.folder} is being written by process {holder['pid']} on host "
                        f"{holder['host']}, started {holder['started']}; wait for it, stop it, or choose another "
                        f"folder (if that process is gone, remove {path})")
                warnings.warn(f"removing the stale lock of {self.folder}: process {holder['pid']} on "
                              f"{holder['host']}, started {holder['started']}, is gone", stacklevel=2)
                path.unlink(missing_ok=True)
            raise RunFolderLocked(f"run folder {self.folder}: another process took the lock first")
        finally:
            draft.unlink(missing_ok=True)

    def release(self) -> None:
        """Give up the lock if this process holds it."""
        path = self.folder / LOCK
        if path.exists():
            holder = self._holder()
            if holder["pid"] == os.getpid() and holder["host"] == socket.gethostname():
                path.unlink(missing_ok=True)

    def _holder(self) -> dict[str, Any]:
        """Who holds the lock; an unreadable lock file is described as such, never taken as stale."""
        try:
            holder = json.loads((self.folder / LOCK).read_text())
            return {"pid": int(holder["pid"]), "host": str(holder["host"]), "started": str(holder["started"])}
        except (OSError, ValueError, KeyError, TypeError):
            return {"pid": -1, "host": "(unreadable lock file)", "started": "(unknown)"}

    def save(self, model: DreamerV3, replay: bool = False, metadata: dict[str, Any] | None = None) -> Checkpoint:
        """Write a checkpoint of ``model`` (with its replay when ``replay``), then drop the old ones."""
        folder = self.folder / f"{PREFIX}{model.num_timesteps:012d}"
        folder.mkdir(parents=True, exist_ok=True)
        (folder / MANIFEST).unlink(missing_ok=True)  # leftovers of a killed run at this step
        model.save(folder / MODEL)
        names = [MODEL]
        if replay:
            model.save_replay_buffer(folder / REPLAY)
            names.append(REPLAY)
        manifest = {
            "counters": model._counters(),
            "metadata": dict(metadata or {}),
            "files": {n: {"bytes": (folder / n).stat().st_size, "sha256": _sha256(folder / n)} for n in names},
        }
        with atomic_write(folder / MANIFEST) as file:
            file.write(json.dumps(manifest, indent=1).encode())
        self._prune(folder)
        return Checkpoint(folder, manifest)

    def _prune(self, newest: pathlib.Path) -> None:
        """Remove all but the newest ``keep`` complete checkpoints, every incomplete one older than
        ``newest`` and stray temporary files; a manifest goes first, so nothing half-removed counts."""
        kept = {c.folder for c in self.intact()[-self.keep:]}
        for folder in self.folder.glob(f"{PREFIX}*"):
            if folder in kept or folder.name >= newest.name:
                for path in folder.iterdir():
                    if is_partial(path):
                        path.unlink(missing_ok=True)
                continue
            (folder / MANIFEST).unlink(missing_ok=True)
            shutil.rmtree(folder, ignore_errors=True)


class CheckpointEvery(BaseCallback):
    """Save a checkpoint into ``run`` every ``every`` env steps (``num_timesteps``, all envs and
    ranks together) and when training ends; only rank 0 writes.

    :param replay: also save the replay, so that training resumes on the same data.
    :param metadata: stored in each manifest, e.g. the run's settings, to check on resume.
    """

    def __init__(self, run: RunFolder, every: int, replay: bool = False, metadata: dict[str, Any] | None = None,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        self.run = run
        self.every = check_int("every", every, 1)
        self.replay = replay
        self.metadata = metadata
        self._next = 0
        self._saved_at = -1

    def _init_callback(self) -> None:
        if self.replay and getattr(self.model, "world_size", 1) > 1:
            raise NotImplementedError("replay checkpoints of a data-parallel run would need every rank's shard; "
                                      "checkpoint the model alone (replay=False)")

    def _on_training_start(self) -> None:
        if getattr(self.model, "rank", 0) == 0:
            self.run.acquire()
        self._next = (self.model.num_timesteps // self.every + 1) * self.every
        self._saved_at = self.model.num_timesteps

    def _save(self) -> None:
        self._saved_at = self.model.num_timesteps
        if getattr(self.model, "rank", 0) == 0:
            checkpoint = self.run.save(self.model, self.replay, self.metadata)
            if self.verbose:
                print(f"checkpoint at {checkpoint.num_timesteps} steps -> {checkpoint.folder}")

    def _on_step(self) -> bool:
        if self.model.num_timesteps >= self._next:
            self._next = (self.model.num_timesteps // self.every + 1) * self.every
            self._save()
        return True

    def _on_training_end(self) -> None:
        if self.model.num_timesteps > self._saved_at:
            self._save()
        if getattr(self.model, "rank", 0) == 0:
            self.run.release()
