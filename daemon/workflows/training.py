"""``rths train``: train the LSTM on a dataset folder into a model folder, resumably.

The numerics are :func:`substructures.lstm.train.train_lstm`; this module adds the files: it
reads and checks the dataset, keeps a checkpoint (``checkpoint.pt`` in the model folder,
written atomically after every epoch) so an interrupted run continues where it stopped, and
writes the model artifact (:mod:`daemon.store.model`) with its training record and validation
metrics.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from daemon.errors import InputError
from daemon.store.dataset import Dataset, dataset_fingerprint, read_dataset
from daemon.store.model import MODEL_JSON, save_model
from substructures.accuracy import accuracy_report
from substructures.features import OUTPUT_FEATURES
from substructures.lstm.params import LstmParams, wheelset_delays

__all__ = ["CHECKPOINT", "TrainingOutcome", "resolve_params", "run_training"]

CHECKPOINT = "checkpoint.pt"
_CHECKPOINT_FORMAT = "rths-lstm-checkpoint-1"


@dataclass(frozen=True)
class TrainingOutcome:
    """What :func:`run_training` did."""

    model_dir: Path
    meta: dict[str, Any]
    resumed_from_epoch: int


def resolve_params(params: LstmParams, dataset: Dataset) -> tuple[LstmParams, str]:
    """Replace ``rail_delays = "auto"`` by the dataset's wheelset delays; says where from.

    The delays come from the vehicle (L_t, L_c) and speed in the dataset manifest's
    configuration and the dataset's dt; a dataset without them (e.g. a synthetic one) gets
    none.
    """
    if params.rail_delays != "auto":
        return params, "as configured"
    cfg = dataset.manifest.get("config") or {}
    try:
        veh, sim = cfg["vehicle"], cfg["simulation"]
        delays = wheelset_delays(
            float(veh["half_wheelbase"]),
            float(veh["half_bogie_spacing"]),
            float(sim["speed_kmh"]) / 3.6,
            dataset.dt,
        )
        why = (
            f"auto: wheelsets 2·L_t, 2·L_c, 2·L_c + 2·L_t behind the front one at "
            f"{sim['speed_kmh']} km/h and dt = {dataset.dt} s"
        )
    except (KeyError, TypeError, ValueError):
        delays, why = [], "auto: the dataset records no vehicle and speed, so none"
    return params.model_copy(update={"rail_delays": delays}), why


def _load_checkpoint(path: Path, dataset: Dataset) -> dict[str, Any]:
    import torch

    try:
        ck = torch.load(path, weights_only=True)
    except Exception as exc:  # a torn or foreign file: say so, don't trace back
        raise InputError(
            f"checkpoint {path} cannot be read ({exc}); pass --restart to start over"
        ) from None
    if not isinstance(ck, dict) or ck.get("format") != _CHECKPOINT_FORMAT:
        raise InputError(f"checkpoint {path} is not an rths training checkpoint; use --restart")
    if ck.get("dataset_hash") != dataset.content_hash:
        raise InputError(
            f"checkpoint {path} was made on dataset {ck.get('dataset_hash')}, not on "
            f"{dataset.content_hash}; pass --restart to start over"
        )
    return dict(ck["state"])


def _save_checkpoint(path: Path, dataset_hash: str, state: dict[str, Any]) -> None:
    import torch

    tmp = path.with_name(path.name + ".tmp")
    torch.save({"format": _CHECKPOINT_FORMAT, "dataset_hash": dataset_hash, "state": state}, tmp)
    os.replace(tmp, path)


def _validation_metrics(result: Any, vx: np.ndarray, vy: np.ndarray) -> dict[str, Any]:
    """Validation accuracy of the selected weights (full-sequence forward pass)."""
    from substructures.lstm.network import LstmNet, run_sequences

    net = LstmNet.from_arrays(result.architecture, result.arrays)
    pred = run_sequences(net, result.normalisation, vx)
    rep = accuracy_report(pred, vy, OUTPUT_FEATURES)
    return {
        "best_val_loss": result.best_val_loss,
        "validation": {
            name: {
                **rep["summary"][name],
                "pointwise_within_5pct": rep["pointwise"][name]["within_5pct"],
                "pointwise_within_10pct": rep["pointwise"][name]["within_10pct"],
            }
            for name in OUTPUT_FEATURES
        },
    }


def run_training(
    dataset_dir: Path,
    out_dir: Path,
    params: LstmParams,
    *,
    restart: bool = False,
    overwrite: bool = False,
    keep_checkpoint: bool = False,
    on_epoch: Callable[[Any], None] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    on_start: Callable[[Dataset, int], None] | None = None,
) -> TrainingOutcome:
    """Train on ``dataset_dir``'s train/validation splits and write the model to ``out_dir``.

    A checkpoint in ``out_dir`` from an interrupted run on the same dataset with the same
    hyper-parameters is resumed unless ``restart``. ``on_start(dataset, first_epoch)`` is
    called once the inputs are checked, before the first epoch.

    Raises
    ------
    InputError
        Bad dataset, empty split, a model already in ``out_dir`` (without ``overwrite``), or a
        checkpoint from another dataset or other hyper-parameters.
    """
    import torch

    from substructures.lstm.train import train_lstm

    dataset = read_dataset(dataset_dir)
    params, delays_from = resolve_params(params, dataset)
    tx, ty = dataset.subset("train")
    vx, vy = dataset.subset("validation")
    if len(tx) == 0 or len(vx) == 0:
        raise InputError(
            f"dataset {dataset_dir}: training needs train and validation samples "
            f"(has {len(tx)} and {len(vx)})"
        )
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"model {out_dir}: exists and is not a folder")
    if (out_dir / MODEL_JSON).exists() and not overwrite:
        raise InputError(
            f"model {out_dir}: already holds a model; pass --overwrite or choose another folder"
        )
    ck_path = out_dir / CHECKPOINT
    resume = None
    if ck_path.exists() and not restart:
        resume = _load_checkpoint(ck_path, dataset)
    out_dir.mkdir(parents=True, exist_ok=True)
    first_epoch = int(resume["epoch"]) + 1 if resume else 1
    if on_start is not None:
        on_start(dataset, first_epoch)

    def checkpoint(state: dict[str, Any]) -> None:
        _save_checkpoint(ck_path, dataset.content_hash, state)

    try:
        result = train_lstm(
            tx,
            ty,
            vx,
            vy,
            params,
            on_epoch=on_epoch,
            on_progress=on_progress,
            on_checkpoint=checkpoint,
            resume=resume,
            dt=dataset.dt,
        )
    except ValueError as exc:
        raise InputError(f"checkpoint {ck_path}: {exc}; pass --restart to start over") from None

    metrics = _validation_metrics(result, vx, vy)
    training = {
        "params": params.model_dump(mode="json"),
        "best_epoch": result.best_epoch,
        "epochs_run": len(result.history),
        "stop_reason": result.stop_reason,
        "seconds_this_run": result.seconds,
        "threads": torch.get_num_threads(),
        "torch_version": torch.__version__,
        "resumed_from_epoch": first_epoch - 1 if resume else 0,
        "rail_delays_from": delays_from,
        "history": [h.to_dict() for h in result.history],
    }
    ds_info = {
        "content_hash": dataset.content_hash,
        "path": str(dataset.path),
        "n_steps": dataset.n_steps,
        "split_sizes": {k: len(v) for k, v in dataset.split.items()},
        "code_version": dataset.manifest.get("code_version"),
        # how to rebuild it (bench/model_provenance.py does, and compares the hash)
        "generator": dataset.manifest.get("generator"),
        "config": dataset.manifest.get("config"),
        "fingerprint": dataset_fingerprint(dataset.manifest),
    }
    meta = save_model(
        out_dir,
        result.architecture,
        result.arrays,
        result.normalisation,
        dt=dataset.dt,
        dataset=ds_info,
        training=training,
        metrics=metrics,
        overwrite=True,
    )
    if not keep_checkpoint:
        ck_path.unlink(missing_ok=True)
    return TrainingOutcome(out_dir, meta, first_epoch - 1 if resume else 0)
