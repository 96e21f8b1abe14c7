"""Motion-capture file formats: BVH (parse tree, compiler, writer) and ASF/AMC, all loading to :class:`Mocap`."""

from __future__ import annotations

from loci_ecs.io.asfamc import AsfAmcError, load_asf_amc
from loci_ecs.io.bvh import BvhDocument, BvhEndSite, BvhError, BvhJoint, load_bvh, mocap_to_document, save_bvh
from loci_ecs.io.errors import MocapFileError
from loci_ecs.io.mocap import Mocap

__all__ = [
    "AsfAmcError", "BvhDocument", "BvhEndSite", "BvhError", "BvhJoint", "Mocap", "MocapFileError",
    "load_asf_amc", "load_bvh", "mocap_to_document", "save_bvh",
]
