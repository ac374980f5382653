"""Dataset folder: round trip, atomic refusal to overwrite, and every validation error."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from daemon.errors import InputError
from daemon.store.dataset import content_hash, read_dataset, read_manifest, write_dataset
from substructures.lstm.synthetic import quarter_car_dataset


@pytest.fixture(scope="module")
def synth():
    return quarter_car_dataset(5, 200, seed=3)


def _write(path: Path, ds, **kw):
    return write_dataset(
        path, ds.inputs, ds.outputs, ds.time, ds.conditions, ds.split, {"x": 1}, kw or None
    )


def test_round_trip(tmp_path: Path, synth) -> None:
    m = _write(tmp_path / "d", synth, builder="test")
    d = read_dataset(tmp_path / "d")
    np.testing.assert_array_equal(d.inputs, synth.inputs)
    np.testing.assert_array_equal(d.outputs, synth.outputs)
    np.testing.assert_array_equal(d.time, synth.time)
    assert d.content_hash == m["content_hash"] and m["content_hash"].startswith("sha256:")
    assert d.dt == pytest.approx(0.002)
    assert d.manifest["builder"] == "test" and d.manifest["config"] == {"x": 1}
    assert d.manifest["features"]["inputs"] == ["f_ss", "irregularity"]
    for s, idx in synth.split.items():
        assert d.split[s].tolist() == idx
        for i in idx:
            assert d.condition(i)["split"] == s and d.condition(i)["index"] == i
    x, y = d.subset("test")
    np.testing.assert_array_equal(x, synth.inputs[synth.split["test"]])
    assert y.shape == (len(synth.split["test"]), 200, 4)
    assert not list(tmp_path.glob(".d.*")), "temporary folder left behind"


def test_hash_depends_on_values_and_split(synth) -> None:
    h0 = content_hash(synth.inputs, synth.outputs, synth.time, synth.split)
    x = synth.inputs.copy()
    x[0, 5, 1] += 1e-12
    assert content_hash(x, synth.outputs, synth.time, synth.split) != h0
    sp = dict(synth.split)
    sp["train"], sp["test"] = sp["test"], sp["train"]
    assert content_hash(synth.inputs, synth.outputs, synth.time, sp) != h0
    assert content_hash(synth.inputs, synth.outputs, synth.time, synth.split) == h0


def test_same_dataset_again_is_a_no_op(tmp_path: Path, synth) -> None:
    m1 = _write(tmp_path / "d", synth)
    mtime = (tmp_path / "d" / "data.npz").stat().st_mtime_ns
    m2 = _write(tmp_path / "d", synth)
    assert m1["content_hash"] == m2["content_hash"]
    assert (tmp_path / "d" / "data.npz").stat().st_mtime_ns == mtime


def test_refuses_a_different_dataset(tmp_path: Path, synth) -> None:
    _write(tmp_path / "d", synth)
    before = (tmp_path / "d" / "manifest.json").read_text()
    other = quarter_car_dataset(5, 200, seed=4)
    with pytest.raises(InputError, match="different dataset"):
        _write(tmp_path / "d", other)
    assert (tmp_path / "d" / "manifest.json").read_text() == before
    m = write_dataset(
        tmp_path / "d",
        other.inputs,
        other.outputs,
        other.time,
        other.conditions,
        other.split,
        overwrite=True,
    )
    assert read_dataset(tmp_path / "d").content_hash == m["content_hash"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]


def test_refuses_a_folder_of_other_files(tmp_path: Path, synth) -> None:
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="other files"):
        _write(tmp_path / "d", synth)
    (tmp_path / "e").mkdir()  # an empty folder is fine
    _write(tmp_path / "e", synth)
    read_dataset(tmp_path / "e")


def test_write_rejects_bad_arrays(tmp_path: Path, synth) -> None:
    x = synth.inputs.copy()
    x[2, 17, 0] = np.nan
    with pytest.raises(InputError, match=r"sample 2.*inputs\[f_ss\] is NaN at step 17"):
        write_dataset(tmp_path / "d", x, synth.outputs, synth.time, synth.conditions, synth.split)
    with pytest.raises(InputError, match=r"expected \(n_conditions, n_steps, 2\)"):
        write_dataset(
            tmp_path / "d",
            synth.inputs[..., :1],
            synth.outputs,
            synth.time,
            synth.conditions,
            synth.split,
        )
    with pytest.raises(InputError, match="both"):
        write_dataset(
            tmp_path / "d",
            synth.inputs,
            synth.outputs,
            synth.time,
            synth.conditions,
            {"train": [0, 1], "test": [1]},
        )
    with pytest.raises(InputError, match="outside"):
        write_dataset(
            tmp_path / "d",
            synth.inputs,
            synth.outputs,
            synth.time,
            synth.conditions,
            {"train": [9]},
        )
    with pytest.raises(InputError, match="condition descriptions"):
        write_dataset(tmp_path / "d", synth.inputs, synth.outputs, synth.time, [], synth.split)
    t = synth.time.copy()
    t[50] += 1e-4
    with pytest.raises(InputError, match="uniformly"):
        write_dataset(tmp_path / "d", synth.inputs, synth.outputs, t, synth.conditions, synth.split)
    assert not (tmp_path / "d").exists()


def _edit_manifest(folder: Path, **changes) -> None:
    m = json.loads((folder / "manifest.json").read_text())
    m.update(changes)
    (folder / "manifest.json").write_text(json.dumps(m))


def test_read_errors(tmp_path: Path, synth) -> None:
    with pytest.raises(InputError, match="no such folder"):
        read_dataset(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"no manifest\.json"):
        read_dataset(tmp_path / "empty")

    d = tmp_path / "d"
    _write(d, synth)
    good = (d / "manifest.json").read_text()

    _edit_manifest(d, format_version=2)
    with pytest.raises(InputError, match="format version 2; this rths reads version 1"):
        read_dataset(d)
    (d / "manifest.json").write_text(good)
    _edit_manifest(d, features={"inputs": ["f_ss"], "outputs": ["u_ss"]})
    with pytest.raises(InputError, match="feature layout"):
        read_manifest(d)
    (d / "manifest.json").write_text(good)
    _edit_manifest(d, format="something-else")
    with pytest.raises(InputError, match="format 'something-else'"):
        read_dataset(d)
    (d / "manifest.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_dataset(d)
    (d / "manifest.json").write_text(good)
    _edit_manifest(d, n_steps=199)
    with pytest.raises(InputError, match="the manifest says 5 × 199"):
        read_dataset(d)
    (d / "manifest.json").write_text(good)

    # a changed value: hash mismatch; a NaN: named precisely
    x = synth.inputs.copy()
    x[1, 3, 1] += 1e-6
    np.savez(d / "data.npz", inputs=x, outputs=synth.outputs, time=synth.time)
    with pytest.raises(InputError, match="content hash mismatch"):
        read_dataset(d)
    read_dataset(d, verify_hash=False)
    y = synth.outputs.copy()
    y[synth.split["test"][0], 42, 3] = np.inf
    np.savez(d / "data.npz", inputs=synth.inputs, outputs=y, time=synth.time)
    i = synth.split["test"][0]
    with pytest.raises(
        InputError, match=rf"sample {i}, split test: outputs\[v_bogie\] is inf at step 42"
    ):
        read_dataset(d)
    np.savez(d / "data.npz", inputs=synth.inputs, time=synth.time)
    with pytest.raises(InputError, match=r"lacks the array\(s\) \['outputs'\]"):
        read_dataset(d)
    (d / "data.npz").unlink()
    with pytest.raises(InputError, match=r"data\.npz is missing"):
        read_dataset(d)


def test_fingerprint_tells_rounding_from_other_physics() -> None:
    from daemon.store.dataset import dataset_fingerprint, fingerprint_deviation

    manifest = {
        "conditions": [
            {"peak": {"u_ss": 0.01, "a_body": 0.3, "v_body": 0.2, "v_bogie": 0.25}},
            {"peak": {"u_ss": 0.002, "a_body": 0.1, "v_body": 0.05, "v_bogie": 0.07}},
        ]
    }
    fp = dataset_fingerprint(manifest)
    assert fp == [[0.3, 0.01, 0.2, 0.25], [0.1, 0.002, 0.05, 0.07]]  # outputs in name order
    rounded = [[v * (1 + 3e-12) for v in row] for row in fp]
    assert fingerprint_deviation(fp, rounded) < 1e-11
    other = [row[:] for row in fp]
    other[1][1] *= 1.02
    assert fingerprint_deviation(fp, other) == pytest.approx(0.02 / 1.02)
    assert fingerprint_deviation(fp, fp[:1]) == float("inf")  # another set of conditions
    assert fingerprint_deviation([], []) == float("inf")


def _damaged(tmp_path: Path, synth, how: str) -> Path:
    """A dataset folder whose data.npz is damaged in one of the ways a disk or a copy does."""
    d = tmp_path / how
    _write(d, synth)
    data = d / "data.npz"
    raw = bytearray(data.read_bytes())
    if how == "truncated":
        data.write_bytes(raw[: len(raw) // 2])
    elif how == "flipped":  # a byte inside the first array's data: its CRC fails
        raw[len(raw) // 4] ^= 0xFF
        data.write_bytes(raw)
    elif how == "empty":
        data.write_bytes(b"")
    elif how == "npy":  # a plain .npy under the .npz name
        np.save(d / "x.npy", synth.inputs)
        (d / "x.npy").replace(data)
    elif how == "pickled":
        obj = np.empty(2, dtype=object)
        np.savez(data, inputs=obj, outputs=synth.outputs, time=synth.time)
    elif how == "compressed-flipped":  # a deflate stream with a flipped byte
        np.savez_compressed(data, inputs=synth.inputs, outputs=synth.outputs, time=synth.time)
        raw = bytearray(data.read_bytes())
        raw[len(raw) // 4] ^= 0xFF
        data.write_bytes(raw)
    elif how == "header":  # the first array's .npy header mangled
        i = raw.index(b"{'descr'")
        raw[i + 3] ^= 0xFF
        data.write_bytes(raw)
    return d


@pytest.mark.parametrize(
    ("how", "reason"),
    [
        ("truncated", r"not an \.npz \(zip\) archive, or cut short"),
        ("empty", r"cut short \(0 bytes\)"),
        ("npy", r"not an \.npz \(zip\) archive"),
        ("flipped", r"array 'inputs': BadZipFile: Bad CRC-32"),
        ("compressed-flipped", r"array 'inputs': "),
        ("header", r"array 'inputs': ValueError"),
        ("pickled", r"array 'inputs': holds pickled \(object\) data"),
    ],
)
def test_a_damaged_data_file_is_an_input_error(
    tmp_path: Path, synth, how: str, reason: str
) -> None:
    d = _damaged(tmp_path, synth, how)
    with pytest.raises(InputError, match=reason) as info:
        read_dataset(d)
    assert f"dataset {d}: {d / 'data.npz'} cannot be read" in str(info.value)


def test_no_damage_to_data_npz_escapes_as_another_exception(tmp_path: Path, synth) -> None:
    d = tmp_path / "d"
    _write(d, synth)
    good = (d / "data.npz").read_bytes()
    outcomes = {"read": 0, "refused": 0}
    for i in range(0, len(good), 41):  # a flipped byte every 41: headers, data, directory
        raw = bytearray(good)
        raw[i] ^= 0xFF
        (d / "data.npz").write_bytes(raw)
        try:
            read_dataset(d)  # a flip in a timestamp or padding changes nothing
            outcomes["read"] += 1
        except InputError:
            outcomes["refused"] += 1
    for n in range(0, len(good), 397):
        (d / "data.npz").write_bytes(good[:n])
        with pytest.raises(InputError):
            read_dataset(d)
    assert outcomes["refused"] > 0.9 * sum(outcomes.values())
