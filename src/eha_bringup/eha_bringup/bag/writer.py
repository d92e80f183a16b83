"""rosbags' rosbag2 Writer as the recorder uses it: MCAP storage, metadata version 9, incremental flush.

ROS-free. rosbags' MCAP storage keeps the open chunk in memory until it exceeds 1 MiB and writes the
summary only on close. `flush()` closes the open chunk (it carries the Schema and Channel records of
topics added since the last chunk) and hands the file buffer to the OS, so the file on disk is always
a valid MCAP data section that `bag_recovery.recover` can rebuild after a SIGKILL.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from eha_bringup.errors import BagExistsError

STORAGE_VERSION: Literal[9] = 9  # rosbag2 metadata version Jazzy writes


def open_writer(path: str | Path) -> Any:
    """An opened rosbags Writer for a new bag directory; BagExistsError if `path` exists."""
    from rosbags.rosbag2 import StoragePlugin, Writer, WriterError

    path = Path(path)
    if path.exists():
        raise BagExistsError(
            f"output bag directory '{path}' exists already; choose another name with -o "
            "(a recorded bag is never overwritten)"
        )
    writer = Writer(path, version=STORAGE_VERSION, storage_plugin=StoragePlugin.MCAP)
    try:
        writer.open()
    except WriterError as exc:
        raise BagExistsError(f"cannot create bag '{path}': {exc}") from exc
    return writer


def flush(writer: Any) -> bool:
    """Write the open chunk of an MCAP-storage Writer to the OS; False when there was nothing to do."""
    from rosbags.rosbag2.storage_mcap import McapWriter

    storage = writer.storage
    if not isinstance(storage, McapWriter):
        return False  # closed (or another storage plugin)
    wrote = False
    if storage.chunk.msgs:
        storage.close_chunk()
        wrote = True
    storage.bio.flush()
    return wrote


CUSTOM_DATA_SIDECAR = "custom_data.yaml"  # written next to the MCAP when recording starts


def write_custom_data_sidecar(bag: Path, data: dict[str, str]) -> Path:
    """Write the bag's custom_data to `<bag>/custom_data.yaml` now (metadata.yaml only exists after close)."""
    import yaml

    path = Path(bag) / CUSTOM_DATA_SIDECAR
    path.write_text(yaml.safe_dump(dict(data), sort_keys=True))
    return path


def read_custom_data_sidecar(bag: Path) -> dict[str, str]:
    """The sidecar's custom_data ({} when there is none or it is unreadable)."""
    import yaml

    path = Path(bag) / CUSTOM_DATA_SIDECAR
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return {str(k): str(v) for k, v in doc.items()} if isinstance(doc, dict) else {}
