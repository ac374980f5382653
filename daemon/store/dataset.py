"""The dataset folder (DESIGN.md, "Dataset format"): write it atomically, read it with checks.

A dataset is a folder holding ``manifest.json`` and ``data.npz``:

- ``data.npz``: ``inputs`` float64 (n_conditions, n_steps, 2), ``outputs`` float64
  (n_conditions, n_steps, 4), ``time`` float64 (n_steps,), in SI units
  (:mod:`substructures.features` names and orders the features).
- ``manifest.json``: ``format`` = ``"rths-dataset"``, ``format_version`` = 1, ``features``,
  ``units``, ``dt`` (s), ``n_steps``, ``n_conditions``, ``conditions`` (one object per condition,
  with at least ``index`` and ``split``), ``split`` (sorted condition indices per split name:
  ``train``, ``validation``, ``test``), ``config``, ``code_version``, ``content_hash`` and any
  extra keys the builder adds.

``content_hash`` is ``"sha256:<hex>"`` over, in this order, the arrays ``inputs``, ``outputs``,
``time``, ``split/train``, ``split/validation``, ``split/test``; each contributes its name
(UTF-8), its shape (little-endian int64 per dimension) and its C-order little-endian bytes
(float64 for the data, int64 for the split indices). So a dataset's hash changes when a value,
a shape or the split changes, and nothing else (the manifest's descriptive fields do not enter).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from daemon import __version__
from daemon.errors import InputError
from daemon.store.manifest import read_json_object
from substructures.features import FEATURE_UNITS, INPUT_FEATURES, OUTPUT_FEATURES, feature_layout

__all__ = [
    "DATASET_FORMAT",
    "DATASET_FORMAT_VERSION",
    "SPLITS",
    "Dataset",
    "content_hash",
    "dataset_fingerprint",
    "fingerprint_deviation",
    "read_dataset",
    "read_manifest",
    "write_dataset",
]

DATASET_FORMAT = "rths-dataset"
DATASET_FORMAT_VERSION = 1
SPLITS: tuple[str, ...] = ("train", "validation", "test")
MANIFEST = "manifest.json"
DATA = "data.npz"


@dataclass(frozen=True)
class Dataset:
    """A dataset read from its folder (arrays in SI units, float64).

    Attributes
    ----------
    path : Path
        The folder it was read from.
    manifest : dict
        The parsed ``manifest.json``.
    inputs : ndarray, shape (n_conditions, n_steps, 2)
        ``[F_ss(k−1) (N), r(k) (m)]`` per step.
    outputs : ndarray, shape (n_conditions, n_steps, 4)
        ``[u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)]`` per step.
    time : ndarray, shape (n_steps,)
        t_k (s).
    split : dict of str to ndarray of int
        Condition indices of each split.
    """

    path: Path
    manifest: dict[str, Any]
    inputs: np.ndarray
    outputs: np.ndarray
    time: np.ndarray
    split: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def dt(self) -> float:
        """Sample step (s)."""
        return float(self.manifest["dt"])

    @property
    def content_hash(self) -> str:
        """``"sha256:<hex>"`` of the arrays (module docstring)."""
        return str(self.manifest["content_hash"])

    @property
    def n_conditions(self) -> int:
        return int(self.inputs.shape[0])

    @property
    def n_steps(self) -> int:
        return int(self.inputs.shape[1])

    def subset(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(inputs, outputs)`` of one split, condition order as in :attr:`split`."""
        if name not in self.split:
            raise InputError(f"dataset {self.path} has no split {name!r} (has {list(self.split)})")
        idx = self.split[name]
        return self.inputs[idx], self.outputs[idx]

    def condition(self, index: int) -> dict[str, Any]:
        """The manifest's description of condition ``index``."""
        return dict(self.manifest["conditions"][index])


def content_hash(
    inputs: np.ndarray, outputs: np.ndarray, time: np.ndarray, split: Mapping[str, Sequence[int]]
) -> str:
    """The dataset's content hash (module docstring): ``"sha256:<hex>"``."""
    h = hashlib.sha256()
    parts: list[tuple[str, np.ndarray]] = [
        ("inputs", np.ascontiguousarray(inputs, dtype="<f8")),
        ("outputs", np.ascontiguousarray(outputs, dtype="<f8")),
        ("time", np.ascontiguousarray(time, dtype="<f8")),
    ]
    parts += [
        (f"split/{s}", np.ascontiguousarray(np.asarray(split.get(s, []), dtype="<i8")))
        for s in SPLITS
    ]
    for name, arr in parts:
        h.update(name.encode())
        h.update(np.asarray(arr.shape, dtype="<i8").tobytes())
        h.update(arr.tobytes(order="C"))
    return "sha256:" + h.hexdigest()


def dataset_fingerprint(manifest: Mapping[str, Any]) -> list[list[float]]:
    """Per condition, the peak |y| of each output (SI units), from a manifest's conditions.

    The content hash changes with the last bit of any value, and the same code on another CPU
    (another BLAS kernel, another summation order) can differ there; these peaks tell such a
    rebuild (relative differences near 1e-9) from one with other physics
    (:func:`fingerprint_deviation`).
    """
    out = []
    for c in manifest.get("conditions", []):
        peak = c.get("peak") or {}
        out.append([float(peak[name]) for name in sorted(peak)])
    return out


def fingerprint_deviation(a: Sequence[Sequence[float]], b: Sequence[Sequence[float]]) -> float:
    """Largest relative difference between two :func:`dataset_fingerprint` (inf if unlike)."""
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.size == 0:
        return float("inf")
    scale = np.maximum(np.abs(x), np.abs(y))
    rel = np.abs(x - y) / np.where(scale > 0, scale, 1.0)
    return float(rel.max())


# --------------------------------------------------------------------------- validation


def _first_nonfinite(
    arr: np.ndarray, names: Sequence[str], what: str, time: np.ndarray | None, split_of: dict
) -> str | None:
    """A message naming the first NaN/inf of ``arr`` (n, T, F), or ``None``."""
    bad = ~np.isfinite(arr)
    if not bad.any():
        return None
    i, k, f = (int(v) for v in np.argwhere(bad)[0])
    n_bad = int(bad[i].sum())
    t = f" (t = {time[k]:.4f} s)" if time is not None and k < len(time) else ""
    value = "NaN" if math.isnan(arr[i, k, f]) else str(arr[i, k, f])
    where = f", split {split_of[i]}" if i in split_of else ""
    return (
        f"sample {i}{where}: {what}[{names[f]}] is {value} at step {k}{t}; "
        f"{n_bad} non-finite value(s) in this sample"
    )


def _check_split(split: Mapping[str, Sequence[int]], n: int, source: str) -> dict[str, np.ndarray]:
    unknown = set(split) - set(SPLITS)
    if unknown:
        raise InputError(f"{source}: unknown split name(s) {sorted(unknown)}; expected {SPLITS}")
    out: dict[str, np.ndarray] = {}
    seen: dict[int, str] = {}
    for s in SPLITS:
        try:
            idx = np.asarray(split.get(s, []), dtype=np.int64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(f"{source}: split {s!r} is not a list of integers") from None
        for i in idx.tolist():
            if not 0 <= i < n:
                raise InputError(f"{source}: split {s!r} names condition {i}, outside 0..{n - 1}")
            if i in seen:
                raise InputError(f"{source}: condition {i} is in both {seen[i]!r} and {s!r}")
            seen[i] = s
        out[s] = np.sort(idx)
    return out


def _check_arrays(
    inputs: np.ndarray, outputs: np.ndarray, time: np.ndarray, source: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n_in, n_out = len(INPUT_FEATURES), len(OUTPUT_FEATURES)
    inputs = np.asarray(inputs)
    outputs = np.asarray(outputs)
    time = np.asarray(time)
    if inputs.ndim != 3 or inputs.shape[2] != n_in:
        raise InputError(
            f"{source}: inputs has shape {inputs.shape}; expected (n_conditions, n_steps, {n_in})"
            f" for features {list(INPUT_FEATURES)}"
        )
    if outputs.ndim != 3 or outputs.shape[2] != n_out:
        raise InputError(
            f"{source}: outputs has shape {outputs.shape}; expected "
            f"(n_conditions, n_steps, {n_out}) for features {list(OUTPUT_FEATURES)}"
        )
    if outputs.shape[:2] != inputs.shape[:2]:
        raise InputError(
            f"{source}: inputs {inputs.shape} and outputs {outputs.shape} differ in "
            "conditions or steps"
        )
    if time.shape != (inputs.shape[1],):
        raise InputError(f"{source}: time has shape {time.shape}; expected ({inputs.shape[1]},)")
    if inputs.shape[0] < 1 or inputs.shape[1] < 2:
        raise InputError(f"{source}: needs at least 1 condition and 2 steps, got {inputs.shape}")
    for name, arr in (("inputs", inputs), ("outputs", outputs), ("time", time)):
        if not np.issubdtype(arr.dtype, np.floating):
            raise InputError(f"{source}: {name} has dtype {arr.dtype}; expected float64")
    return (
        inputs.astype(np.float64, copy=False),
        outputs.astype(np.float64, copy=False),
        time.astype(np.float64, copy=False),
    )


def _check_finite(
    inputs: np.ndarray, outputs: np.ndarray, time: np.ndarray, split: dict, source: str
) -> None:
    split_of = {int(i): s for s, idx in split.items() for i in idx}
    if not np.isfinite(time).all():
        k = int(np.argwhere(~np.isfinite(time))[0][0])
        raise InputError(f"{source}: time is not finite at step {k}")
    for arr, names, what in (
        (inputs, INPUT_FEATURES, "inputs"),
        (outputs, OUTPUT_FEATURES, "outputs"),
    ):
        msg = _first_nonfinite(arr, names, what, time, split_of)
        if msg:
            raise InputError(f"{source}: {msg}")


def _uniform_dt(time: np.ndarray, source: str) -> float:
    steps = np.diff(time)
    dt = float(steps.mean())
    if dt <= 0 or np.max(np.abs(steps - dt)) > 1e-6 * dt + 1e-12:
        raise InputError(f"{source}: time is not uniformly spaced and increasing")
    return dt


# --------------------------------------------------------------------------- writing


def _json_default(obj: object) -> object:
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def _existing_hash(path: Path) -> str | None:
    try:
        return str(json.loads((path / MANIFEST).read_text(encoding="utf-8"))["content_hash"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def write_dataset(
    path: str | Path,
    inputs: np.ndarray,
    outputs: np.ndarray,
    time: np.ndarray,
    conditions: Sequence[Mapping[str, Any]],
    split: Mapping[str, Sequence[int]],
    config: Mapping[str, Any] | None = None,
    extra_manifest: Mapping[str, Any] | None = None,
    *,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write a dataset folder atomically and return its manifest.

    The folder is first written beside ``path`` under a temporary name and then renamed, so a
    reader never sees it half-written and an interrupted write leaves nothing at ``path``.

    Parameters
    ----------
    path : str or Path
        The dataset folder. It may be absent or empty. If it already holds a dataset with the
        same content hash, nothing is written and that dataset's manifest is returned.
    inputs : ndarray, shape (n_conditions, n_steps, 2)
        ``[F_ss(k−1) (N), r(k) (m)]``.
    outputs : ndarray, shape (n_conditions, n_steps, 4)
        ``[u_ss (m), a_body (m/s²), v_body (m/s), v_bogie (m/s)]``.
    time : ndarray, shape (n_steps,)
        t_k (s), uniformly spaced; ``dt`` is taken from it.
    conditions : sequence of mappings
        One JSON-serialisable description per condition (temperature, damper law, irregularity
        seed, ...). ``index`` is set to the position and ``split`` to the split holding it.
    split : mapping of str to sequence of int
        Condition indices per split, keys among ``train``, ``validation``, ``test``; disjoint.
    config : mapping, optional
        The configuration used (JSON-serialisable), stored as ``config``.
    extra_manifest : mapping, optional
        More manifest keys (e.g. ``code_version``, timings); they may not replace the keys
        this function owns.
    overwrite : bool
        Replace a folder that holds a *different* dataset (otherwise an error).

    Returns
    -------
    dict
        The manifest as written (or as found, for an identical dataset).

    Raises
    ------
    InputError
        Bad shapes, non-finite values, a bad split, or ``path`` holds something else.
    """
    dest = Path(path)
    source = f"dataset {dest}"
    inputs, outputs, time = _check_arrays(inputs, outputs, time, source)
    n, n_steps = inputs.shape[:2]
    split_arr = _check_split(split, n, source)
    _check_finite(inputs, outputs, time, split_arr, source)
    dt = _uniform_dt(time, source)
    if len(conditions) != n:
        raise InputError(f"{source}: {len(conditions)} condition descriptions for {n} conditions")
    chash = content_hash(inputs, outputs, time, split_arr)

    if dest.exists():
        if not dest.is_dir():
            raise InputError(f"{source}: exists and is not a folder")
        if any(dest.iterdir()):
            found = _existing_hash(dest)
            if found == chash and (dest / DATA).is_file():
                return read_manifest(dest)
            if not overwrite:
                what = f"a different dataset ({found})" if found else "other files"
                raise InputError(
                    f"{source}: the folder holds {what}; choose another folder or remove it"
                )

    split_of = {int(i): s for s, idx in split_arr.items() for i in idx}
    conds: list[dict[str, Any]] = []
    for i, c in enumerate(conditions):
        d = dict(c)
        d["index"] = i
        d["split"] = split_of.get(i)
        conds.append(d)

    manifest: dict[str, Any] = {
        "format": DATASET_FORMAT,
        "format_version": DATASET_FORMAT_VERSION,
        "features": feature_layout(),
        "units": {**dict(FEATURE_UNITS), "time": "s", "dt": "s"},
        "dt": dt,
        "n_steps": int(n_steps),
        "n_conditions": int(n),
        "conditions": conds,
        "split": {s: split_arr[s].tolist() for s in SPLITS},
        "config": dict(config or {}),
        "code_version": __version__,
        "content_hash": chash,
    }
    for key, value in (extra_manifest or {}).items():
        if key in manifest and key != "code_version":
            raise InputError(f"{source}: extra_manifest may not set the reserved key {key!r}")
        manifest[key] = value
    try:
        text = json.dumps(manifest, indent=2, default=_json_default, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: manifest is not JSON-serialisable: {exc}") from None

    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", suffix=".tmp", dir=dest.parent))
    old: Path | None = None
    try:
        np.savez(tmp / DATA, inputs=inputs, outputs=outputs, time=time)
        (tmp / MANIFEST).write_text(text + "\n", encoding="utf-8")
        if dest.exists() and any(dest.iterdir()):  # overwrite=True: move the old one aside
            old = dest.with_name(f".{dest.name}.old-{os.getpid()}")
            os.replace(dest, old)
        elif dest.exists():
            dest.rmdir()
        os.replace(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and not dest.exists():
            os.replace(old, dest)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    return manifest


# --------------------------------------------------------------------------- reading


def read_manifest(path: str | Path) -> dict[str, Any]:
    """Read and check a dataset's ``manifest.json`` (format, version, feature layout).

    Raises
    ------
    InputError
        Not a folder, no manifest, not JSON, another format, version or feature layout.
    """
    folder = Path(path)
    source = f"dataset {folder}"
    if not folder.is_dir():
        raise InputError(f"{source}: no such folder")
    manifest = read_json_object(folder / MANIFEST, source, f"not a dataset folder (no {MANIFEST})")
    if manifest.get("format") != DATASET_FORMAT:
        raise InputError(
            f"{source}: {MANIFEST} has format {manifest.get('format')!r}; "
            f"expected {DATASET_FORMAT!r}"
        )
    version = manifest.get("format_version")
    if version != DATASET_FORMAT_VERSION:
        raise InputError(
            f"{source}: dataset format version {version!r}; this rths reads version "
            f"{DATASET_FORMAT_VERSION}"
        )
    if manifest.get("features") != feature_layout():
        raise InputError(
            f"{source}: feature layout {manifest.get('features')!r}; rths needs "
            f"{feature_layout()!r}"
        )
    for key in ("dt", "n_steps", "n_conditions", "conditions", "split", "content_hash"):
        if key not in manifest:
            raise InputError(f"{source}: {MANIFEST} lacks the key {key!r}")
    return manifest


_ARRAYS = ("inputs", "outputs", "time")


def _load_arrays(dpath: Path, source: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``inputs``, ``outputs``, ``time`` of ``data.npz``; any damage is an :class:`InputError`.

    A truncated file is not a zip archive; a flipped byte fails the CRC of its member, its
    deflate stream or its ``.npy`` header; an object array would need a pickle, which is never
    loaded. Whatever the parser raises is the file's fault: it is reported with the file and
    the reason, never as a traceback.
    """
    if not dpath.is_file():
        raise InputError(f"{source}: {DATA} is missing")
    damaged = f"{source}: {dpath} cannot be read"
    redo = "the file is damaged: rebuild the dataset or copy it again"
    if not zipfile.is_zipfile(dpath):
        size = dpath.stat().st_size
        raise InputError(
            f"{damaged}: not an .npz (zip) archive, or cut short ({size} bytes); {redo}"
        )
    arrays: list[np.ndarray] = []
    key = None
    try:
        with np.load(dpath, allow_pickle=False) as npz:
            missing = [k for k in _ARRAYS if k not in npz.files]
            if missing:
                raise InputError(
                    f"{damaged}: it lacks the array(s) {missing} (holds {sorted(npz.files)})"
                )
            for key in _ARRAYS:
                arrays.append(npz[key])
    except InputError:
        raise
    except Exception as exc:  # zipfile.BadZipFile (CRC), zlib.error, ValueError (header), ...
        what = f"array {key!r}: " if key is not None else ""
        if isinstance(exc, ValueError) and "pickle" in str(exc):
            raise InputError(
                f"{damaged}: {what}holds pickled (object) data; rths loads float64 arrays only "
                "and never unpickles"
            ) from None
        raise InputError(f"{damaged}: {what}{type(exc).__name__}: {exc}; {redo}") from None
    inputs, outputs, time = arrays
    return inputs, outputs, time


def read_dataset(path: str | Path, *, verify_hash: bool = True) -> Dataset:
    """Read a dataset folder, checking everything that can be checked.

    Parameters
    ----------
    path : str or Path
        The dataset folder.
    verify_hash : bool
        Recompute the content hash and compare it with the manifest's.

    Raises
    ------
    InputError
        Missing file, other format/version/feature layout, shapes that disagree with the
        manifest, a NaN or inf in a sample (named by condition, feature, step and time), a bad
        split, or a content hash that does not match.
    """
    folder = Path(path)
    source = f"dataset {folder}"
    manifest = read_manifest(folder)
    inputs, outputs, time = _load_arrays(folder / DATA, source)
    inputs, outputs, time = _check_arrays(inputs, outputs, time, source)
    if (inputs.shape[0], inputs.shape[1]) != (manifest["n_conditions"], manifest["n_steps"]):
        raise InputError(
            f"{source}: {DATA} holds {inputs.shape[0]} conditions × {inputs.shape[1]} steps; "
            f"the manifest says {manifest['n_conditions']} × {manifest['n_steps']}"
        )
    if not isinstance(manifest["split"], dict):
        raise InputError(f"{source}: manifest 'split' is not an object")
    split = _check_split(manifest["split"], inputs.shape[0], source)
    _check_finite(inputs, outputs, time, split, source)
    if verify_hash:
        actual = content_hash(inputs, outputs, time, split)
        if actual != manifest["content_hash"]:
            raise InputError(
                f"{source}: content hash mismatch: manifest {manifest['content_hash']}, data "
                f"{actual} (the data or the split changed after writing)"
            )
    dt = _uniform_dt(time, source)
    if abs(dt - float(manifest["dt"])) > 1e-9 * max(dt, 1.0):
        raise InputError(f"{source}: manifest dt {manifest['dt']} s, time step {dt} s")
    return Dataset(folder, manifest, inputs, outputs, time, split)
