"""Anim-trees: node specs, compiled templates and their batched evaluation."""

from __future__ import annotations

from loci_ecs.animtree.spec import Additive, Blend, BlendSpace1D, Clip, Mask, Node, Sequence, Stage, TimeScale, Tree

__all__ = ["Additive", "Blend", "BlendSpace1D", "Clip", "Mask", "Node", "Sequence", "Stage", "TimeScale", "Tree"]
