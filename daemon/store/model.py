"""The model artifact folder (DESIGN.md, "Model artifact"): save it, load it with checks.

A model is a folder holding

- ``weights.safetensors``: the network's float32 tensors, named as
  :meth:`~substructures.lstm.architecture.LstmArchitecture.tensor_shapes` says;
- ``model.json``: ``format`` = ``"rths-lstm-model"``, ``format_version`` = 1, ``features``
  (the feature layout), ``units``, ``dt`` (s, the step the model was trained at),
  ``architecture``, ``normalisation`` (training-split means and stds, SI units), ``training``
  (hyper-parameters, history, stop reason), ``dataset`` (content hash and split sizes of the
  dataset trained on), ``metrics``, ``weights`` (file name and its sha256), ``code_version``.

:func:`load_model` checks every part and names exactly what is wrong. Loading needs NumPy and
safetensors only; torch is imported only for :meth:`ModelArtifact.network`.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from daemon import __version__
from daemon.errors import InputError
from daemon.store.manifest import read_json_object
from substructures.features import FEATURE_UNITS, feature_layout
from substructures.lstm.architecture import LstmArchitecture
from substructures.lstm.normalisation import Normalisation

if TYPE_CHECKING:
    from substructures.lstm.network import LstmNet
    from substructures.lstm.predictor import StatefulPredictor

__all__ = [
    "BUNDLED_MODELS",
    "BUNDLED_PREFIX",
    "MODEL_FORMAT",
    "MODEL_FORMAT_VERSION",
    "TRAINED_PHYSICS",
    "ModelArtifact",
    "bundled_model_path",
    "bundled_models_text",
    "default_model_path",
    "load_model",
    "model_name",
    "resolve_model_path",
    "save_model",
    "trained_physics_fields",
    "trained_physics_mismatch",
]

MODEL_FORMAT = "rths-lstm-model"
MODEL_FORMAT_VERSION = 1
WEIGHTS = "weights.safetensors"
MODEL_JSON = "model.json"


BUNDLED_PREFIX = "bundled:"
"""``numerical.model = "bundled:NAME"`` (or ``--model bundled:NAME``) names a bundled model."""

BUNDLED_MODELS: dict[str, tuple[str, float]] = {
    "500hz": ("model", 0.002),
    "1khz": ("model-1khz", 0.001),
    "2khz": ("model-2khz", 0.0005),
}
"""The models shipped in ``daemon/data/``: name → (folder, the dt (s) it was trained at). Each
is trained on the default 135-condition dataset's crossings sampled at its dt (README, "The
bundled LSTM models")."""


def bundled_model_path(name: str) -> Path:
    """The folder of the bundled model ``name`` (a key of :data:`BUNDLED_MODELS`).

    Raises
    ------
    InputError
        No bundled model has that name (the names are listed).
    """
    if name not in BUNDLED_MODELS:
        known = ", ".join(f"{BUNDLED_PREFIX}{n}" for n in BUNDLED_MODELS)
        raise InputError(f"no bundled model {BUNDLED_PREFIX}{name}; the bundled models: {known}")
    return Path(__file__).resolve().parents[1] / "data" / BUNDLED_MODELS[name][0]


def default_model_path() -> Path:
    """The bundled default model, ``daemon/data/model/`` (500 Hz, ``bundled:500hz``)."""
    return bundled_model_path("500hz")


def resolve_model_path(model: str | Path | None, dt: float | None = None) -> Path:
    """The model folder a ``numerical.model`` value names.

    Parameters
    ----------
    model
        A folder; ``"bundled:NAME"`` for a bundled model; None for the bundled model trained at
        ``dt`` (``bundled:500hz`` when ``dt`` is None or no bundled model has that step, which
        the loop's dt check then refuses, naming both steps).
    dt
        The loop's step (s).

    Raises
    ------
    InputError
        ``bundled:NAME`` with an unknown NAME.
    """
    if model is None:
        for name, (_, trained_dt) in BUNDLED_MODELS.items():
            if dt is not None and abs(trained_dt - dt) <= 1e-12:
                return bundled_model_path(name)
        return default_model_path()
    text = str(model)
    if text.startswith(BUNDLED_PREFIX):
        return bundled_model_path(text[len(BUNDLED_PREFIX) :])
    return Path(model)


def model_name(model: str | Path | None, dt: float | None = None) -> str:
    """What a run's summary calls the model ``numerical.model`` names: ``bundled:500hz`` for a
    bundled one, else its folder and the first 12 hex digits of its weights' sha256 (from its
    ``model.json``; the folder alone where that cannot be read)."""
    path = resolve_model_path(model, dt)
    for name in BUNDLED_MODELS:
        if path.resolve() == bundled_model_path(name).resolve():
            return f"{BUNDLED_PREFIX}{name}"
    try:
        sha = str(json.loads((path / MODEL_JSON).read_text())["weights"]["sha256"])
    except (OSError, ValueError, KeyError, TypeError):
        return str(path)
    return f"{path} ({sha[: len('sha256:') + 12]})"


def bundled_models_text() -> str:
    """``"bundled:500hz (dt = 0.002 s), bundled:1khz (dt = 0.001 s)"``, for error messages."""
    return ", ".join(
        f"{BUNDLED_PREFIX}{name} (dt = {dt:g} s)" for name, (_, dt) in BUNDLED_MODELS.items()
    )


@dataclass(frozen=True)
class ModelArtifact:
    """A loaded model folder.

    Attributes
    ----------
    path : Path
        The folder.
    meta : dict
        The parsed ``model.json``.
    architecture : LstmArchitecture
    normalisation : Normalisation
    arrays : dict of str to ndarray
        The weights (float32).
    """

    path: Path
    meta: dict[str, Any]
    architecture: LstmArchitecture
    normalisation: Normalisation
    arrays: dict[str, np.ndarray]

    @property
    def dt(self) -> float:
        """The step the model was trained at (s)."""
        return float(self.meta["dt"])

    @property
    def dataset_hash(self) -> str:
        """Content hash of the dataset it was trained on."""
        return str(self.meta["dataset"]["content_hash"])

    def predictor(self) -> StatefulPredictor:
        """A fresh real-time stateful predictor (NumPy)."""
        # imported here: the predictor's kernels import numba (0.4 s), and every command and
        # node that checks a configuration imports this module for the bundled models' names
        from substructures.lstm.predictor import StatefulPredictor

        return StatefulPredictor(self.architecture, self.arrays, self.normalisation)

    def network(self) -> LstmNet:
        """The torch network (imports torch)."""
        from substructures.lstm.network import LstmNet

        return LstmNet.from_arrays(self.architecture, self.arrays)


TRAINED_PHYSICS: tuple[str, ...] = ("vehicle", "bridge", "contact", "simulation.speed_kmh")
"""Configuration the model embodies: a run with other values is outside what it learned (the
irregularity, the cable temperature and the damper are its inputs, so they may differ)."""


def _leaves(value: Any, prefix: str) -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_leaves(v, f"{prefix}.{k}"))
        return out
    return {prefix: value}


def trained_physics_fields(
    meta: Mapping[str, Any], config: Mapping[str, Any]
) -> list[tuple[str, Any, Any]]:
    """``(field, value in config, value the model was trained with)`` for every field of
    :data:`TRAINED_PHYSICS` where ``config`` (a configuration dumped as JSON) differs from the
    configuration of the model's training dataset; [] if they agree or the model records no
    dataset configuration (e.g. a synthetic dataset)."""
    trained = (meta.get("dataset") or {}).get("config") or {}
    out = []
    for path in TRAINED_PHYSICS:
        first, _, rest = path.partition(".")
        if first not in trained:
            continue
        old, new = trained[first], config.get(first)
        if rest:
            old, new = (old or {}).get(rest), (new or {}).get(rest)
        if old == new:
            continue
        a, b = _leaves(old, path), _leaves(new, path)
        for key in sorted(set(a) | set(b)):
            if a.get(key) != b.get(key):
                out.append((key, b.get(key), a.get(key)))
    return out


def trained_physics_mismatch(meta: Mapping[str, Any], config: Mapping[str, Any]) -> list[str]:
    """:func:`trained_physics_fields` as text:
    ``"bridge.kind: 'simply_supported' (the model: 'suspension')"``."""
    return [
        f"{key}: {now!r} (the model: {old!r})"
        for key, now, old in trained_physics_fields(meta, config)
    ]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def _check_arrays(
    arrays: Mapping[str, np.ndarray], arch: LstmArchitecture, source: str
) -> dict[str, np.ndarray]:
    shapes = arch.tensor_shapes()
    missing = [k for k in shapes if k not in arrays]
    extra = sorted(k for k in arrays if k not in shapes)
    if missing:
        raise InputError(f"{source}: {WEIGHTS} lacks the tensor(s) {missing}")
    if extra:
        raise InputError(f"{source}: {WEIGHTS} has tensor(s) the architecture has not: {extra}")
    out: dict[str, np.ndarray] = {}
    for name, shape in shapes.items():
        arr = np.asarray(arrays[name])
        if tuple(arr.shape) != shape:
            raise InputError(
                f"{source}: tensor {name} has shape {tuple(arr.shape)}; the architecture "
                f"({arch.num_layers} × {arch.hidden_size}) needs {shape}"
            )
        if not np.issubdtype(arr.dtype, np.floating):
            raise InputError(f"{source}: tensor {name} has dtype {arr.dtype}; expected float32")
        if not np.isfinite(arr).all():
            raise InputError(f"{source}: tensor {name} holds NaN or inf")
        # the linear path's least-squares weights need float64; the network's are float32
        dtype = np.float64 if name.startswith("linear.") else np.float32
        out[name] = np.ascontiguousarray(arr, dtype=dtype)
    return out


def save_model(
    path: str | Path,
    architecture: LstmArchitecture,
    arrays: Mapping[str, np.ndarray],
    normalisation: Normalisation,
    *,
    dt: float,
    dataset: Mapping[str, Any],
    training: Mapping[str, Any] | None = None,
    metrics: Mapping[str, Any] | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write a model folder and return its ``model.json`` content.

    The weights are written first and ``model.json`` (which names the weights' hash) last,
    each through a temporary file and a rename, so a folder with a ``model.json`` is complete.

    Parameters
    ----------
    path : str or Path
        The folder; created if absent. Other files in it (a training checkpoint) are kept.
    architecture, arrays, normalisation
        The network and the training split's normalisation.
    dt : float
        The dataset's step (s).
    dataset : mapping
        At least ``content_hash``; e.g. also the path and split sizes.
    training, metrics : mapping, optional
        JSON-serialisable records of how it was trained and how well it does.
    overwrite : bool
        Replace a model already in the folder.

    Raises
    ------
    InputError
        Weights that do not match the architecture, no dataset hash, or a model exists.
    """
    from safetensors.numpy import save_file

    folder = resolve_model_path(path)
    source = f"model {folder}"
    if "content_hash" not in dataset:
        raise InputError(f"{source}: the dataset's content_hash is needed")
    checked = _check_arrays(arrays, architecture, source)
    if normalisation.n_inputs != architecture.input_size:
        raise InputError(f"{source}: normalisation has {normalisation.n_inputs} inputs")
    if normalisation.n_outputs != architecture.output_size:
        raise InputError(f"{source}: normalisation has {normalisation.n_outputs} outputs")
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{source}: exists and is not a folder")
    if (folder / MODEL_JSON).exists() and not overwrite:
        raise InputError(f"{source}: already holds a model; choose another folder or overwrite")
    folder.mkdir(parents=True, exist_ok=True)
    tmp_w = folder / f".{WEIGHTS}.tmp"
    save_file(checked, str(tmp_w), metadata={"format": MODEL_FORMAT})
    meta: dict[str, Any] = {
        "format": MODEL_FORMAT,
        "format_version": MODEL_FORMAT_VERSION,
        "features": feature_layout(),
        "units": dict(FEATURE_UNITS),
        "dt": float(dt),
        "architecture": architecture.to_dict(),
        "normalisation": normalisation.to_dict(),
        "training": dict(training or {}),
        "dataset": dict(dataset),
        "metrics": dict(metrics or {}),
        "weights": {"file": WEIGHTS, "sha256": _sha256(tmp_w)},
        "code_version": __version__,
    }
    try:
        text = json.dumps(meta, indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        tmp_w.unlink(missing_ok=True)
        raise InputError(f"{source}: model.json is not JSON-serialisable: {exc}") from None
    tmp_j = folder / f".{MODEL_JSON}.tmp"
    tmp_j.write_text(text + "\n", encoding="utf-8")
    os.replace(tmp_w, folder / WEIGHTS)
    os.replace(tmp_j, folder / MODEL_JSON)
    return meta


def load_model(path: str | Path) -> ModelArtifact:
    """Read a model folder, checking format, version, feature layout, weights and shapes.

    ``path`` may name a bundled model, ``"bundled:NAME"`` (:func:`resolve_model_path`).

    Raises
    ------
    InputError
        Naming exactly what is wrong: no such folder, a missing file, invalid JSON, another
        format or format version, another feature layout, a bad architecture or normalisation,
        weights that changed since ``model.json`` was written, or a tensor of the wrong name,
        shape or dtype.
    """
    folder = resolve_model_path(path)
    source = f"model {folder}"
    if not folder.is_dir():
        raise InputError(f"{source}: no such folder")
    jpath, wpath = folder / MODEL_JSON, folder / WEIGHTS
    meta = read_json_object(jpath, source, f"not a model folder ({MODEL_JSON} is missing)")
    if meta.get("format") != MODEL_FORMAT:
        raise InputError(
            f"{source}: {MODEL_JSON} has format {meta.get('format')!r}; expected {MODEL_FORMAT!r}"
        )
    if meta.get("format_version") != MODEL_FORMAT_VERSION:
        raise InputError(
            f"{source}: model format version {meta.get('format_version')!r}; this rths reads "
            f"version {MODEL_FORMAT_VERSION}"
        )
    if meta.get("features") != feature_layout():
        raise InputError(
            f"{source}: feature layout {meta.get('features')!r}; rths needs {feature_layout()!r}"
        )
    for key in ("dt", "architecture", "normalisation", "dataset", "weights"):
        if key not in meta:
            raise InputError(f"{source}: {MODEL_JSON} lacks the key {key!r}")
    try:
        arch = LstmArchitecture.from_dict(dict(meta["architecture"]))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{source}: bad architecture in {MODEL_JSON}: {exc}") from None
    layout = feature_layout()
    if arch.output_size != len(layout["outputs"]):
        raise InputError(
            f"{source}: architecture has {arch.output_size} outputs; the feature layout needs "
            f"{len(layout['outputs'])}"
        )
    try:
        norm = Normalisation.from_dict(dict(meta["normalisation"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{source}: bad normalisation in {MODEL_JSON}: {exc}") from None
    if norm.n_inputs != arch.input_size or norm.n_outputs != arch.output_size:
        raise InputError(
            f"{source}: normalisation has {norm.n_inputs} inputs and {norm.n_outputs} outputs; "
            f"the architecture has {arch.input_size} and {arch.output_size}"
        )
    if not isinstance(meta["dataset"], dict) or "content_hash" not in meta["dataset"]:
        raise InputError(f"{source}: {MODEL_JSON} does not record the dataset's content_hash")
    try:
        dt = float(meta["dt"])
    except (TypeError, ValueError):
        raise InputError(f"{source}: dt {meta['dt']!r} is not a number") from None
    if not dt > 0:
        raise InputError(f"{source}: dt {dt} s is not positive")
    if not wpath.is_file():
        raise InputError(f"{source}: {WEIGHTS} is missing")
    expected = meta["weights"].get("sha256") if isinstance(meta["weights"], dict) else None
    actual = _sha256(wpath)
    if expected != actual:
        raise InputError(
            f"{source}: {WEIGHTS} does not match {MODEL_JSON} (sha256 {actual}, expected "
            f"{expected}): the weights were replaced or damaged"
        )
    from safetensors import SafetensorError
    from safetensors.numpy import load_file

    try:
        arrays = load_file(str(wpath))
    except (SafetensorError, OSError, ValueError) as exc:
        raise InputError(f"{source}: {WEIGHTS} cannot be read: {exc}") from None
    checked = _check_arrays(arrays, arch, source)
    return ModelArtifact(folder, meta, arch, norm, checked)
