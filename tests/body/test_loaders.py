"""body.loaders: synthetic SMPL .pkl (chumpy stand-ins, sparse J_regressor), smplx .npz for SMPL / SMPL-H /
SMPL-X layouts, the default, damaged files, and `sportscap body info`."""
from __future__ import annotations

import json
import logging
import os
import pickle
import struct
import sys
import types

import numpy as np
import pytest
import scipy.sparse as sp
import torch

import body.loaders as loaders
import cli
from body import BodyModel, BodyModelFormatError, SMPL_JOINT_NAMES, load_body_arrays, load_body_model
from body.lbs import lbs
from body.loaders.reduce import SMPLH_JOINT_NAMES, SMPLX_JOINT_NAMES
from body.testing import make_toy_smpl_arrays, write_smplx_npz
from core.errors import MissingFileError, NotFoundError, UserInputError

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def toy():
    return make_toy_smpl_arrays(num_betas=10)


def kintree(parents):
    parents = np.asarray(parents)
    return np.stack([np.where(parents < 0, 2**32 - 1, parents), np.arange(len(parents))]).astype(np.uint32)


def entries(arrays):
    return {"v_template": arrays.v_template, "shapedirs": arrays.shapedirs, "posedirs": arrays.posedirs,
            "J_regressor": arrays.J_regressor, "weights": arrays.weights, "kintree_table": kintree(arrays.parents),
            "f": arrays.faces.astype(np.uint32)}


# -- synthetic SMPL-H / SMPL-X files built around the toy body ------------------------------------------
def expand(toy, layout):
    """The toy model as an SMPL-H (52 joints) or SMPL-X (55 joints) file: fingers (and jaw/eyes) share the
    toy's hand (head) weights; middle1 regresses to the toy's hand joint; extra joints get random posedirs."""
    rng = np.random.default_rng(7)
    names = SMPLH_JOINT_NAMES if layout == "smplh" else SMPLX_JOINT_NAMES
    J, V = len(names), toy.num_vertices
    idx = {n: i for i, n in enumerate(names)}
    parents = np.array([-1] + [0] * (J - 1))
    parents[:22] = toy.parents[:22]
    for n, i in idx.items():
        if i < 22:
            continue
        side, _, part = n.partition("_")
        if n == "jaw" or part == "eye_smplhf":
            parents[i] = 15
        elif part.endswith("1"):
            parents[i] = 20 if side == "left" else 21
        else:
            parents[i] = i - 1
    reg = np.zeros((J, V))
    reg[:22] = toy.J_regressor[:22]
    w = np.zeros((V, J))
    w[:, :22] = toy.weights[:, :22]
    for side, col in (("left", 22), ("right", 23)):
        hand = np.flatnonzero(toy.weights[:, col] > 0.5)
        for n in names:
            if n.startswith(side + "_") and n[len(side) + 1:].rstrip("123") in ("index", "middle", "pinky", "ring", "thumb"):
                reg[idx[n], rng.choice(hand, 4, replace=False)] = 0.25
        reg[idx[f"{side}_middle1"]] = toy.J_regressor[col]
        for n, share in ((f"{side}_middle1", 0.5), (f"{side}_index2", 0.3), (f"{side}_thumb3", 0.2)):
            w[:, idx[n]] = share * toy.weights[:, col]
    if layout == "smplx":
        for n, share in (("jaw", 0.2), ("left_eye_smplhf", 0.1)):
            w[:, idx[n]] = share * toy.weights[:, 15]
        w[:, 15] = 0.7 * toy.weights[:, 15]
    posedirs = rng.normal(0, 0.003, size=(V, 3, 9 * (J - 1)))
    posedirs[..., : 9 * 21] = toy.posedirs[..., : 9 * 21]
    shapedirs = toy.shapedirs
    if layout == "smplx":                                  # 10 shape + 10 expression, first SMPL-X release
        shapedirs = np.concatenate([shapedirs, rng.normal(0, 0.002, size=(V, 3, 10))], axis=2)
    return {"v_template": toy.v_template, "shapedirs": shapedirs, "posedirs": posedirs, "J_regressor": reg,
            "weights": w, "kintree_table": kintree(parents), "f": toy.faces.astype(np.uint32)}


@pytest.mark.parametrize("layout", ["smplh", "smplx"])
def test_smplh_smplx_npz_reduce_to_smpl24(toy, tmp_path, layout, caplog):
    raw = expand(toy, layout)
    path = tmp_path / f"{layout.upper()}_NEUTRAL.npz"
    np.savez(path, **raw)
    with caplog.at_level(logging.INFO, logger="body.loaders"):
        a = load_body_arrays(path)
    assert a.joint_names == SMPL_JOINT_NAMES and a.num_joints == 24 and a.num_betas == 10
    assert a.meta["layout"] == layout and a.meta["dropped"] and caplog.records
    assert a.model_id == f"{layout}-{layout.upper()}_NEUTRAL"
    np.testing.assert_allclose(a.J_regressor, toy.J_regressor, atol=1e-15)
    np.testing.assert_allclose(a.weights, toy.weights, atol=1e-15)
    np.testing.assert_allclose(a.shapedirs, toy.shapedirs)
    np.testing.assert_allclose(a.posedirs[..., :189], toy.posedirs[..., :189])
    assert not a.posedirs[..., 189:].any()
    if layout == "smplx":
        assert any("expression" in d for d in a.meta["dropped"])

    # The reduced model equals the source model with fingers (and face) at zero pose.
    t = {k: torch.as_tensor(np.asarray(v, dtype=np.float64)) for k, v in raw.items() if k not in ("kintree_table", "f")}
    parents = [int(p) if p < 2**31 else -1 for p in raw["kintree_table"][0]]
    g = torch.Generator().manual_seed(0)
    B, J = 3, len(parents)
    body_pose = 0.5 * torch.randn(B, 22, 3, generator=g, dtype=torch.float64)
    betas, trans = torch.randn(B, 10, generator=g, dtype=torch.float64), torch.randn(B, 3, dtype=torch.float64)
    src_pose = torch.zeros(B, J, 3, dtype=torch.float64)
    src_pose[:, :22] = body_pose
    Jr = t["J_regressor"]
    src = lbs(src_pose, betas, trans, t["v_template"], t["shapedirs"], t["posedirs"], Jr @ t["v_template"],
              torch.einsum("jv,vks->jks", Jr, t["shapedirs"]), t["weights"], parents)
    red_pose = torch.zeros(B, 24, 3, dtype=torch.float64)
    red_pose[:, :22] = body_pose
    red = BodyModel(a, dtype=torch.float64)(red_pose, betas, trans)
    torch.testing.assert_close(red.vertices, src.vertices, atol=1e-12, rtol=0)
    torch.testing.assert_close(red.joints[:, :22], src.joints[:, :22], atol=1e-12, rtol=0)


def test_smpl_npz_round_trip_and_variants(toy, tmp_path):
    p = write_smplx_npz(toy, tmp_path / "toy.npz")
    a = load_body_arrays(p)
    assert a.digest == toy.digest and a.model_id == "toy-smpl24" and a.meta["licence"]
    assert a.v_template.dtype == np.float64 and not a.v_template.flags.writeable
    assert load_body_arrays(p) is a                       # cached per file
    # no names / ids: SMPL names, id from the file name; posedirs in smplx's flattened (P, 3V) layout
    raw = entries(toy)
    raw["posedirs"] = toy.posedirs.transpose(2, 0, 1).reshape(207, -1)
    raw["kintree_table"] = raw["kintree_table"].astype(np.int64)
    raw["kintree_table"][0, 0] = -1
    np.savez(tmp_path / "SMPL_NEUTRAL.npz", **raw)
    b = load_body_arrays(tmp_path / "SMPL_NEUTRAL.npz")
    assert b.digest == toy.digest and b.model_id == "smpl-SMPL_NEUTRAL" and b.joint_names == SMPL_JOINT_NAMES
    # a pickled scipy sparse J_regressor inside the npz is read through the restricted unpickler
    raw = entries(toy)
    raw["J_regressor"] = np.array(sp.csc_matrix(toy.J_regressor), dtype=object)
    np.savez(tmp_path / "sparse.npz", **raw)
    assert load_body_arrays(tmp_path / "sparse.npz").digest == toy.digest


def test_num_betas_truncates_the_shape_space(toy, tmp_path):
    p = write_smplx_npz(toy, tmp_path / "toy.npz")
    m = load_body_model(p, num_betas=3)
    assert m.num_betas == 3 and m.digest != toy.digest and "num_betas=3" in m.arrays.meta["dropped"][-1]
    with pytest.raises(UserInputError, match="num_betas must lie in 1..10"):
        load_body_model(p, num_betas=11)


def test_default_model_from_its_path(toy, tmp_path, monkeypatch):
    raw = {k: (v.astype(np.float32) if v.dtype == np.float64 else v) for k, v in entries(toy).items()}
    raw["kintree_table"] = kintree(toy.parents).astype(np.int64)
    raw["kintree_table"][0, 0] = -1
    raw.update(joint_names=np.array(toy.joint_names), model_id=np.array("default-test"),
               meta_json=np.array(json.dumps({"licence": "CC0 + Apache-2.0 (test)"})))
    path = tmp_path / "anny_smpl24.npz"
    np.savez(path, **raw)
    monkeypatch.setattr(loaders, "DEFAULT_MODEL_PATH", path)
    a = load_body_arrays("default")
    assert a.model_id == "default-test" and a.meta["licence"].startswith("CC0") and a.meta["format"] == "default"
    assert a.shapedirs.dtype == np.float64
    np.testing.assert_allclose(a.v_template, toy.v_template, atol=1e-6)
    m = load_body_model(dtype=torch.float64)
    assert m.model_id == "default-test" and m.dtype == torch.float64
    monkeypatch.setattr(loaders, "DEFAULT_MODEL_PATH", tmp_path / "absent.npz")
    with pytest.raises(NotFoundError, match="default body model is not installed"):
        load_body_arrays("default")


# -- official-style SMPL pickles --------------------------------------------------------------------
class _FakeChumpy:
    """Registers a fake `chumpy` package only while a test file is being written."""

    def __enter__(self):
        ch_mod = types.ModuleType("chumpy.ch")
        ops_mod = types.ModuleType("chumpy.ch_ops")
        Ch = type("Ch", (), {"__module__": "chumpy.ch"})
        add = type("add", (), {"__module__": "chumpy.ch_ops"})
        ch_mod.Ch, ops_mod.add = Ch, add
        pkg = types.ModuleType("chumpy")
        pkg.ch, pkg.ch_ops = ch_mod, ops_mod
        self.names = {"chumpy": pkg, "chumpy.ch": ch_mod, "chumpy.ch_ops": ops_mod}
        sys.modules.update(self.names)
        self.Ch, self.add = Ch, add
        return self

    def ch(self, value):
        obj = self.Ch.__new__(self.Ch)   # the state a real Ch pickles: its __dict__ minus the caches
        obj.__dict__.update({"x": value, "_dirty_vars": set(), "_itr": None, "_depends_on_deps": {},
                             "_make_dense": False, "_make_sparse": False})
        return obj

    def expression(self):
        obj = self.add.__new__(self.add)
        obj.__dict__.update({"a": self.ch(np.ones(3)), "b": self.ch(np.ones(3)), "_dirty_vars": set()})
        return obj

    def __exit__(self, *exc):
        for n in self.names:
            sys.modules.pop(n, None)


class Py2Pickler(pickle._Pickler):
    """Writes what Python 2 cPickle wrote: str and bytes as BINSTRING (read back via latin1)."""

    dispatch = pickle._Pickler.dispatch.copy()

    def save_py2_str(self, obj):
        data = obj.encode("utf-8") if isinstance(obj, str) else obj
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)
        self.memoize(obj)

    dispatch[bytes] = save_py2_str
    dispatch[str] = save_py2_str


def py2_pickle(obj) -> bytes:
    buf = __import__("io").BytesIO()
    Py2Pickler(buf, protocol=2).dump(obj)
    # module paths as 2015-era numpy / scipy named them
    return buf.getvalue().replace(b"numpy._core.", b"numpy.core.").replace(b"scipy.sparse._csc\n", b"scipy.sparse.csc\n")


def write_smpl_pkl(path, toy, *, shapedirs_expression=False, sparse_in_ch=False, extra=None):
    with _FakeChumpy() as fake:
        d = {"v_template": fake.ch(toy.v_template), "weights": toy.weights, "posedirs": toy.posedirs,
             "shapedirs": fake.expression() if shapedirs_expression else fake.ch(toy.shapedirs),
             "J_regressor": sp.csc_matrix(toy.J_regressor), "kintree_table": kintree(toy.parents),
             "f": toy.faces.astype(np.uint32), "bs_style": "lbs", "bs_type": "lrotmin",
             "J": fake.expression(),   # an unused chumpy expression must not stop the load
             "vert_sym_idxs": np.arange(toy.num_vertices)}
        if sparse_in_ch:
            d["J_regressor"] = fake.ch(d["J_regressor"])
        d.update(extra or {})
        path.write_bytes(py2_pickle(d))
    assert "chumpy" not in sys.modules


def test_smpl_pkl_with_chumpy_objects_loads_without_chumpy(toy, tmp_path):
    p = tmp_path / "basicModel_neutral_lbs_10_207_0_v1.0.0.pkl"
    write_smpl_pkl(p, toy)
    a = load_body_arrays(p)
    assert a.digest == toy.digest and a.meta["format"] == "smpl-pkl" and a.meta["layout"] == "smpl"
    assert a.model_id == "smpl-basicModel_neutral_lbs_10_207_0_v1.0.0"
    assert "chumpy" not in sys.modules
    write_smpl_pkl(tmp_path / "ch_sparse.pkl", toy, sparse_in_ch=True)   # a Ch holding the sparse regressor
    assert load_body_arrays(tmp_path / "ch_sparse.pkl").digest == toy.digest


def test_smpl_pkl_with_an_old_scipy_sparse_state(toy, tmp_path):
    m = sp.csc_matrix(toy.J_regressor)
    state = dict(m.__dict__)
    state["shape"] = state.pop("_shape")               # how some old scipy versions named it
    old = sp.csc_matrix.__new__(sp.csc_matrix)
    old.__dict__.update(state)
    p = tmp_path / "old.pkl"
    write_smpl_pkl(p, toy, extra={"J_regressor": old})
    assert load_body_arrays(p).digest == toy.digest


def test_smpl_pkl_refuses_what_it_cannot_or_must_not_load(toy, tmp_path):
    p = tmp_path / "expr.pkl"
    write_smpl_pkl(p, toy, shapedirs_expression=True)
    with pytest.raises(BodyModelFormatError, match="shapedirs.*chumpy expression"):
        load_body_arrays(p)

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo should-not-run",))

    p = tmp_path / "evil.pkl"
    p.write_bytes(pickle.dumps({"v_template": Evil()}, protocol=2))
    with pytest.raises(BodyModelFormatError, match="refusing to load object"):
        load_body_arrays(p)
    p = tmp_path / "dqs.pkl"
    write_smpl_pkl(p, toy, extra={"bs_style": "dqbs"})
    with pytest.raises(BodyModelFormatError, match="dqbs"):
        load_body_arrays(p)


# -- damaged and wrong files -------------------------------------------------------------------------
def _damaged_files(toy, tmp_path):
    good_npz = write_smplx_npz(toy, tmp_path / "good.npz").read_bytes()
    write_smpl_pkl(tmp_path / "good.pkl", toy)
    good_pkl = (tmp_path / "good.pkl").read_bytes()
    flipped = bytearray(good_npz)
    flipped[len(flipped) // 3] ^= 0xFF
    cases = {
        "truncated.npz": good_npz[: len(good_npz) // 2],
        "crc.npz": bytes(flipped),
        "text.npz": b"hello, not a zip\n",
        "empty.pkl": b"",
        "truncated.pkl": good_pkl[: len(good_pkl) // 2],
        "text.pkl": b"v_template = [1, 2, 3]\n",
        "list.pkl": pickle.dumps([1, 2, 3], protocol=2),
    }
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
    raw = entries(toy)
    variants = {
        "missing.npz": {k: v for k, v in raw.items() if k != "weights"},
        "nan.npz": {**raw, "v_template": np.where(np.arange(toy.num_vertices)[:, None] == 5, np.nan, toy.v_template)},
        "weights.npz": {**raw, "weights": toy.weights[:, :23]},
        "joints.npz": {**raw, "kintree_table": kintree(list(toy.parents) + [0])},
        "tree.npz": {**raw, "kintree_table": kintree([-1] + [0] * 23)},
        "strings.npz": {**raw, "v_template": np.array(["a", "b"])},
    }
    for name, arrs in variants.items():
        np.savez(tmp_path / name, **arrs)
    (tmp_path / "model.obj").write_text("v 0 0 0\n")
    return [*cases, *variants, "model.obj"]


def test_damaged_or_wrong_files_give_one_line_format_errors(toy, tmp_path):
    for name in _damaged_files(toy, tmp_path):
        with pytest.raises(BodyModelFormatError) as info:
            load_body_arrays(tmp_path / name)
        msg = str(info.value)
        assert name in msg and "\n" not in msg, msg
    with pytest.raises(MissingFileError):
        load_body_arrays(tmp_path / "nope.pkl")
    with pytest.raises(BodyModelFormatError, match="not a file"):
        load_body_arrays(tmp_path)


# -- the CLI -----------------------------------------------------------------------------------------
def test_cli_body_info(toy, tmp_path, capsys):
    p = write_smplx_npz(toy, tmp_path / "toy.npz")
    assert cli.main(["body", "info", "--body-model", str(p), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["vertices"] == toy.num_vertices and info["joints"] == 24 and info["betas"] == 10
    assert info["digest"] == toy.digest and info["pose_blend_shapes"] is True
    assert 1.7 < info["height_m"] < 1.8 and info["licence"].startswith("synthetic")
    assert cli.main(["body", "info", "--body-model", str(p)]) == 0
    out = capsys.readouterr().out
    assert "height at beta=0" in out and toy.digest in out
    assert cli.main(["body", "info", "--body-model", str(tmp_path / "missing.npz")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "missing.npz" in err and "Traceback" not in err
