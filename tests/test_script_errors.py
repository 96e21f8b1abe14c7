"""Broken scripts: each raises a ScriptError of the right kind at the right line, nothing else escapes.

Hand-written cases mark the line the error must point at with ``<!--HERE-->``; the hypothesis
cases mutate the seed script (rename or drop elements and attributes, garbage numbers, cut the
text short, swap closing tags) where the offending line is known by construction. The clip
loader is synthetic (no data files needed).
"""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from lxml import etree

from loci_ecs.motion import SampledClip
from loci_ecs.script import (ClipNotFoundError, DefaultClipLoader, ScriptCycleError, ScriptError, ScriptSchemaError,
                             ScriptSyntaxError, ScriptValueError, SkeletonMismatchError, load_script, parse_script,
                             relaxng)
from loci_ecs.skeleton import Skeleton

BONES = ["Hips", "Spine", "Head", "LeftArm", "RightArm", "RightHand", "LeftFoot"]
PARENTS = [-1, 0, 1, 1, 1, 4, 0]
SKEL = Skeleton(BONES, PARENTS, np.ones((len(BONES), 3)))
OTHER_SKEL = Skeleton(["Root", "Chest"], [-1, 0], np.ones((2, 3)))

SEED = """<actor>
  <activities>
    <activity id="montage">
        <sequence loop="true">
          <stage overlap="500"><clip name="female/Female1_D6_CartWheel.bvh"        /></stage>
          <stage overlap="500"><clip name="female/Female1_B01_StandToWalk.bvh"     /></stage>
          <stage overlap="500"><clip name="female/Female1_C05_WalkToRun.bvh"       /></stage>
          <stage overlap="500"><clip name="female/Female1_C11_RunTurnLeft90.bvh"   /></stage>
          <stage overlap="500"><clip name="female/Female1_C20_RunToJumpToWalk.bvh" /></stage>
        </sequence>
    </activity>
  </activities>
</actor>
"""
SEED_LINES = SEED.splitlines()
STAGE_LINES = [5, 6, 7, 8, 9]  # 1-based lines holding <stage><clip/></stage>


def _clip(frames: int = 61) -> SampledClip:  # 2 s
    q = np.zeros((frames, len(BONES), 4))
    q[..., 3] = 1.0
    return SampledClip(1 / 30, q, np.zeros((frames, 3)))


def loader(name, dirs):
    """Any name resolves (2 s long clips), except names with 'missing'; 'other' has another skeleton."""
    if "missing" in name:
        raise ClipNotFoundError(name, [str(d / name) for d in dirs])
    if "explode" in name:
        raise RuntimeError("loader bug")
    if "other" in name:
        q = np.zeros((3, 2, 4))
        q[..., 3] = 1
        return OTHER_SKEL, SampledClip(1 / 30, q, np.zeros((3, 3)))
    return SKEL, _clip()


def parse(text, **kw):
    return parse_script(text, base_dir="/nonexistent-script-dir", clip_loader=loader, **kw)


def test_seed_itself_parses():
    s = parse(SEED)
    assert len(s.activities["montage"].root.stages) == 5


# --- hand-written cases ----------------------------------------------------------------------------
# (id, script, error class, substring the message must contain). The expected line is the one
# holding <!--HERE--> (line 1 when there is none).

A = "<actor>\n<activities><activity id=\"a\">{}</activity></activities>\n</actor>"  # wraps one node, line 2

CASES = [
    ("unclosed", "<actor>\n<activities>\n<activity id='a'><clip name='x'/></activity>\n</activities><!--HERE-->\n",
     ScriptSyntaxError, "ends before <actor> (opened on line 1) is closed"),
    ("mismatched-close", "<actor>\n<activities><activity id='a'><clip name='x'/></activity>\n</activitie><!--HERE-->\n</actor>",
     ScriptSyntaxError, "mismatch"),
    ("empty", "", ScriptSyntaxError, "empty"),
    ("bad-attribute-quoting", "<actor>\n<activities><activity id=a><!--HERE-->\n</activity></activities></actor>",
     ScriptSyntaxError, "Malformed XML"),
    ("entity", "<actor>\n<activities><activity id='a'><clip name='&foo;'/><!--HERE--></activity></activities></actor>",
     ScriptSyntaxError, "foo"),
    ("doctype", "<!DOCTYPE actor [<!ENTITY x 'y'>]><!--HERE-->\n<actor/>", ScriptSyntaxError, "DOCTYPE"),
    ("unknown-root", "<actr><!--HERE-->\n</actr>", ScriptSchemaError, "root element must be <actor>"),
    ("unknown-in-actor", "<actor>\n<paramz/><!--HERE-->\n<activities><activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptSchemaError, "allowed here: <activities>, <define>, <events>, <ik>, <params>"),
    ("unknown-node", A.format("\n<clap name='x'/><!--HERE-->\n"), ScriptSchemaError, "Unknown element <clap>"),
    ("unknown-attribute", A.format("\n<clip name='x' sped='2'/><!--HERE-->\n"), ScriptSchemaError,
     "Unknown attribute 'sped' on <clip>; allowed attributes: id, loop, name, speed, start"),
    ("missing-clip-name", A.format("\n<clip speed='2'/><!--HERE-->\n"), ScriptSchemaError, "required attribute 'name'"),
    ("missing-activity-id", "<actor>\n<activities>\n<activity><!--HERE-->\n<clip name='x'/></activity></activities></actor>",
     ScriptSchemaError, "required attribute 'id'"),
    ("missing-activities", "<actor><!--HERE-->\n<params/>\n</actor>", ScriptSchemaError, "missing its <activities>"),
    ("bad-overlap", A.format("<sequence>\n<stage overlap='fast'><clip name='x'/></stage><!--HERE-->\n</sequence>"),
     ScriptSchemaError, "expected a number, got 'fast'"),
    # libxml2 takes "1e" as a double; the compiler's own check does not
    ("lax-double", A.format("<sequence>\n<stage overlap='1e'><clip name='x'/></stage><!--HERE-->\n</sequence>"),
     ScriptValueError, "Bad number for 'overlap'"),
    ("negative-overlap", A.format("<sequence>\n<stage overlap='-20'><clip name='x'/></stage><!--HERE-->\n</sequence>"),
     ScriptValueError, "between 0 and 3.6e+06 ms"),
    ("nan-fade", "<actor>\n<activities fade='NaN'><!--HERE-->\n<activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptValueError, "finite"),
    ("bad-loop", A.format("\n<sequence loop='yes'><!--HERE-->\n<stage><clip name='x'/></stage></sequence>"),
     ScriptSchemaError, "true or false"),
    ("empty-stage", A.format("<sequence>\n<stage overlap='5'></stage><!--HERE-->\n</sequence>"), ScriptSchemaError,
     "needs a child node element"),
    ("two-nodes", A.format("<clip name='x'/>\n<clip name='y'/><!--HERE-->\n"), ScriptSchemaError, "takes one node element"),
    ("text-in-stage", A.format("<sequence>\n<stage>hello<clip name='x'/></stage><!--HERE-->\n</sequence>"),
     ScriptSchemaError, "Unexpected text 'hello'"),
    ("mask-without-layer", A.format("\n<mask subtree='Spine'><base><clip name='x'/></base></mask><!--HERE-->\n"),
     ScriptSchemaError, "missing its <layer>"),
    ("clip-not-found", A.format("\n<clip name='missing.bvh'/><!--HERE-->\n"), ClipNotFoundError,
     "/nonexistent-script-dir/missing.bvh"),
    ("loader-crash", A.format("\n<clip name='explode.bvh'/><!--HERE-->\n"), ScriptValueError, "loader bug"),
    ("skeleton-mismatch", A.format("<blend weights='1 1'><clip name='a.bvh'/>\n<clip name='other.bvh'/><!--HERE-->\n</blend>"),
     SkeletonMismatchError, "'other.bvh' (other.bvh) has a different skeleton from clip 'a.bvh'"),
    ("cycle-activities", "<actor>\n<activities>\n<activity id='a'><use ref='b'/></activity>\n"
                         "<activity id='b'><speed scale='2'><use ref='a'/></speed></activity><!--HERE-->\n"
                         "</activities></actor>", ScriptCycleError, "activity 'a' -> activity 'b' -> activity 'a'"),
    ("self-cycle", "<actor>\n<define id='loop'><use ref='loop'/></define><!--HERE-->\n"
                   "<activities><activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptCycleError, "define 'loop' -> define 'loop'"),
    ("unknown-use", A.format("\n<use ref='nowhere'/><!--HERE-->\n"), ScriptValueError, "known ids: a"),
    ("undeclared-param", A.format("\n<clip name='x' speed='fast'/><!--HERE-->\n"), ScriptValueError,
     "not declared in <params>"),
    ("vector-param-as-scalar", "<actor><params><param name='w' default='1 2'/></params>\n"
                               "<activities><activity id='a'><clip name='x' speed='w'/><!--HERE-->\n"
                               "</activity></activities></actor>", ScriptValueError, "vector of 2 values"),
    ("blend-weight-count", A.format("\n<blend weights='1 2 3'><clip name='x'/><clip name='y'/></blend><!--HERE-->\n"),
     ScriptValueError, "2 children but 3 weights"),
    ("blend-weights-and-param", "<actor><params><param name='w' default='1 0'/></params>\n<activities><activity id='a'>\n"
                                "<blend weights='1 0' param='w'><!--HERE-->\n<clip name='x'/><clip name='y'/></blend>"
                                "</activity></activities></actor>", ScriptValueError, "got both"),
    ("blendspace-order", "<actor><params><param name='s' default='0'/></params>\n<activities><activity id='a'>\n"
                         "<blendspace param='s' thresholds='0 2 1'><!--HERE-->\n<clip name='x'/><clip name='y'/>"
                         "<clip name='z'/></blendspace></activity></activities></actor>", ScriptValueError,
     "increase strictly"),
    ("mask-unknown-bone", A.format("<mask>\n<bone name='RightHnd'/><!--HERE-->\n<base><clip name='x'/></base>"
                                   "<layer><clip name='y'/></layer></mask>"), ScriptValueError, "Did you mean 'RightHand'"),
    ("mask-both", A.format("\n<mask subtree='Spine'><!--HERE-->\n<bone name='Head'/><base><clip name='x'/></base>"
                           "<layer><clip name='y'/></layer></mask>"), ScriptValueError, "got both"),
    ("event-bone", "<actor>\n<events>\n<event name='hit' clip='x' time='0.5' bone='Tail'/><!--HERE-->\n</events>\n"
                   "<activities><activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptValueError, "No bone named 'Tail'"),
    ("event-time", A.format("\n<clip name='x'><event name='hit' time='4.5'/><!--HERE-->\n</clip>"), ScriptValueError,
     "between 0 and 2 s"),
    ("event-unplayed-clip", "<actor>\n<events>\n<event name='hit' clip='y' time='0.5'/><!--HERE-->\n</events>\n"
                            "<activities><activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptValueError, "which no <clip> in this script plays"),
    ("duplicate-id", "<actor>\n<define id='a'><clip name='x'/></define>\n<activities>\n"
                     "<activity id='a'><clip name='x'/></activity><!--HERE-->\n</activities></actor>",
     ScriptValueError, "used twice"),
    ("duplicate-param", "<actor><params>\n<param name='s' default='0'/>\n<param name='s' default='1'/><!--HERE-->\n"
                        "</params><activities><activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptValueError, "declared twice (first on line 2)"),
    ("param-garbage", "<actor><params>\n<param name='s' default='zero'/><!--HERE-->\n"
                      "</params><activities><activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptSchemaError, "space-separated list of numbers"),
    ("default-activity", "<actor>\n<activities default='run'><!--HERE-->\n"
                         "<activity id='a'><clip name='x'/></activity></activities></actor>",
     ScriptValueError, "activities are ['a']"),
    ("repeated-params", "<actor>\n<params/>\n<params/><!--HERE-->\n<activities><activity id='a'><clip name='x'/>"
                        "</activity></activities></actor>", ScriptSchemaError, "only once inside <actor> (the first is on line 2)"),
    ("repeated-base", A.format("<mask subtree='Spine'><base><clip name='x'/></base>\n<base><clip name='y'/></base><!--HERE-->"
                               "<layer><clip name='y'/></layer></mask>"), ScriptSchemaError, "<base> may appear only once"),
    ("empty-sequence", A.format("\n<sequence loop='true'></sequence><!--HERE-->\n"), ScriptSchemaError,
     "missing its <stage>"),
    ("bad-transition", A.format("<sequence>\n<stage transition='snap'><clip name='x'/></stage><!--HERE-->\n</sequence>"),
     ScriptSchemaError, "expected 'crossfade' or 'inertial', got 'snap'"),
    ("zero-halflife", A.format("<sequence>\n<stage transition='inertial' halflife='0'><clip name='x'/></stage><!--HERE-->"
                               "\n</sequence>"), ScriptValueError, "'halflife' on <stage> to be > 0 ms"),
    ("negative-halflife", A.format("<sequence>\n<stage transition='inertial' halflife='-5'><clip name='x'/></stage>"
                                   "<!--HERE-->\n</sequence>"), ScriptValueError, "between 0 and 10000 ms"),
    ("long-halflife", A.format("<sequence>\n<stage transition='inertial' halflife='2e4'><clip name='x'/></stage>"
                               "<!--HERE-->\n</sequence>"), ScriptValueError, "between 0 and 10000 ms"),
    ("halflife-on-crossfade", A.format("<sequence>\n<stage overlap='50' halflife='80'><clip name='x'/></stage><!--HERE-->"
                                       "\n</sequence>"), ScriptValueError, 'for transition="inertial" only'),
    ("inertial-with-overlap", A.format("<sequence>\n<stage overlap='300' transition='inertial'><clip name='x'/></stage>"
                                       "<!--HERE-->\n</sequence>"), ScriptValueError, "takes no 'overlap'"),
    ("zero-duration", A.format("<sequence>\n<stage duration='0'><clip name='x'/></stage><!--HERE-->\n</sequence>"),
     ScriptValueError, "> 0 ms"),
    # what only the anim-tree compiler knows is reported at the node its path names
    ("overlaps-longer-than-stage", A.format("\n<sequence loop='true'><!--HERE-->\n<stage overlap='1500'><clip name='x'/>"
                                            "</stage><stage overlap='1500'><clip name='y'/></stage></sequence>"),
     ScriptValueError, "Activity 'a' cannot run"),
    ("zero-speed-stage", A.format("<sequence>\n<stage><speed scale='2'>\n<clip name='x' speed='0'/><!--HERE-->\n"
                                  "</speed></stage></sequence>"), ScriptValueError, "non-zero speed"),
    ("start-beyond-clip", A.format("\n<clip name='x' loop='false' start='3'/><!--HERE-->\n"), ScriptValueError,
     "between 0 and 2 s"),
]


def _expected_line(text: str) -> int:
    for i, line in enumerate(text.splitlines(), 1):
        if "<!--HERE-->" in line:
            return i
    return 1


@pytest.mark.parametrize("case_id,text,cls,needle", CASES, ids=[c[0] for c in CASES])
def test_hand_written_broken_script(case_id, text, cls, needle):
    with pytest.raises(ScriptError) as info:
        parse(text, source="broken.xml")
    err = info.value
    assert type(err) is cls, f"{case_id}: {type(err).__name__}: {err}"
    assert isinstance(err, ValueError)
    assert err.line == _expected_line(text), f"{case_id}: {err}"
    assert needle in err.message, f"{case_id}: {err.message!r}"
    assert str(err).startswith(f"broken.xml:{err.line}"), str(err)
    if cls is ScriptSchemaError:  # the RelaxNG schema itself rejects it (the walk only explains)
        assert not relaxng().validate(etree.fromstring(text.encode()))


def test_there_are_at_least_twenty_hand_written_cases():
    assert len(CASES) >= 20


def test_columns_point_at_the_attribute_even_in_multiline_tags():
    text = "<actor>\n<activities><activity id='a'>\n<clip\n   name='x'\n      speed='1.2.3'/>\n</activity></activities></actor>"
    with pytest.raises(ScriptSchemaError) as info:
        parse(text)
    assert (info.value.line, info.value.column) == (5, 7)
    # an element problem points at the '<' where the tag starts, not where lxml says it ends
    text = "<actor>\n<activities><activity id='a'>\n   <clap\n   name='x'/>\n</activity></activities></actor>"
    with pytest.raises(ScriptSchemaError) as info:
        parse(text)
    assert (info.value.line, info.value.column) == (3, 4)


def test_stage_transition_errors_point_at_their_attribute():
    """An inertial <stage> problem names the attribute's own column (transition, halflife, overlap)."""
    head = "<actor>\n<activities><activity id='a'><sequence>\n"
    for stage, col in (("<stage transition='inertial'  halflife='0'>", 31),
                       ("<stage overlap='9' transition='inertial'>", 8),
                       ("<stage halflife='50'>", 8),
                       ("<stage transition='fade'>", 8)):
        text = head + stage + "<clip name='x'/></stage>\n</sequence></activity></activities></actor>"
        with pytest.raises(ScriptError) as info:
            parse(text)
        assert (info.value.line, info.value.column) == (3, col), (stage, info.value)


def test_inertial_stages_parse_into_the_spec():
    text = ("<actor><activities><activity id='a'><sequence loop='true'>"
            "<stage><clip name='x'/></stage><stage transition='inertial'><clip name='y'/></stage>"
            "<stage transition='inertial' halflife='80'><clip name='z'/></stage>"
            "<stage transition='crossfade' overlap='40'><clip name='x'/></stage>"
            "</sequence></activity></activities></actor>")
    stages = parse(text).activities["a"].root.stages
    assert [(st.transition, st.halflife_ms, st.overlap_ms) for st in stages] == [
        ("crossfade", None, 0.0), ("inertial", None, 0.0), ("inertial", 80.0, 0.0), ("crossfade", None, 40.0)]


def test_clip_not_found_lists_every_search_path(tmp_path):
    script = tmp_path / "s" / "a.xml"
    script.parent.mkdir()
    script.write_text(A.format("\n<clip name='walk.bvh'/>\n"))
    extra = tmp_path / "more"
    with pytest.raises(ClipNotFoundError) as info:
        load_script(script, search_paths=[extra], clip_loader=DefaultClipLoader())
    err = info.value
    assert err.searched == (str(script.parent / "walk.bvh"), str(extra / "walk.bvh"))
    assert (err.path, err.line) == (str(script), 3)
    assert str(script.parent / "walk.bvh") in str(err) and str(extra / "walk.bvh") in str(err)


def test_unreadable_file_is_a_script_error(tmp_path):
    with pytest.raises(ScriptError) as info:
        load_script(tmp_path / "nope.xml")
    assert info.value.path == str(tmp_path / "nope.xml")


# --- hypothesis: mutations of the seed ------------------------------------------------------------

# element -> (open line, close line) in SEED (1-based); self-closed ones close on the same line
ELEMENTS = [("actor", 1, 13), ("activities", 2, 12), ("activity", 3, 11), ("sequence", 4, 10)]
ELEMENTS += [("stage", n, n) for n in STAGE_LINES] + [("clip", n, n) for n in STAGE_LINES]
VOCABULARY = {"actor", "activities", "activity", "sequence", "stage", "clip", "params", "param", "events", "event",
              "define", "blend", "blendspace", "mask", "additive", "speed", "timescale", "use", "bone", "base", "layer",
              "delta"}

tag_names = st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True).filter(lambda t: t not in VOCABULARY)
HYPO = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _with_lines(edits: dict[int, str]) -> str:
    lines = list(SEED_LINES)
    for n, text in edits.items():
        lines[n - 1] = text
    return "\n".join(lines) + "\n"


def _raises_at(text: str, line: int, cls=ScriptError) -> ScriptError:
    try:
        parse(text)
    except ScriptError as err:  # anything else escaping fails the test
        assert isinstance(err, cls), f"{type(err).__name__}: {err}"
        assert err.line == line, f"expected line {line}: {err}\n{text}"
        return err
    raise AssertionError(f"no error for:\n{text}")


@HYPO
@given(st.sampled_from(ELEMENTS), tag_names)
def test_renamed_element(element, new):
    tag, open_line, close_line = element
    edits = {open_line: SEED_LINES[open_line - 1].replace(f"<{tag}", f"<{new}", 1)}
    close = edits.get(close_line, SEED_LINES[close_line - 1]).replace(f"</{tag}>", f"</{new}>", 1)
    edits[close_line] = close
    err = _raises_at(_with_lines(edits), open_line, ScriptSchemaError)
    assert f"<{new}>" in err.message


@HYPO
@given(st.sampled_from(ELEMENTS), tag_names)
def test_unknown_attribute(element, attr):
    tag, line, _ = element
    text = _with_lines({line: SEED_LINES[line - 1].replace(f"<{tag}", f"<{tag} {attr}=\"1\"", 1)})
    err = _raises_at(text, line, ScriptSchemaError)
    assert repr(attr) in err.message and "allowed attributes" in err.message


@HYPO
@given(st.sampled_from([(3, ' id="montage"')] + [(n, re.search(r' name="[^"]*"', SEED_LINES[n - 1]).group(0))
                                                  for n in STAGE_LINES]))
def test_dropped_required_attribute(case):
    line, attr = case
    _raises_at(_with_lines({line: SEED_LINES[line - 1].replace(attr, "")}), line, ScriptSchemaError)


def _is_valid_overlap(s: str) -> bool:
    """Independent reference: an XSD double that is finite and >= 0 (what overlap accepts)."""
    if not re.fullmatch(r"\s*[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?\s*", s):
        return False
    v = float(s)
    return np.isfinite(v) and v >= 0


@HYPO
@given(st.sampled_from(STAGE_LINES), st.text(alphabet="0123456789.-+eEaxINF_ ", min_size=0, max_size=8)
       .filter(lambda s: not _is_valid_overlap(s)))
def test_garbage_overlap(line, garbage):
    _raises_at(_with_lines({line: SEED_LINES[line - 1].replace('overlap="500"', f'overlap="{garbage}"')}), line)


@HYPO
@given(st.text(alphabet="truefalsyno01 TRUE", min_size=0, max_size=6).filter(
    lambda s: s.strip() not in ("true", "false", "1", "0")))
def test_garbage_loop_flag(garbage):
    _raises_at(_with_lines({4: SEED_LINES[3].replace('loop="true"', f'loop="{garbage}"')}), 4, ScriptSchemaError)


@HYPO
@given(st.sampled_from(STAGE_LINES))
def test_dropped_clip_leaves_an_empty_stage(line):
    text = _with_lines({line: re.sub(r"<clip [^>]*/>", "", SEED_LINES[line - 1])})
    err = _raises_at(text, line, ScriptSchemaError)
    assert "<stage> needs a child node" in err.message


@HYPO
@given(st.sampled_from(STAGE_LINES), st.sampled_from(STAGE_LINES))
def test_stage_with_two_clips(line, other):
    clip = re.search(r"<clip [^>]*/>", SEED_LINES[other - 1]).group(0)
    text = _with_lines({line: SEED_LINES[line - 1].replace("</stage>", clip + "</stage>")})
    _raises_at(text, line, ScriptSchemaError)


@HYPO
@given(st.sampled_from(STAGE_LINES), st.from_regex(r"[a-z]{1,6}", fullmatch=True))
def test_clip_that_cannot_be_found(line, stem):
    text = _with_lines({line: re.sub(r'name="[^"]*"', f'name="missing/{stem}.bvh"', SEED_LINES[line - 1])})
    _raises_at(text, line, ClipNotFoundError)


@HYPO
@given(st.sampled_from([(tag, c) for tag, o, c in ELEMENTS if o != c]), tag_names)
def test_swapped_closing_tag(element, new):
    tag, close_line = element
    text = _with_lines({close_line: SEED_LINES[close_line - 1].replace(f"</{tag}>", f"</{new}>")})
    err = _raises_at(text, close_line, ScriptSyntaxError)
    assert "mismatch" in err.message


@HYPO
@given(st.integers(min_value=1, max_value=len(SEED.rstrip()) - 1))
def test_truncated(cut):
    text = SEED[:cut]
    # the error sits where the text stops: the line of its last non-blank character
    _raises_at(text, text.rstrip().count("\n") + 1, ScriptSyntaxError)


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_random_edits_never_escape(data):
    """Arbitrary character edits: the script parses or raises ScriptError with a line; nothing else."""
    text = SEED
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(text) - 1))
        op = data.draw(st.sampled_from(["delete", "insert", "replace"]))
        ch = data.draw(st.sampled_from(list("<>/=\"' a1.-&!?x\n")))
        text = text[:i] + (ch if op != "delete" else "") + text[i + (op != "insert"):]
    try:
        parse(text)
    except ScriptError as err:
        assert err.line is not None and 1 <= err.line <= text.count("\n") + 1, str(err)


# hostile fragments (issue 12), each put where it is valid XML of the right kind so that it reaches
# the stage it attacks: DOCTYPEs and entity amplification in the prolog, numbers beyond the
# documented bounds in attributes, forwarding chains / doubling defines / self-references after
# <actor>, deep nesting and over-long runs in place of a clip; plus stray tokens anywhere
_LAUGHS = "".join(f'<!ENTITY l{i} "{("&l%d;" % (i - 1)) * 10 if i else "lol"}">' for i in range(10))
HOSTILE = {
    "prolog": ['<!DOCTYPE actor>', '<?xml version="1.0"?>\n<!DOCTYPE actor>', f'<!DOCTYPE actor [{_LAUGHS}]>',
               f'<?xml version="1.0"?>\n<!-- x -->\n<!DOCTYPE actor [\n{_LAUGHS}\n]>'],
    "attr": [' fade="1e308"', ' fade="3600001"', ' overlap="1e300"', ' speed="1e39"', ' speed="-1e20"',
             ' start="1e9"', ' duration="1e40"', ' name="&l9;"'],
    "head": ['<params><param name="p" default="1e39"/></params>', '<params><param name="w" default="0 0"/></params>',
             '<define id="d0"><use ref="d0"/></define>',
             "".join(f'<define id="c{i}"><use ref="c{i + 1}"/></define>' for i in range(400))
             + '<define id="c400"><clip name="x"/></define>',
             "".join(f'<define id="b{i}"><blend weights="1 1"><use ref="b{i + 1}"/><use ref="b{i + 1}"/></blend>'
                     f'</define>' for i in range(24)) + '<define id="b24"><clip name="x"/></define>'],
    "node": ['<use ref="c0"/>', '<use ref="b0"/>', '<use ref="d0"/>',
             '<speed scale="1">' * 70 + '<clip name="x"/>' + "</speed>" * 70,
             '<sequence>' + '<stage><clip name="x"/></stage>' * 1030 + '</sequence>',
             '<blend param="w"><clip name="x"/><clip name="y"/></blend>'],
    "anywhere": ["&e;", "&#0;", "<", "&", '"', "<stage>", "</sequence>", "<!DOCTYPE actor>"],
}
_SLOT = {"attr": r"<(?:activities|activity|stage|clip|sequence)\b", "head": r"<actor>", "node": r"<clip [^>]*/>"}


def _edit(data, text: str) -> str:
    slot = data.draw(st.sampled_from(sorted(HOSTILE)))
    frag = data.draw(st.sampled_from(HOSTILE[slot]))
    if slot == "prolog":
        return frag + "\n" + text
    if slot == "anywhere":
        i = data.draw(st.integers(0, len(text)))
        return text[:i] + frag + text[i:]
    spots = list(re.finditer(_SLOT[slot], text))
    if not spots:
        return text
    m = data.draw(st.sampled_from(spots))
    if slot == "node":
        return text[:m.start()] + frag + text[m.end():]
    return text[:m.end()] + frag + text[m.end():]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_hostile_fragments_never_escape(data):
    """Any mix of hostile fragments: the script parses, or raises a ScriptError with a line in the text
    (a DOCTYPE that opens the text: at the DOCTYPE's own line); never another exception."""
    text = SEED
    for _ in range(data.draw(st.integers(1, 3))):
        text = _edit(data, text)
    try:
        parse(text)
    except ScriptError as err:
        assert err.line is not None and 1 <= err.line <= text.count("\n") + 1, str(err)
        head = re.match(r'(?:<\?xml[^>]*\?>|<!--.*?-->|\s)*<!DOCTYPE', text, re.S)
        if head is not None:
            assert err.line == text.count("\n", 0, head.end()) + 1 and "DOCTYPE" in err.message, str(err)


# --- the schema-derived walk agrees with libxml2's RelaxNG verdict -----------------------------------

RICH = """<actor name="r">
  <params><param name="s" default="1"/><param name="w" default="0.5 0.5"/></params>
  <events><event name="e" clip="a" time="0.5"/></events>
  <define id="d"><blendspace param="s" thresholds="0 1"><clip name="a"/><clip name="b"><event name="f" time="0"/></clip></blendspace></define>
  <activities default="x" fade="100">
    <activity id="x" fade="5"><speed scale="s"><use ref="d"/></speed></activity>
    <activity id="y"><mask subtree="Spine" weight="0.5"><base><clip name="a"/></base><layer><clip name="b"/></layer></mask></activity>
    <activity id="z"><additive reference="a" weight="s"><delta><clip name="b"/></delta><base><blend param="w"><clip name="a"/><clip name="b"/></blend></base></additive></activity>
    <activity id="q"><sequence loop="true"><stage><clip name="a"/></stage><stage overlap="10"><timescale scale="2"><clip name="b"/></timescale></stage></sequence></activity>
  </activities>
</actor>"""


def test_rich_document_is_valid_for_both():
    from loci_ecs.script.schema import _diagnose
    from loci_ecs.script.source import SourceMap
    root = etree.fromstring(RICH.encode())
    assert relaxng().validate(etree.ElementTree(root))
    assert _diagnose(root, SourceMap(RICH, root), None) is None
    parse(RICH)


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_walk_matches_relaxng_on_structural_mutations(data):
    """Delete, duplicate, move or rename elements and attributes: the walk flags exactly what RelaxNG rejects."""
    from loci_ecs.script.schema import _diagnose
    from loci_ecs.script.source import SourceMap
    root = etree.fromstring(RICH.encode())
    for _ in range(data.draw(st.integers(1, 3))):
        els = list(root.iter())[1:]
        el = data.draw(st.sampled_from(els))
        op = data.draw(st.sampled_from(["delete", "duplicate", "move", "drop-attr", "rename-attr", "bad-number"]))
        if op == "delete":
            el.getparent().remove(el)
        elif op == "duplicate":
            el.addnext(etree.fromstring(etree.tostring(el, with_tail=False)))
        elif op == "move":
            target = data.draw(st.sampled_from([e for e in root.iter() if e is not el and el not in e.iterancestors()]))
            if el not in target.iterancestors() and target is not el:
                target.append(el)
        elif el.attrib:
            name = data.draw(st.sampled_from(sorted(el.attrib)))
            if op == "drop-attr":
                del el.attrib[name]
            elif op == "rename-attr":
                el.attrib["x" + name] = el.attrib.pop(name)
            else:
                el.attrib[name] = data.draw(st.sampled_from(["abc", "1.2.3", "", "-", "1e", "yes"]))
    text = etree.tostring(root, encoding="unicode")
    root = etree.fromstring(text.encode())
    valid = relaxng().validate(etree.ElementTree(root))
    walked = _diagnose(root, SourceMap(text, root), None)
    event(f"schema-valid={valid}")
    if valid and walked is not None:
        # libxml2 is laxer than XSD about number spelling (it takes "1e"); the walk is not, and the
        # compiler's own number check rejects it: the script still fails (at that attribute, or
        # at an earlier problem the mutations made).
        assert re.search(r"expected a (number|space-separated list of numbers)", walked.message), str(walked)
        with pytest.raises(ScriptError):
            parse(text)
        return
    assert valid == (walked is None), f"relaxng valid={valid}, walk says {walked}\n{text}"
    try:  # and the public entry point raises only ScriptError
        parse(text)
    except ScriptError:
        pass


def test_libxml2_log_translation_fallback():
    """What the walk cannot see is still reported, located, from libxml2's own log."""
    from loci_ecs.script.schema import _translate
    from loci_ecs.script.source import SourceMap
    text = A.format("<sequence>\n<stage overlap='5'></stage>\n</sequence>")
    root = etree.fromstring(text.encode())
    schema = relaxng()
    assert not schema.validate(etree.ElementTree(root))
    err = _translate(list(schema.error_log), root, SourceMap(text, root), "f.xml")
    assert isinstance(err, ScriptSchemaError)
    assert (err.line, err.column) == (3, 1) and "<stage> needs a child node element" in err.message


def test_blend_with_no_children_is_a_schema_error():
    """Found by the mutation test above: the walk must flag an empty <blend> as RelaxNG does."""
    text = ('<actor><activities><activity id="a">\n'
            '<blend weights="1"/>\n'
            '</activity></activities></actor>')
    with pytest.raises(ScriptError) as info:
        parse(text)
    assert info.value.line == 2 and "at least one child node" in info.value.message


def test_an_empty_event_name_is_a_located_script_error(tmp_path):
    """Found by the structural mutation test: the schema allows name="", the marker does not."""
    from loci_ecs.script import ScriptValueError, parse_script

    text = ('<actor>\n<activities><activity id="a"><clip name="procedural:walk">\n'
            '<event name="" time="0.1"/></clip></activity></activities>\n</actor>')
    with pytest.raises(ScriptValueError) as info:
        parse_script(text, base_dir=tmp_path)
    assert info.value.line == 3 and "non-empty event name" in str(info.value)
