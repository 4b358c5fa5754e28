"""Where a bag's files are, and the one error every bag reader raises.

A path ending in ``.mcap`` is one file; any other path ``P`` is a rosbag2
directory ``P/`` holding ``P/<basename>_0.mcap`` (``_1.mcap`` ... when split) and
``P/metadata.yaml``.
"""
from __future__ import annotations

import errno
import re
from dataclasses import dataclass
from pathlib import Path


class BagError(Exception):
    """The path is not a readable bag (one-line message, no traceback needed)."""


class BagWriteError(BagError):
    """Writing a bag's file failed (disk full, I/O error, file too large): ``path``, the
    OS error; what the file held before the failed write stays readable."""

    def __init__(self, path: Path, error: OSError):
        self.path = path
        self.error = error
        code = errno.errorcode.get(error.errno, error.errno)
        super().__init__(f"{path}: {error.strerror or error} ({code})")


@dataclass(frozen=True)
class BagLayout:
    """Where a bag's files are: one ``.mcap`` file, or a rosbag2 directory whose files are
    ``<directory name>_0.mcap``, ``_1.mcap`` ... (rosbag2's names, one per split)."""
    root: Path                 # the .mcap file or the directory
    mcap: Path                 # the (first) .mcap file
    metadata_yaml: Path | None # rosbag2 directory only

    @property
    def is_directory(self) -> bool:
        return self.metadata_yaml is not None

    def file(self, index: int) -> Path:
        """The ``index``-th file (0: :attr:`mcap`; a directory's only)."""
        if index == 0:
            return self.mcap
        if not self.is_directory:
            raise ValueError(f"{self.root}: a .mcap bag is one file; splitting needs a "
                             f"rosbag2 directory (a path without .mcap)")
        return self.root / f"{self.root.resolve().name}_{index}.mcap"


def layout_for_writing(path: str | Path) -> BagLayout:
    path = Path(path)
    if path.suffix == ".mcap":
        return BagLayout(path, path, None)
    name = path.resolve().name
    return BagLayout(path, path / f"{name}_0.mcap", path / "metadata.yaml")


def prepare(layout: BagLayout, overwrite: bool) -> None:
    """Create the bag's directory; BagError if the bag exists and ``overwrite`` is false
    (a recorded bag is never replaced by accident)."""
    if layout.is_directory:
        root = layout.root
        if root.exists() and (not root.is_dir() or any(root.iterdir())):
            if not overwrite:
                raise BagError(f"{root}: already exists (choose another bag name)")
            for f in [*root.glob(f"{root.resolve().name}_*.mcap"), layout.metadata_yaml]:
                if f.exists():
                    f.unlink()
        root.mkdir(parents=True, exist_ok=True)
    else:
        if layout.mcap.exists() and not overwrite:
            raise BagError(f"{layout.mcap}: already exists (choose another bag name)")
        layout.mcap.parent.mkdir(parents=True, exist_ok=True)


def bag_files(path: str | Path) -> list[Path]:
    """The MCAP files of a bag: the file itself, or a rosbag2 directory's files in order."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        return [path]
    files: list[Path] = []
    meta = path / "metadata.yaml"
    if meta.is_file():
        import yaml
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / Path(p).name for p in info.get("relative_file_paths", [])]
            files = [f for f in files if f.is_file()]
        except Exception:   # a broken metadata.yaml: fall back to the files present
            files = []
    if not files:
        files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise BagError(f"{path}: not a bag (no .mcap file in the directory)")
    return files


def _split_index(p: Path):
    m = re.search(r"_(\d+)\.mcap$", p.name)
    return (int(m.group(1)) if m else -1, p.name)
