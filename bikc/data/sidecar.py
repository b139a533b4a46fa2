"""The keypose label sidecar of a dataset folder: ``<folder>/keyposes/<name>.json`` (written by
:func:`bikc.keyposes.label.label_dataset`, read by the data module, the tools and the reports)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bikc.data.shards import DataError, read_manifest

SIDECAR_VERSION = 1


def sidecar_path(folder: str | Path, name: str) -> Path:
    return Path(folder) / "keyposes" / f"{name}.json"


def read_sidecar(folder: str | Path, name: str, check_dataset: bool = False) -> dict[str, Any]:
    """A sidecar's contents. ``check_dataset``: also require that it labels the dataset as it is now (the
    manifest's shard checksums), not an earlier recording in the same folder."""
    path = sidecar_path(folder, name)
    if not path.is_file():
        have = sorted(p.stem for p in path.parent.glob("*.json")) if path.parent.is_dir() else []
        raise DataError(f"no keypose labels '{name}' for {folder} (have: {have or 'none'}); run tools/label_keyposes.py")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DataError(f"keypose labels {path} are truncated or not JSON ({err}); relabel: tools/label_keyposes.py "
                        f"(fit.py relabels by itself)") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("episodes"), dict):
        raise DataError(f"keypose labels {path} have no 'episodes' table; relabel with tools/label_keyposes.py")
    if check_dataset:
        shards = [r.get("sha256") for r in read_manifest(folder).get("shards", [])]
        if (doc.get("dataset") or {}).get("shards") != shards:
            raise DataError(f"keypose labels {path} were made for another recording of {folder} (the shard checksums "
                            f"differ: the demonstrations were re-recorded after labelling); relabel with "
                            f"tools/label_keyposes.py (fit.py relabels by itself)")
    return doc
