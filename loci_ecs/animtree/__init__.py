"""Anim-trees: node specs, compiled templates and their batched evaluation."""

from __future__ import annotations

from loci_ecs.animtree.spec import Additive, Blend, BlendSpace1D, Clip, Mask, Node, Sequence, Stage, TimeScale, Tree
from loci_ecs.animtree.template import AnimState, Template, TreeError, compile_tree, evaluate

__all__ = ["Additive", "AnimState", "Blend", "BlendSpace1D", "Clip", "Mask", "Node", "Sequence", "Stage", "Template",
           "TimeScale", "Tree", "TreeError", "compile_tree", "evaluate"]
