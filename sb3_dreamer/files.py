"""Crash-safe files: every save goes to a temporary file in the target's folder, is flushed and
fsynced, and then renamed over the target, so a kill at any moment leaves either the old file or
the new one, never half of one. Loads check a file's structure first and name what is wrong."""

from __future__ import annotations

import contextlib
import io
import json
import os
import pathlib
import uuid
import zipfile
from collections.abc import Iterator
from typing import BinaryIO

import torch

#: Prefix and suffix of the temporary files :func:`atomic_write` leaves behind when killed.
TEMP_PREFIX, TEMP_SUFFIX = ".", ".partial"

#: Data keys every DreamerV3 model zip holds and no other SB3 algorithm's does.
DREAMER_KEYS = ("size", "train_ratio", "batch_length", "dreamer_config")


def _fsync_folder(folder: pathlib.Path) -> None:
    """Make a rename in ``folder`` durable (a no-op where folders cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_write(path: str | pathlib.Path) -> Iterator[BinaryIO]:
    """A binary file that replaces ``path`` only once it is completely written and on disk.

    Missing parent folders are created. On an error the temporary file is removed and ``path``
    keeps its old content; after a kill only a hidden ``.<name>.*.partial`` file is left.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temp = path.parent / f"{TEMP_PREFIX}{path.name}.{uuid.uuid4().hex[:12]}{TEMP_SUFFIX}"
    fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # the umask applies, as to open()
    try:
        with os.fdopen(fd, "wb") as file:
            yield file
            file.flush()
            os.fsync(file.fileno())
        os.replace(temp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(temp)
        raise
    _fsync_folder(path.parent)


def is_partial(path: pathlib.Path) -> bool:
    """Whether ``path`` is a temporary file of an :func:`atomic_write` that never finished."""
    return path.name.startswith(TEMP_PREFIX) and path.name.endswith(TEMP_SUFFIX)


def zip_path(path: str | pathlib.Path) -> pathlib.Path:
    """Where SB3 writes a model saved to ``path``: ``.zip`` is appended when it has no suffix."""
    path = pathlib.Path(path)
    return path.with_name(f"{path.name}.zip") if path.suffix == "" else path


def check_model_file(path: str | pathlib.Path | io.BufferedIOBase) -> None:
    """Refuse a model file that is truncated, not a zip, or saved by another algorithm, naming it.

    Reads only the zip's directory and its small ``data`` entry; a file-like is rewound.
    """
    if not isinstance(path, (str, pathlib.Path)):
        start = path.tell()
        try:
            _check_archive(path, repr(path))
        finally:
            path.seek(start)
        return
    path = pathlib.Path(path)
    if not path.exists() and zip_path(path).exists():
        path = zip_path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no model file at '{path}'")
    with path.open("rb") as file:
        _check_archive(file, f"'{path}'")


def _check_archive(file: BinaryIO, name: str) -> None:
    try:
        with zipfile.ZipFile(file) as archive:
            names = set(archive.namelist())
            missing = sorted({"data", "policy.pth", "policy.optimizer.pth"} - names)
            if missing:
                raise ValueError(f"model file {name} is incomplete: it lacks {missing}")
            data = json.loads(archive.read("data"))
    except zipfile.BadZipFile as error:
        raise ValueError(f"model file {name} is truncated or not a zip archive ({error}); it was not "
                         "written by DreamerV3.save, or the write was interrupted") from error
    lacking = [key for key in DREAMER_KEYS if key not in data]
    if lacking:
        policy = data.get("policy_class")
        module = policy.get("__module__", "unknown") if isinstance(policy, dict) else "unknown"
        raise ValueError(f"model file {name} is not a DreamerV3 checkpoint: its data lacks {lacking} "
                         f"(its policy class comes from {module!r}); load it with the algorithm that saved it")


def load_torch_file(path: str | pathlib.Path | io.BufferedIOBase, what: str) -> object:
    """``torch.load`` of plain data (``weights_only``) on the CPU; a truncated or foreign file is
    a ``ValueError`` that names it."""
    name = f"'{path}'" if isinstance(path, (str, pathlib.Path)) else repr(path)
    if isinstance(path, (str, pathlib.Path)) and not pathlib.Path(path).is_file():
        raise FileNotFoundError(f"no {what} at {name}")
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch reports truncation and foreign pickles with many types
        raise ValueError(f"{what} {name} is truncated or not a file saved by sb3_dreamer "
                         f"({type(error).__name__}: {str(error).splitlines()[0][:200]})") from error
