"""Motion-capture file formats: BVH (parse tree, compiler, writer) and ASF/AMC, all loading to :class:`Mocap`;
glTF 2.0 skinned characters (:func:`load_gltf` -> :class:`GltfAsset`, :func:`save_gltf`)."""

from __future__ import annotations

from loci_ecs.io.asfamc import AsfAmcError, load_asf_amc
from loci_ecs.io.bvh import BvhDocument, BvhEndSite, BvhError, BvhJoint, load_bvh, mocap_to_document, save_bvh
from loci_ecs.io.errors import MocapFileError
from loci_ecs.io.gltf import GltfAsset, GltfError, load_gltf, save_gltf
from loci_ecs.io.mocap import Mocap

__all__ = [
    "AsfAmcError", "BvhDocument", "BvhEndSite", "BvhError", "BvhJoint", "GltfAsset", "GltfError", "Mocap",
    "MocapFileError", "load_asf_amc", "load_bvh", "load_gltf", "mocap_to_document", "save_bvh", "save_gltf",
]
