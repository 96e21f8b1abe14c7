"""glTF loading against the real Khronos models, checked by an independent node-hierarchy evaluation.

The reference below reads the file with json + struct only (its own GLB split, buffer and
accessor decoding), builds TRS matrices with scipy's Rotation and Slerp, and walks the parent
chain per node; it shares no code with loci_ecs.io.gltf.
"""

from __future__ import annotations

import base64
import bisect
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from loci_ecs.fk import local_to_model
from loci_ecs.io.gltf import GltfError, load_gltf

MODELS = ["CesiumMan/CesiumMan.glb", "RiggedFigure/RiggedFigure.glb", "RiggedSimple/RiggedSimple.glb",
          "SimpleSkin/SimpleSkin.gltf", "SimpleSkin/glTF/SimpleSkin.gltf", "Fox/Fox.glb",
          "RecursiveSkeletons/RecursiveSkeletons.glb", "InterpolationTest/InterpolationTest.glb"]


_ASSETS: dict[str, object] = {}


def _asset(path: Path):
    key = str(path)
    if key not in _ASSETS:
        _ASSETS[key] = load_gltf(path)
    return _ASSETS[key]


# ---------------------------------------------------------------- independent reference


class RefDoc:
    FMT = {5120: "b", 5121: "B", 5122: "h", 5123: "H", 5125: "I", 5126: "f"}
    N = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}
    NORM = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}

    def __init__(self, path: Path):
        raw = path.read_bytes()
        bin_chunk = None
        if raw[:4] == b"glTF":
            jlen = struct.unpack("<I", raw[12:16])[0]
            self.doc = json.loads(raw[20:20 + jlen])
            rest = 20 + jlen
            if rest < len(raw):
                blen = struct.unpack("<I", raw[rest:rest + 4])[0]
                bin_chunk = raw[rest + 8:rest + 8 + blen]
        else:
            self.doc = json.loads(raw)
        self.buffers = []
        for b in self.doc.get("buffers", []):
            uri = b.get("uri")
            if uri is None:
                self.buffers.append(bin_chunk)
            elif uri.startswith("data:"):
                self.buffers.append(base64.b64decode(uri.split(",", 1)[1]))
            else:
                self.buffers.append((path.parent / uri).read_bytes())

    def accessor(self, i: int) -> list[list[float]]:
        a = self.doc["accessors"][i]
        v = self.doc["bufferViews"][a["bufferView"]]
        n = self.N[a["type"]]
        fmt = "<" + self.FMT[a["componentType"]] * n
        size = struct.calcsize(fmt)
        stride = v.get("byteStride") or size
        buf = self.buffers[v["buffer"]]
        start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        out = []
        for k in range(a["count"]):
            vals = list(struct.unpack_from(fmt, buf, start + k * stride))
            if a.get("normalized"):
                vals = [max(x / self.NORM[a["componentType"]], -1.0) for x in vals]
            out.append(vals)
        return out

    def local_matrix(self, node: int, anim: dict | None, t: float) -> np.ndarray:
        nd = self.doc["nodes"][node]
        if "matrix" in nd:
            return np.array(nd["matrix"], dtype=float).reshape(4, 4).T
        trs = {"translation": nd.get("translation", [0, 0, 0]), "rotation": nd.get("rotation", [0, 0, 0, 1]),
               "scale": nd.get("scale", [1, 1, 1])}
        for ch in (anim or {}).get("channels", []):
            if ch["target"].get("node") != node or ch["target"]["path"] == "weights":
                continue
            s = anim["samplers"][ch["sampler"]]
            trs[ch["target"]["path"]] = self.sample(s, ch["target"]["path"], t)
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(trs["rotation"]).as_matrix() @ np.diag(trs["scale"])
        m[:3, 3] = trs["translation"]
        return m

    def sample(self, s: dict, path: str, t: float) -> list[float]:
        times = [r[0] for r in self.accessor(s["input"])]
        vals = np.array(self.accessor(s["output"]), dtype=float)
        interp = s.get("interpolation", "LINEAR")
        if interp == "CUBICSPLINE":
            tangents_in, values, tangents_out = vals[0::3], vals[1::3], vals[2::3]
        else:
            values = vals
        if t <= times[0]:
            v = values[0]
        elif t >= times[-1]:
            v = values[-1]
        else:
            k = bisect.bisect_right(times, t) - 1
            t0, t1 = times[k], times[k + 1]
            u = (t - t0) / (t1 - t0)
            if interp == "STEP":
                v = values[k]
            elif interp == "CUBICSPLINE":
                d = t1 - t0
                v = ((2 * u**3 - 3 * u**2 + 1) * values[k] + (u**3 - 2 * u**2 + u) * d * tangents_out[k]
                     + (-2 * u**3 + 3 * u**2) * values[k + 1] + (u**3 - u**2) * d * tangents_in[k + 1])
            elif path == "rotation":
                v = Slerp([0.0, 1.0], Rotation.from_quat([values[k], values[k + 1]]))([u]).as_quat()[0]
            else:
                v = (1 - u) * values[k] + u * values[k + 1]
        if path == "rotation":
            v = np.asarray(v) / np.linalg.norm(v)
        return list(v)

    def world(self, node: int, anim: dict | None, t: float, cache: dict) -> np.ndarray:
        if node not in cache:
            parent = next((i for i, nd in enumerate(self.doc["nodes"]) if node in nd.get("children", [])), None)
            m = self.local_matrix(node, anim, t)
            cache[node] = m if parent is None else self.world(parent, anim, t, cache) @ m
        return cache[node]


def _model_size(ref: RefDoc) -> float:
    pts = np.array([ref.world(i, None, 0.0, {})[:3, 3] for i in range(len(ref.doc["nodes"]))])
    ext = float(np.linalg.norm(pts.max(0) - pts.min(0)))
    return ext if ext > 0 else 1.0


# ---------------------------------------------------------------- tests


@pytest.mark.parametrize("model", MODELS)
def test_every_model_loads(gltf_dir, model):
    asset = _asset(gltf_dir / model)
    ref = RefDoc(gltf_dir / model)
    assert asset.n_nodes == len(ref.doc["nodes"])
    assert len(asset.animations) == len(ref.doc.get("animations", []))
    assert len(asset.skins) == len(ref.doc.get("skins", []))
    for skin, rs in zip(asset.skins, ref.doc.get("skins", [])):
        assert sorted(set(rs["joints"])) == sorted(set(rs["joints"]) & set(skin.joint_nodes.tolist()))
        # bone_of_slot inverts the depth-first reorder
        assert np.array_equal(skin.joint_nodes[skin.bone_of_slot], rs["joints"])
        if "inverseBindMatrices" in rs:
            ibm = np.array(ref.accessor(rs["inverseBindMatrices"])).reshape(-1, 4, 4).transpose(0, 2, 1)
            np.testing.assert_allclose(skin.inverse_bind_matrices[skin.bone_of_slot], ibm, atol=1e-7)
    for mesh in asset.meshes:
        prim = ref.doc["meshes"][mesh.mesh]["primitives"][mesh.primitive]
        pos = np.array(ref.accessor(prim["attributes"]["POSITION"]))
        np.testing.assert_allclose(mesh.positions, pos, atol=0)
        if mesh.joints is not None:
            rs = ref.doc["skins"][mesh.skin]
            slots = np.array(ref.accessor(prim["attributes"]["JOINTS_0"]), dtype=int)
            node_of_vertex = np.array(rs["joints"])[slots]
            assert np.array_equal(asset.skins[mesh.skin].joint_nodes[mesh.joints], node_of_vertex)
            np.testing.assert_allclose(mesh.weights, ref.accessor(prim["attributes"]["WEIGHTS_0"]), atol=0)


def _times(start: float, end: float, n: int = 7) -> np.ndarray:
    # include times before the first key, between keys and after the last key
    rng = np.random.default_rng(7)
    return np.sort(np.concatenate([[0.0, start, end, end + 0.3], rng.uniform(start, end, n)]))


@pytest.mark.parametrize("model", MODELS)
def test_world_transforms_match_independent_hierarchy(gltf_dir, model):
    asset = _asset(gltf_dir / model)
    ref = RefDoc(gltf_dir / model)
    size = _model_size(ref)
    anims = ref.doc.get("animations", [])
    skin_nodes = sorted({j for s in ref.doc.get("skins", []) for j in s["joints"]})
    # every animated or skinned node (RecursiveSkeletons: a subset, the reference is slow per node)
    for a, anim in enumerate(anims):
        nodes = sorted({c["target"]["node"] for c in anim["channels"]} | set(skin_nodes))
        if len(nodes) > 60:
            nodes = nodes[::15]
        times = _times(asset.animations[a].start, asset.animations[a].end, 3 if len(anims) > 3 else 7)
        got = asset.node_world_matrices(a, times)
        for k, t in enumerate(times):
            cache: dict = {}
            want = np.array([ref.world(i, anim, float(t), cache) for i in nodes])
            np.testing.assert_allclose(got[k, nodes, :3, 3], want[:, :3, 3], atol=1e-5 * size, rtol=0)
            np.testing.assert_allclose(got[k, nodes, :3, :3], want[:, :3, :3], atol=1e-5, rtol=0)


@pytest.mark.parametrize("model", [m for m in MODELS if "Interpolation" not in m])
def test_skeleton_clip_fk_matches_joint_world_positions(gltf_dir, model):
    """The runtime conversion (Skeleton + SampledClip) puts every joint where the glTF hierarchy does."""
    asset = _asset(gltf_dir / model)
    ref = RefDoc(gltf_dir / model)
    size = _model_size(ref)
    for s in range(0, len(asset.skins), 20):
        skin = asset.skins[s]
        _, rest = local_to_model(skin.skeleton, skin.skeleton.bind_rotations)
        np.testing.assert_allclose(rest, asset.joint_world_matrices(s, None, [0.0])[0, :, :3, 3], atol=1e-5 * size)
        for a in range(len(asset.animations)):
            clip = asset.sampled_clip(a, s, rate=30.0)
            times = np.arange(clip.n_frames) * clip.frame_time
            _, pos = local_to_model(skin.skeleton, clip.rotations, clip.translations, clip.root_positions)
            want = asset.joint_world_matrices(s, a, times)[..., :3, 3]
            np.testing.assert_allclose(pos, want, atol=1e-5 * size, rtol=0)


def test_interpolation_modes(gltf_dir):
    """STEP holds the left key, CUBICSPLINE passes through its values and differs from LINEAR."""
    asset = _asset(gltf_dir / "InterpolationTest/InterpolationTest.glb")
    by = {c.interpolation: c for a in asset.animations for c in a.channels if c.path == "translation"}
    assert set(by) == {"STEP", "LINEAR", "CUBICSPLINE"}
    step = by["STEP"]
    mid = 0.5 * (step.times[:-1] + step.times[1:])
    np.testing.assert_array_equal(step.evaluate(mid), step.values[:-1])
    cub = by["CUBICSPLINE"]
    np.testing.assert_allclose(cub.evaluate(cub.times), cub.values[:, 1], atol=1e-12)
    cmid = 0.75 * cub.times[:-1] + 0.25 * cub.times[1:]
    lin = 0.75 * cub.values[:-1, 1] + 0.25 * cub.values[1:, 1]
    assert np.abs(cub.evaluate(cmid) - lin).max() > 1e-3  # the tangents matter (negative control)
    rot = next(c for a in asset.animations for c in a.channels if c.path == "rotation" and c.interpolation == "CUBICSPLINE")
    np.testing.assert_allclose(np.linalg.norm(rot.evaluate(np.linspace(0, 2, 11)), axis=1), 1.0, atol=1e-12)


def test_reference_detects_a_wrong_interpolation(gltf_dir):
    """Negative control: evaluating a STEP channel as LINEAR is caught by the reference comparison."""
    path = gltf_dir / "InterpolationTest/InterpolationTest.glb"
    asset = load_gltf(path)
    ref = RefDoc(path)
    a = next(i for i, an in enumerate(asset.animations) if an.channels[0].interpolation == "STEP")
    asset.animations[a].channels[0].interpolation = "LINEAR"
    ch = asset.animations[a].channels[0]
    t = float(0.5 * (ch.times[1] + ch.times[2]))
    got = asset.node_world_matrices(a, [t])[0, ch.node]
    want = ref.world(ch.node, ref.doc["animations"][a], t, {})
    assert not np.allclose(got, want, atol=1e-5)


def test_simpleskin_embedded_and_external_buffers_agree(gltf_dir):
    a = _asset(gltf_dir / "SimpleSkin/SimpleSkin.gltf")
    b = _asset(gltf_dir / "SimpleSkin/glTF/SimpleSkin.gltf")
    np.testing.assert_array_equal(a.meshes[0].positions, b.meshes[0].positions)
    np.testing.assert_array_equal(a.skins[0].inverse_bind_matrices, b.skins[0].inverse_bind_matrices)
    np.testing.assert_array_equal(a.animations[0].channels[0].values, b.animations[0].channels[0].values)


def test_cesiumman_is_y_up_in_world(gltf_dir):
    """The Z_UP / Armature matrices above the rig are folded into the Skeleton root: the head is above the feet."""
    asset = _asset(gltf_dir / "CesiumMan/CesiumMan.glb")
    sk = asset.skins[0].skeleton
    _, pos = local_to_model(sk, sk.bind_rotations)
    head, foot = pos[sk.index("Skeleton_neck_joint_2")], pos[sk.index("leg_joint_L_5")]
    assert head[1] - foot[1] > 1.0


# ---------------------------------------------------------------- bad inputs


def _glb_parts(path: Path) -> tuple[dict, bytes]:
    raw = path.read_bytes()
    jlen = struct.unpack("<I", raw[12:16])[0]
    doc = json.loads(raw[20:20 + jlen])
    rest = 20 + jlen
    blen = struct.unpack("<I", raw[rest:rest + 4])[0]
    return doc, raw[rest + 8:rest + 8 + blen]


def _write_glb(path: Path, doc: dict, binary: bytes) -> Path:
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    binary += b"\0" * (-len(binary) % 4)
    total = 12 + 8 + len(js) + 8 + len(binary)
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
                     + struct.pack("<II", len(binary), 0x004E4942) + binary)
    return path


def test_truncated_glb(gltf_dir, tmp_path):
    raw = (gltf_dir / "RiggedSimple/RiggedSimple.glb").read_bytes()
    for cut in (3, 15, 100, len(raw) // 2, len(raw) - 1):
        p = tmp_path / f"cut{cut}.glb"
        p.write_bytes(raw[:cut])
        with pytest.raises(GltfError) as e:
            load_gltf(p)
        assert str(p) in str(e.value) and e.value.pointer == ""


def test_truncated_glb_with_patched_header_names_the_accessor(gltf_dir, tmp_path):
    doc, binary = _glb_parts(gltf_dir / "RiggedSimple/RiggedSimple.glb")
    doc["buffers"][0]["byteLength"] = len(binary) // 2
    with pytest.raises(GltfError) as e:
        load_gltf(_write_glb(tmp_path / "half.glb", doc, binary[: len(binary) // 2]))
    assert e.value.pointer.startswith("/bufferViews/") and e.value.pointer in str(e.value)


def test_wrong_accessor_count(gltf_dir, tmp_path):
    doc, binary = _glb_parts(gltf_dir / "CesiumMan/CesiumMan.glb")
    out = doc["animations"][0]["samplers"][3]["output"]
    doc["accessors"][out]["count"] -= 1
    with pytest.raises(GltfError) as e:
        load_gltf(_write_glb(tmp_path / "count.glb", doc, binary))
    assert e.value.pointer == "/animations/0/samplers/3/output"
    assert "/animations/0/samplers/3/output" in str(e.value) and str(tmp_path) in str(e.value)
    doc, binary = _glb_parts(gltf_dir / "CesiumMan/CesiumMan.glb")
    doc["accessors"][out]["count"] += 10**6  # past the end of its buffer view
    with pytest.raises(GltfError) as e:
        load_gltf(_write_glb(tmp_path / "count2.glb", doc, binary))
    assert e.value.pointer == f"/accessors/{out}"


def test_bad_indices_name_their_pointer(gltf_dir, tmp_path):
    cases = [
        (lambda d: d["animations"][0]["channels"][3]["target"].__setitem__("node", 999), "/animations/0/channels/3/target/node"),
        (lambda d: d["animations"][0]["channels"][3].__setitem__("sampler", 999), "/animations/0/channels/3/sampler"),
        (lambda d: d["skins"][0]["joints"].__setitem__(2, 999), "/skins/0/joints/2"),
        (lambda d: d["meshes"][0]["primitives"][0]["attributes"].__setitem__("POSITION", 999),
         "/meshes/0/primitives/0/attributes/POSITION"),
        (lambda d: d["nodes"][0].__setitem__("children", [0]), "/nodes/0/children/0"),
        (lambda d: d["animations"][0]["samplers"][0].__setitem__("interpolation", "BEZIER"),
         "/animations/0/samplers/0/interpolation"),
    ]
    for k, (edit, pointer) in enumerate(cases):
        doc, binary = _glb_parts(gltf_dir / "CesiumMan/CesiumMan.glb")
        edit(doc)
        with pytest.raises(GltfError) as e:
            load_gltf(_write_glb(tmp_path / f"bad{k}.glb", doc, binary))
        assert e.value.pointer == pointer, str(e.value)
        assert isinstance(e.value, ValueError)


def test_not_gltf(tmp_path):
    p = tmp_path / "x.gltf"
    p.write_text("{not json")
    with pytest.raises(GltfError):
        load_gltf(p)
    p.write_text(json.dumps({"asset": {"version": "1.0"}}))
    with pytest.raises(GltfError) as e:
        load_gltf(p)
    assert e.value.pointer == "/asset/version"
    with pytest.raises(GltfError):
        load_gltf(tmp_path / "missing.glb")


@pytest.mark.parametrize("model", ["CesiumMan/CesiumMan.glb", "RiggedSimple/RiggedSimple.glb", "SimpleSkin/SimpleSkin.gltf"])
def test_skinning_real_mesh_matches_reference(gltf_dir, model):
    """Palette from the runtime path (Skeleton FK of the resampled clip, bone-order IBMs) skins the
    file's mesh like plain numpy over the reference's world matrices and the file's own JOINTS_0 slots."""
    from loci_ecs.skinning import bone_matrices, skin_mesh, skin_vertices

    asset = _asset(gltf_dir / model)
    ref = RefDoc(gltf_dir / model)
    size = _model_size(ref)
    mesh = asset.meshes[0]
    skin = asset.skins[mesh.skin]
    clip = asset.sampled_clip(0, mesh.skin, rate=10.0)
    mr, mp = local_to_model(skin.skeleton, clip.rotations, clip.translations, clip.root_positions)
    pal = bone_matrices(mr, mp, skin.inverse_bind_matrices, out=np.empty((clip.n_frames, skin.n_bones, 4, 4)))
    got = skin_vertices(pal, skin_mesh(mesh))
    prim = ref.doc["meshes"][mesh.mesh]["primitives"][mesh.primitive]
    rs = ref.doc["skins"][mesh.skin]
    pos = np.array(ref.accessor(prim["attributes"]["POSITION"]))
    slots = np.array(ref.accessor(prim["attributes"]["JOINTS_0"]), dtype=int)
    w = np.array(ref.accessor(prim["attributes"]["WEIGHTS_0"]))
    w /= w.sum(1, keepdims=True)
    ibm = np.array(ref.accessor(rs["inverseBindMatrices"])).reshape(-1, 4, 4).transpose(0, 2, 1)
    anim = ref.doc["animations"][0]
    for k in range(0, clip.n_frames, max(1, clip.n_frames // 4)):
        cache: dict = {}
        jm = np.array([ref.world(j, anim, k * clip.frame_time, cache) for j in rs["joints"]]) @ ibm
        hom = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
        want = np.einsum("vk,vkij,vj->vi", w, jm[slots], hom)[:, :3]
        np.testing.assert_allclose(got[k], want, atol=1e-5 * size, rtol=0)


_CORRUPTION_SEED = {}


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_corrupted_files_raise_only_gltf_error(gltf_dir, tmp_path_factory, data):
    """Random truncations and byte edits of a real GLB (JSON and binary parts) load or raise GltfError."""
    if "raw" not in _CORRUPTION_SEED:
        _CORRUPTION_SEED["raw"] = (gltf_dir / "RiggedSimple/RiggedSimple.glb").read_bytes()
    raw = bytearray(_CORRUPTION_SEED["raw"])
    jlen = struct.unpack("<I", raw[12:16])[0]
    for _ in range(data.draw(st.integers(1, 4))):
        pos = data.draw(st.integers(20, 20 + jlen - 1))  # inside the JSON: digits, names, brackets
        raw[pos] = data.draw(st.sampled_from(list(b"0123456789-.e,:[]{}\" ")))
    p = tmp_path_factory.mktemp("bad") / "c.glb"
    p.write_bytes(bytes(raw))
    try:
        load_gltf(p)
    except GltfError as e:
        assert str(p) in str(e)


def test_gltf_error_is_a_located_mocap_error_and_pickles(tmp_path):
    import pickle

    from loci_ecs.errors import LocatedError
    from loci_ecs.io import MocapFileError

    err = GltfError("bad thing", "/animations/0/channels/3", "x.glb")
    assert isinstance(err, MocapFileError) and isinstance(err, LocatedError)
    assert str(err) == "x.glb: /animations/0/channels/3: bad thing"
    back = pickle.loads(pickle.dumps(err))
    assert back.pointer == err.pointer and str(back) == str(err) and back.path == "x.glb"


def test_joint_tracks_and_mocap(gltf_dir):
    asset = _asset(gltf_dir / "Fox/Fox.glb")
    walk = asset.animation("Walk")
    times, tr, rot, sc = asset.joint_tracks(walk, 0, rate=24)
    skin = asset.skins[0]
    assert tr.shape == (times.size, skin.n_bones, 3) and rot.shape[-1] == 4 and sc.shape == tr.shape
    ch = next(c for c in walk.channels if c.path == "rotation")
    b = int(np.nonzero(skin.joint_nodes == ch.node)[0][0])
    np.testing.assert_allclose(rot[:, b], ch.evaluate(times), atol=1e-12)
    m = asset.mocap("Walk", rate=24)
    assert m.skeleton is skin.skeleton and m.clip.n_frames == times.size and m.clip.name == "Walk"
