"""Checkpoints from a run folder never run code: weights_only loading, a one-line refusal, nothing executed."""
from __future__ import annotations

import os
import pickletools
import re
import zipfile

import numpy as np
import pytest
import torch

import cli
from trainer.checkpoint import FORMAT, load_checkpoint, save_checkpoint
from trainer.errors import TrainerError


class _Payload:
    """Pickles as a call of os.system: what a hostile best.pt carries."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"echo ran > {self.marker}",))


def _hostile(path, marker):
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format": FORMAT, "format_version": 1, "model": {}, "x": _Payload(marker)}, path)
    return path


def test_a_checkpoint_with_a_reduce_payload_is_refused_and_the_payload_does_not_run(tmp_path):
    marker = tmp_path / "ran"
    ck = _hostile(tmp_path / "best.pt", marker)
    with pytest.raises(TrainerError) as exc:
        load_checkpoint(ck)
    msg = str(exc.value)
    assert "refusing to load" in msg and "system" in msg and "best.pt" in msg and len(msg.splitlines()) == 1
    assert not marker.exists()


def test_infer_refuses_a_hostile_run_folder(tmp_path, capsys):
    import cv2

    marker = tmp_path / "ran"
    _hostile(tmp_path / "run" / "checkpoints" / "best.pt", marker)
    cv2.imwrite(str(tmp_path / "img.png"), np.zeros((32, 32, 3), np.uint8))
    assert cli.main(["infer", str(tmp_path / "img.png"), "--run", str(tmp_path / "run"), "--out",
                     str(tmp_path / "out")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "refusing to load" in err and "best.pt" in err
    assert not marker.exists() and not (tmp_path / "out" / "smpl.npz").exists()


def test_train_resume_refuses_a_hostile_last_checkpoint(space, body_model, tiny_dataset, tmp_path):
    from trainer.training import TrainConfig, train

    marker = tmp_path / "ran"
    run = tmp_path / "run"
    _hostile(run / "checkpoints" / "last.pt", marker)
    cfg = TrainConfig(prior="toy-diving@1.0.0", data=str(tiny_dataset), out=str(run), epochs=1, batch_size=12,
                      width=8, hidden=32, progress=False, held_out=0.25)
    with pytest.raises(TrainerError, match="refusing to load"):
        train(cfg, space=space, body_model=body_model)
    assert not marker.exists()


def _globals(path) -> set[str]:
    """Every global a checkpoint's pickle names (torch.save writes protocol 2: GLOBAL opcodes)."""
    with zipfile.ZipFile(path) as z:
        data = z.read(next(n for n in z.namelist() if n.endswith("data.pkl")))
    ops = [(op.name, arg) for op, arg, _ in pickletools.genops(data)]
    assert "STACK_GLOBAL" not in {name for name, _ in ops}
    return {arg.replace(" ", ".") for name, arg in ops if name == "GLOBAL"}


def test_checkpoints_hold_tensors_and_plain_values_only(tmp_path, space):
    from trainer.prior import PriorTables

    tables = PriorTables.from_space(space)
    state = {"model": {"w": torch.ones(2)}, "prior": tables.to_dict(), "best": np.float64(0.5),
             "image_size": np.int64(32), "history": [{"pck": np.float32(0.25)}]}
    keys = ("optimizer", "step", "epoch", "config", "body_model", "dataset_digest", "baseline")
    path = save_checkpoint(tmp_path / "c.pt", {**state, **{k: {} for k in keys}})
    assert not any("numpy" in g for g in _globals(path)), _globals(path)
    ck = load_checkpoint(path)
    assert ck["best"] == 0.5 and type(ck["image_size"]) is int and ck["history"][0]["pck"] == 0.25
    back = PriorTables.from_dict(ck["prior"])  # the tables read back from tensors as they did from arrays
    assert back.identity == tables.identity
    for name in ("means", "components", "mask", "weights"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tables, name))


def test_older_checkpoints_with_numpy_arrays_still_load_but_object_arrays_do_not(tmp_path):
    keys = ("model", "optimizer", "step", "epoch", "history", "best", "config", "body_model", "dataset_digest",
            "image_size", "baseline")
    base = {"format": FORMAT, "format_version": 1, **{k: 0 for k in keys}}
    torch.save({**base, "prior": {"means": np.arange(6, dtype=np.float32).reshape(2, 3)}}, tmp_path / "old.pt")
    assert load_checkpoint(tmp_path / "old.pt")["prior"]["means"][1, 2] == 5
    torch.save({**base, "prior": {"x": np.array([{"a": 1}], dtype=object)}}, tmp_path / "obj.pt")
    with pytest.raises(TrainerError, match="refusing to load"):
        load_checkpoint(tmp_path / "obj.pt")


def test_damaged_and_incomplete_checkpoints_are_one_line_errors(tmp_path):
    (tmp_path / "junk.pt").write_bytes(b"not a zip")
    with pytest.raises(TrainerError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "junk.pt")
    torch.save({"format": FORMAT, "format_version": 1}, tmp_path / "empty.pt")
    with pytest.raises(TrainerError, match=re.escape("incomplete checkpoint (no model, optimizer")):
        load_checkpoint(tmp_path / "empty.pt")
