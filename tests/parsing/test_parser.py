"""The action parser: a tiny model overfits a handful of simulated dives; features, files and the CLI."""
from __future__ import annotations

import json

import numpy as np
import pytest

import cli
from parsing.data import read_data, write_data
from parsing.errors import ModelFileError, ParseInputError
from parsing.features import FRAMES, motion_features, read_motion
from parsing.model import ModelConfig
from parsing.training import TrainConfig, evaluate, load_parser, save_parser, train_parser
from simulate.dives import degrade, dive_motion, feasible_dives, sample_dives, simulate_parse_data

DIVES = ["105B", "205C", "305C", "405B", "5132D", "5253B", "612B", "634C"]
TINY = dict(channels=(8, 16), p_channels=16, p_dim=32, attr_hidden=16, task_hidden=32, dropout=0.0)


@pytest.fixture(scope="module")
def few():
    from parsing.schema import load_schema

    s = load_schema("diving")
    return simulate_parse_data(athletes=1, seed=3, dives=[s.decode(d) for d in DIVES])


@pytest.fixture(scope="module")
def smes(request):
    from tests.conftest import SMES_DIR, require_shared

    import priors

    return priors.load(require_shared(SMES_DIR) / "diving_smpl_pose_pca.json")


def test_the_simulator_makes_every_group_and_the_rotation_it_says():
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from parsing.schema import load_schema

    s = load_schema("diving")
    fd = feasible_dives(s)
    labels = {s.encode(a) for a in fd}
    assert {lab[0] for lab in labels} == set("123456") and len(labels) == len(fd)
    shape = BodyShape.from_model(load_body_arrays("default"))
    for lab, halves in (("107C", 7), ("5337D", -3), ("626C", -6)):
        (t,) = sample_dives(1, [s.decode(lab)], shape, seed=0)
        up = t.joints[:, 12] - t.joints[:, 0]        # pelvis -> neck
        hip = t.joints[0, 1] - t.joints[0, 2]
        fwd = np.cross(hip / np.linalg.norm(hip), [0.0, 1.0, 0.0])
        ang = np.unwrap(np.arctan2(up @ fwd, up[:, 1]))
        assert abs(np.degrees(ang[-1] - ang[0]) / 180 - halves) < 0.3, lab


def test_tiny_model_overfits_a_handful_of_dives(few, smes):
    res = train_parser(few, smes, ModelConfig(streams="J+B+P", **TINY), TrainConfig(epochs=40, batch_size=8, lr=1e-2))
    scores = evaluate(res.bundle, few, smes)
    assert scores["label"] == 1.0 and scores["label_from_attrs"] == 1.0, scores
    assert res.history[-1]["loss"] < 0.3 * res.history[0]["loss"]


def test_black_box_overfits_too_and_its_attributes_come_from_the_label(few):
    res = train_parser(few, None, ModelConfig(streams="J+B", head="blackbox", **TINY),
                       TrainConfig(epochs=40, batch_size=8, lr=1e-2))
    scores = evaluate(res.bundle, few, None)
    assert scores["label"] == 1.0 and scores["somersaults"] == 1.0 and "label_from_attrs" not in scores


def test_data_set_round_trips_and_refuses_a_mislabelled_row(few, tmp_path):
    p = write_data(tmp_path / "d.npz", few)
    back = read_data(p)
    assert back.joints.shape == (len(DIVES), FRAMES, 24, 3) and list(back.label) == DIVES
    bad = dict(np.load(p, allow_pickle=False))
    bad["label"] = np.array(["105C"] + DIVES[1:])
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(ParseInputError, match="bad.npz: row 0: label '105C' does not match"):
        read_data(tmp_path / "bad.npz")


def test_features_ignore_heading_and_fill_gaps(few):
    from body.kinematics import BodyShape
    from body.loaders import load_body_arrays
    from parsing.schema import load_schema

    s = load_schema("diving")
    shape = BodyShape.from_model(load_body_arrays("default"))
    (t,) = sample_dives(1, [s.decode("105B")], shape, seed=1)
    m = dive_motion(t)
    f0 = motion_features(m)
    # the same dive turned 90 degrees about the vertical and moved: the canonical joints do not change
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("y", 90, degrees=True)
    turned = type(m)(poses=np.concatenate([(R * Rotation.from_rotvec(m.poses[:, 0])).as_rotvec()[:, None],
                                           m.poses[:, 1:]], axis=1),
                     trans=(m.trans + shape.rest_joints(np.zeros(shape.num_betas))[0]) @ R.as_matrix().T + [3, 0, 1]
                     - shape.rest_joints(np.zeros(shape.num_betas))[0],
                     betas=None, valid=m.valid, rate_hz=m.rate_hz, source="", kind="truth")
    assert np.abs(motion_features(turned).joints - f0.joints).max() < 1e-4
    g = degrade(m, np.random.default_rng(0), gap_rate=0.2, swap_rate=0.0)
    assert (~g.valid).sum() > 5 and np.isfinite(motion_features(g).joints).all()


def _amass_file(tmp_path, infer: bool = False):
    from body.amass import amass_arrays
    from body.loaders import load_body_arrays
    from body.kinematics import BodyShape
    from parsing.schema import load_schema

    s = load_schema("diving")
    arrays = load_body_arrays("default")
    (t,) = sample_dives(1, [s.decode("5132D")], BodyShape.from_model(arrays), seed=2)
    a = amass_arrays(t.poses, None if infer else t.trans, np.zeros(arrays.num_betas), arrays, rate_hz=t.rate_hz)
    if infer:
        a |= {"joints2d": np.zeros((len(t.poses), 25, 2)), "cam": np.zeros((len(t.poses), 3))}
    p = tmp_path / ("infer.npz" if infer else "export.npz")
    np.savez(p, **a)
    return p, t


def test_amass_and_infer_outputs_read_back_to_the_poses(tmp_path):
    p, t = _amass_file(tmp_path)
    m = read_motion(p)
    assert m.kind == "amass" and np.allclose(m.poses, t.poses, atol=1e-6)
    p, t = _amass_file(tmp_path, infer=True)
    m = read_motion(p)
    assert m.kind == "infer" and m.trans is None and np.allclose(m.poses, t.poses, atol=1e-6)


def test_parse_cli_trains_and_runs_and_bad_input_is_one_line(few, tmp_path, capsys):
    data = write_data(tmp_path / "d.npz", few)
    model = tmp_path / "model"
    assert cli.main(["parse", "train", "--data", str(data), "--out", str(model), "--streams", "J+B",
                     "--epochs", "2"]) == 0
    assert (model / "parser.pt").is_file() and json.loads((model / "training.json").read_text())["labels"] == sorted(DIVES)
    assert cli.main(["parse", "train", "--data", str(data), "--out", str(model), "--streams", "J+B"]) == 2
    assert "exists here already" in capsys.readouterr().err
    motion, _ = _amass_file(tmp_path)
    assert cli.main(["parse", "run", str(motion), "--model", str(model), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["label"] in DIVES and set(out["attributes"]) >= {"direction", "somersaults", "twists", "position"}
    assert 0.0 <= out["label_probability"] <= 1.0
    assert cli.main(["parse", "run", str(motion), "--model", str(model)]) == 0
    text = capsys.readouterr().out
    assert "somersaults" in text and "label" in text
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    for args, msg in ((["parse", "run", str(junk), "--model", str(model)], "junk.npz: not a readable .npz"),
                      (["parse", "run", str(motion), "--model", str(tmp_path)], "no parser.pt here"),
                      (["parse", "run", str(motion), "--model", str(junk)], "not a parsing model"),
                      (["parse", "train", "--data", str(data), "--out", str(tmp_path / "m2")], "pass --prior")):
        assert cli.main(args) != 0
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err


def test_model_file_refuses_foreign_pickles(tmp_path):
    import torch

    torch.save({"format": "something-else"}, tmp_path / "parser.pt")
    with pytest.raises(ModelFileError, match="not a sportscap parsing model"):
        load_parser(tmp_path)


def test_saved_model_predicts_the_same(few, tmp_path):
    res = train_parser(few, None, ModelConfig(streams="J", **TINY), TrainConfig(epochs=2, batch_size=8))
    save_parser(tmp_path, res)
    back = load_parser(tmp_path)
    assert evaluate(back, few, None) == evaluate(res.bundle, few, None)


def test_parse_simulate_writes_every_feasible_dive_and_keeps_an_existing_file(tmp_path, capsys):
    out = tmp_path / "dives.npz"
    assert cli.main(["parse", "simulate", str(out), "--athletes", "1", "--seed", "4", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["samples"] == info["labels"] == len(feasible_dives()) and read_data(out).athlete[0] == "Athlete01"
    before = out.read_bytes()
    assert cli.main(["parse", "simulate", str(out), "--athletes", "1"]) == 2
    assert "file exists" in capsys.readouterr().err and out.read_bytes() == before


def test_run_asks_for_the_prior_when_the_model_records_no_path(few, smes, tmp_path, capsys):
    res = train_parser(few, smes, ModelConfig(streams="J+B+P", **TINY), TrainConfig(epochs=1, batch_size=8))
    save_parser(tmp_path / "m", res)               # trained in memory: no prior spec recorded
    motion, _ = _amass_file(tmp_path)
    assert cli.main(["parse", "run", str(motion), "--model", str(tmp_path / "m")]) == 2
    assert "records no prior to load" in capsys.readouterr().err
    assert cli.main(["parse", "run", str(motion), "--model", str(tmp_path / "m"), "--prior", smes.path]) == 0


def test_samb_stacks_log_probabilities_and_old_models_keep_their_probabilities():
    import torch

    cfg = ModelConfig(streams="J", attr_sizes=(3, 2), num_labels=4, **TINY)
    assert cfg.samb_input == "log_softmax"
    assert ModelConfig.from_dict({k: v for k, v in cfg.to_dict().items() if k != "samb_input"}).samb_input == "softmax"
    with pytest.raises(ValueError, match="samb_input must be one of"):
        ModelConfig(samb_input="probabilities")
    from parsing.model import ActionParser

    seen = {}
    m = ActionParser(cfg).eval()
    m.task.register_forward_hook(lambda mod, inp, out: seen.setdefault("x", inp[0]))
    out = m(torch.zeros(2, FRAMES, 24, 3))
    want = torch.cat([torch.log_softmax(a, 1) for a in out["attrs"]], 1)
    assert torch.allclose(seen["x"], want)


def test_through_fit_data_are_the_fits_of_the_simulated_dives(tmp_path, capsys):
    """One dive through simulate -> C3D (default faults) -> ingest -> fit, with its true poses beside it."""
    from parsing.schema import load_schema
    from simulate.dives import fit_parse_data

    s = load_schema("diving")
    rep = fit_parse_data(tmp_path / "fit.npz", work=tmp_path / "work", athletes=1, seed=3, dives=[s.decode("105B")],
                         with_truth=True)
    d = read_data(tmp_path / "fit.npz")
    assert list(d.label) == ["105B", "105B"] and list(d.source) == ["fit", "truth"] and rep.dives == 1
    assert rep.frames > 100 and set(rep.seconds) == {"simulate", "ingest", "fit", "features"}
    err = np.linalg.norm(d.joints[0] - d.joints[1], axis=-1)       # canonical joints, body heights
    assert np.median(err) < 0.03, np.median(err)                   # the fit follows the dive (~5 cm)
    assert np.abs(d.body_poses[0] - d.body_poses[1]).mean() < 0.15
    assert cli.main(["parse", "simulate", str(tmp_path / "x.npz"), "--store", str(tmp_path / "s")]) == 2
    assert "go with --through-fit" in capsys.readouterr().err
