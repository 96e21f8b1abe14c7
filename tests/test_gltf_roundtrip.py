"""save_gltf -> load_gltf round trips (BVH corpus, an 8-influence skinned mesh), accessor decoding
of hand-built buffers, and the Khronos validator on what we write (skipped without it)."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from _gltf_validator import validate, validator_module
from loci_ecs.fk import forward_kinematics, local_to_model
from loci_ecs.io import load_bvh
from loci_ecs.io.gltf import GltfMesh, load_gltf, save_gltf
from loci_ecs.io.mocap import Mocap
from loci_ecs.motion.sampled import SampledClip
from loci_ecs.skeleton import Skeleton
from loci_ecs.skinning import bone_matrices, skin_mesh, skin_vertices


def _roundtrip(m: Mocap, path: Path) -> Mocap:
    save_gltf(path, m.skeleton, [m.clip])
    asset = load_gltf(path)
    clip = asset.sampled_clip(0, 0, rate=1.0 / m.clip.frame_time)
    return Mocap(asset.skins[0].skeleton, clip)


def test_bvh_corpus_roundtrip(bvh_dir, tmp_path):
    files = sorted(bvh_dir.glob("*.bvh"))
    assert files
    worst = []
    for f in files:
        m = load_bvh(f)
        back = _roundtrip(m, tmp_path / (f.stem + ".glb"))
        assert back.skeleton.names == m.skeleton.names
        assert back.clip.n_frames == m.clip.n_frames, f.name
        a = forward_kinematics(m)
        b = forward_kinematics(back)
        height = float(np.ptp(a[0, :, 1])) or float(np.linalg.norm(np.ptp(a[0], axis=0))) or 1.0
        err = float(np.abs(a - b).max()) / height
        worst.append((err, f.name))
        assert err < 1e-4, f"{f.name}: {err:.2e} x height"
        np.testing.assert_allclose(np.abs(np.sum(back.clip.rotations * m.clip.rotations, -1)), 1.0, atol=1e-5)
    worst.sort()
    print("worst relative joint error:", worst[-1])


def test_roundtrip_keeps_translations_and_gltf_text(bvh_dir, tmp_path):
    m = load_bvh(bvh_dir / "swat_namespaced_6ch.bvh")  # 6 channels on every joint
    assert m.clip.translations is not None
    back = _roundtrip(m, tmp_path / "six.gltf")  # embedded data URI
    assert back.clip.translations is not None
    np.testing.assert_allclose(back.clip.translations[:, 1:], m.clip.translations[:, 1:], atol=1e-5 * 100)
    np.testing.assert_allclose(forward_kinematics(back), forward_kinematics(m), atol=1e-3)


def test_roundtrip_detects_a_changed_frame(bvh_dir, tmp_path):
    """Negative control: the comparison sees one altered frame."""
    m = load_bvh(bvh_dir / "bvhio_example_2frames.bvh")
    save_gltf(tmp_path / "a.glb", m.skeleton, m.clip)
    rot = m.clip.rotations.copy()
    rot[-1, 1] = Rotation.from_euler("x", 30, degrees=True).as_quat()
    clip = SampledClip(m.clip.frame_time, rot, m.clip.root_positions)
    back = _roundtrip(m, tmp_path / "a.glb")
    assert np.abs(forward_kinematics(back) - forward_kinematics(Mocap(m.skeleton, clip))).max() > 1e-2


def _chain_skeleton(n: int, rng) -> Skeleton:
    parents, path = [-1], [0]  # each new bone hangs under a bone on the current root path: depth first
    for i in range(1, n):
        path = path[: int(rng.integers(1, len(path) + 1))]
        parents.append(path[-1])
        path.append(i)
    offsets = rng.normal(size=(n, 3)) * 0.3
    bind = Rotation.random(n, random_state=int(rng.integers(1 << 30))).as_quat()
    return Skeleton([f"b{i}" for i in range(n)], parents, offsets, bind)


def _ref_world(skel: Skeleton, rot: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """Per-bone world matrices by a plain loop over the parent chain."""
    n = skel.n_bones
    out = np.zeros((n, 4, 4))
    for i in range(n):
        m = np.eye(4)
        m[:3, :3] = Rotation.from_quat(rot[i]).as_matrix()
        m[:3, 3] = trans[i]
        p = skel.parents[i]
        out[i] = m if p < 0 else out[p] @ m
    return out


def test_eight_influences_roundtrip_and_skin(tmp_path):
    rng = np.random.default_rng(3)
    skel = _chain_skeleton(12, rng)
    nv = 200
    joints = np.stack([rng.permutation(12)[:8] for _ in range(nv)]).astype(np.uint16)
    w = rng.random((nv, 8)).astype(np.float32)
    w[:, 6:] *= rng.random((nv, 1)) < 0.5  # some vertices use only 6
    w /= w.sum(1, keepdims=True)
    pos = rng.normal(size=(nv, 3)).astype(np.float32)
    nrm = rng.normal(size=(nv, 3)).astype(np.float32)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    tri = rng.integers(0, nv, size=300).astype(np.uint32)
    mesh = GltfMesh(pos, tri, nrm, joints, w, np.array([0.2, 0.4, 0.6, 1.0]), name="blob")
    f = 6
    rots = Rotation.random(f * 12, random_state=5).as_quat().reshape(f, 12, 4)
    root = rng.normal(size=(f, 3))
    clip = SampledClip(1 / 30, rots, root, name="wiggle")
    save_gltf(tmp_path / "eight.glb", skel, [clip], mesh)
    asset = load_gltf(tmp_path / "eight.glb")
    got = asset.meshes[0]
    assert got.n_influences == 8 and got.skin == 0
    sk = asset.skins[0]
    assert sk.skeleton.names == skel.names  # depth-first already: same bone numbering
    np.testing.assert_array_equal(got.joints, joints)
    np.testing.assert_allclose(got.weights, w, atol=0)
    np.testing.assert_array_equal(got.indices, tri)
    np.testing.assert_allclose(got.base_color, [0.2, 0.4, 0.6, 1.0], atol=1e-7)
    # Skin every frame via the loaded data (FK of the loaded clip, loaded IBMs) ...
    back = asset.sampled_clip(0, 0, rate=30)
    mr, mp = local_to_model(sk.skeleton, back.rotations, back.translations, back.root_positions)
    pal = bone_matrices(mr, mp, sk.inverse_bind_matrices, out=np.empty((f, 12, 4, 4)))
    tables = skin_mesh(got)
    out_n = np.empty((f, nv, 3))
    skinned = skin_vertices(pal, tables, out_normals=out_n)
    # ... against a plain per-vertex loop on the ORIGINAL skeleton and clip (scipy rotations).
    _, rest_pos = local_to_model(skel, skel.bind_rotations)
    rest = _ref_world(skel, skel.bind_rotations, np.vstack([rest_pos[:1], skel.rest_offsets[1:]]))
    for k in range(f):
        world = _ref_world(skel, rots[k], np.vstack([root[k:k + 1], skel.rest_offsets[1:]]))
        palette = world @ np.linalg.inv(rest)
        for v in range(0, nv, 7):
            want = sum(w[v, i] * (palette[joints[v, i]] @ np.append(pos[v], 1.0))[:3] for i in range(8))
            np.testing.assert_allclose(skinned[k, v], want, atol=1e-5)
            nn = sum(w[v, i] * (palette[joints[v, i], :3, :3] @ nrm[v]) for i in range(8))
            np.testing.assert_allclose(out_n[k, v], nn / np.linalg.norm(nn), atol=1e-5)
    # bind pose gives the identity palette: skinning the rest pose reproduces the mesh
    mr0, mp0 = local_to_model(sk.skeleton, sk.skeleton.bind_rotations[None])
    pal0 = bone_matrices(mr0, mp0, sk.inverse_bind_matrices, out=np.empty((1, 12, 4, 4)))
    np.testing.assert_allclose(skin_vertices(pal0, tables)[0], pos, atol=1e-5)
    # negative control: only the first 4 influences is measurably wrong
    four = skin_mesh(pos, joints[:, :4], w[:, :4])
    assert np.abs(skin_vertices(pal, four) - skinned).max() > 1e-2


def test_validator_reports_no_errors(bvh_dir, tmp_path):
    if validator_module() is None:
        pytest.skip("gltf-validator (npm) or node not found; set LOCI_GLTF_VALIDATOR")
    rng = np.random.default_rng(1)
    paths = []
    for name in ("accad_Female1_B03_Walk1.bvh", "cmu_01_01_full.bvh", "swat_namespaced_6ch.bvh", "sl_pose_2frames_49j.bvh"):
        m = load_bvh(bvh_dir / name)
        p = tmp_path / (name + (".gltf" if "swat" in name else ".glb"))
        save_gltf(p, m.skeleton, [m.clip])
        paths.append(p)
    skel = _chain_skeleton(9, rng)
    nv = 30
    j = np.stack([rng.permutation(9)[:8] for _ in range(nv)]).astype(np.uint16)
    w = rng.random((nv, 8)).astype(np.float32)
    w /= w.sum(1, keepdims=True)
    mesh = GltfMesh(rng.normal(size=(nv, 3)).astype(np.float32), np.arange(nv, dtype=np.uint32), None, j, w)
    clip = SampledClip(0.1, Rotation.random(3 * 9, random_state=2).as_quat().reshape(3, 9, 4), np.zeros((3, 3)))
    save_gltf(tmp_path / "mesh.glb", skel, [clip], mesh)
    paths.append(tmp_path / "mesh.glb")
    reports = validate(paths)
    for p in paths:
        issues = reports[str(p)]
        errors = [m for m in issues["messages"] if m["severity"] == 0]
        assert issues["numErrors"] == 0, (p.name, errors)


# ---------------------------------------------------------------- accessor decoding, hand-built

_CT = {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}


def _doc_with(accessors: list[dict], views: list[dict], blob: bytes) -> dict:
    return {"asset": {"version": "2.0"}, "accessors": accessors, "bufferViews": views,
            "buffers": [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64,"
                         + base64.b64encode(blob).decode()}],
            "nodes": [{"name": "n"}], "scenes": [{"nodes": [0]}],
            "animations": [{"samplers": [{"input": 0, "output": 1}],
                            "channels": [{"sampler": 0, "target": {"node": 0, "path": "translation"}}]}]}


@settings(max_examples=40, deadline=None)
@given(ct=st.sampled_from(sorted(_CT)), normalized=st.booleans(), pad=st.integers(0, 3), count=st.integers(1, 6),
       seed=st.integers(0, 2**16))
def test_output_accessor_component_types_stride_normalized(tmp_path_factory, ct, normalized, pad, count, seed):
    """A VEC3 translation output in every component type, with byteStride padding and normalization."""
    if ct in (5125, 5126):  # the spec allows normalized only for 8/16-bit integers
        normalized = False
    rng = np.random.default_rng(seed)
    dt = np.dtype(_CT[ct])
    if dt.kind == "f":
        vals = rng.normal(size=(count, 3)).astype(dt)
    else:
        info = np.iinfo(dt)
        vals = rng.integers(info.min, info.max, size=(count, 3), endpoint=True).astype(dt)
    elem = 3 * dt.itemsize
    stride = (elem + pad * dt.itemsize + 3) // 4 * 4  # strides are multiples of 4
    body = bytearray(stride * count)
    for k in range(count):
        body[k * stride:k * stride + elem] = vals[k].tobytes()
    times = np.arange(count, dtype="<f4")
    blob = times.tobytes() + bytes(body)
    acc = [{"bufferView": 0, "componentType": 5126, "count": count, "type": "SCALAR",
            "min": [0.0], "max": [float(count - 1)]},
           {"bufferView": 1, "componentType": ct, "count": count, "type": "VEC3", "normalized": normalized}]
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": len(times.tobytes())},
             {"buffer": 0, "byteOffset": len(times.tobytes()), "byteLength": len(body), "byteStride": stride}]
    p = tmp_path_factory.mktemp("acc") / "a.gltf"
    p.write_text(json.dumps(_doc_with(acc, views, blob)))
    got = load_gltf(p).animations[0].channels[0].values
    want = vals.astype(np.float64)
    if normalized:
        want = np.maximum(want / {5120: 127, 5121: 255, 5122: 32767, 5123: 65535, 5125: 1}[ct], -1.0)
    np.testing.assert_allclose(got, want, rtol=0, atol=0)


def test_sparse_accessor_and_missing_buffer_view(tmp_path):
    # base: times 0..4; output: no bufferView (zeros) with 2 sparse replacements
    times = np.arange(5, dtype="<f4").tobytes()
    idx = np.array([1, 3], dtype="<u2").tobytes()
    sval = np.array([[1, 2, 3], [4, 5, 6]], dtype="<f4").tobytes()
    blob = times + b"\0" * 4 + idx + sval
    acc = [{"bufferView": 0, "componentType": 5126, "count": 5, "type": "SCALAR", "min": [0], "max": [4]},
           {"componentType": 5126, "count": 5, "type": "VEC3",
            "sparse": {"count": 2, "indices": {"bufferView": 1, "componentType": 5123},
                       "values": {"bufferView": 2}}}]
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": 20}, {"buffer": 0, "byteOffset": 24, "byteLength": 4},
             {"buffer": 0, "byteOffset": 28, "byteLength": 24}]
    p = tmp_path / "s.gltf"
    p.write_text(json.dumps(_doc_with(acc, views, blob)))
    got = load_gltf(p).animations[0].channels[0].values
    want = np.zeros((5, 3))
    want[1], want[3] = [1, 2, 3], [4, 5, 6]
    np.testing.assert_array_equal(got, want)


def test_mat3_with_byte_components_pads_columns(tmp_path):
    """MAT3 of UNSIGNED_BYTE: each 3-byte column starts on a 4-byte boundary (spec data alignment)."""
    from loci_ecs.io.gltf import _Reader, _read_document

    m = np.arange(1, 19, dtype=np.uint8).reshape(2, 3, 3)  # [k, column, row]
    body = b"".join(bytes(col.tolist()) + b"\0" for mat in m for col in mat)
    doc = {"asset": {"version": "2.0"}, "accessors": [{"bufferView": 0, "componentType": 5121, "count": 2, "type": "MAT3"}],
           "bufferViews": [{"buffer": 0, "byteLength": len(body)}],
           "buffers": [{"byteLength": len(body), "uri": "data:application/octet-stream;base64," + base64.b64encode(body).decode()}]}
    p = tmp_path / "m.gltf"
    p.write_text(json.dumps(doc))
    g, b = _read_document(p)
    got = _Reader(g, p, b).accessor(0, "/x")
    np.testing.assert_array_equal(got, m.transpose(0, 2, 1))  # row-major out


def test_glb_struct_layout_written(tmp_path):
    skel = Skeleton(["a", "b"], [-1, 0], [[0, 1, 0], [0, 1, 0]])
    save_gltf(tmp_path / "x.glb", skel, [SampledClip(0.5, np.tile([0, 0, 0, 1.0], (3, 2, 1)), np.zeros((3, 3)))])
    raw = (tmp_path / "x.glb").read_bytes()
    magic, version, length = struct.unpack("<III", raw[:12])
    assert (magic, version, length) == (0x46546C67, 2, len(raw)) and len(raw) % 4 == 0
