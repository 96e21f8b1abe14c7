"""Hostile actor scripts: every one is a ScriptError at the right place, never a hang, a
RecursionError or a number that only fails later at spawn time.

Classes covered (each fixed at its root in loci_ecs/script): a DOCTYPE anywhere in the prolog
(refused at its own position, before any entity can expand), ``<use>`` chains and expansions
beyond loci_ecs.limits (depth, expanded node count), numbers beyond the documented bounds
(fades, overlaps, speeds, weights, thresholds, parameter defaults), size limits (file bytes,
elements, children of one element) and reading a FIFO. The clip loader is synthetic.
"""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from loci_ecs import limits
from loci_ecs.animtree import compile_tree
from loci_ecs.motion import SampledClip
from loci_ecs.motion.library import ClipLibrary
from loci_ecs.script import ScriptError, ScriptSyntaxError, ScriptValueError, load_script, parse_script
from loci_ecs.skeleton import Skeleton

BONES = ["Hips", "Spine", "Head"]
SKEL = Skeleton(BONES, [-1, 0, 1], np.ones((3, 3)))
HYPO = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _clip(frames: int = 31) -> SampledClip:  # 1 s
    q = np.zeros((frames, len(BONES), 4))
    q[..., 3] = 1.0
    return SampledClip(1 / 30, q, np.zeros((frames, 3)))


CLIP = _clip()


def loader(name, dirs):
    return SKEL, CLIP


def parse(text):
    return parse_script(text, base_dir="/nonexistent-script-dir", clip_loader=loader)


def raises_at(text: str, line: int, column: int | None = None, cls=ScriptError, needle: str = "") -> ScriptError:
    with pytest.raises(ScriptError) as info:
        parse(text)
    err = info.value
    assert isinstance(err, cls), f"{type(err).__name__}: {err}"
    assert err.line == line, str(err)
    if column is not None:
        assert err.column == column, str(err)
    assert needle.lower() in err.message.lower(), str(err)
    return err


def _pos(text: str, needle: str, nth: int = 0) -> tuple[int, int]:
    """1-based (line, column) of the nth occurrence of needle (the independent reference)."""
    i = -1
    for _ in range(nth + 1):
        i = text.index(needle, i + 1)
    return text.count("\n", 0, i) + 1, i - (text.rfind("\n", 0, i) + 1) + 1


BODY = """<actor>
  <activities>
    <activity id="a"><clip name="c"/></activity>
  </activities>
</actor>
"""


# --- DOCTYPE and entities ------------------------------------------------------------------------

def test_doctype_after_an_xml_declaration_is_refused_at_its_line():
    text = '<?xml version="1.0"?>\n<!DOCTYPE actor>\n' + BODY
    raises_at(text, 2, 1, ScriptSyntaxError, "DOCTYPE")


@HYPO
@given(st.lists(st.sampled_from(["\n", "  ", "<!-- note -->", "<!-- a\nb -->", "<?pi x?>", "\t\n"]), max_size=6),
       st.booleans(), st.booleans())
def test_doctype_is_refused_where_it_stands(prolog, declaration, subset):
    head = '<?xml version="1.0" encoding="UTF-8"?>' if declaration else ""
    doctype = '<!DOCTYPE actor [<!ENTITY x "y">]>' if subset else "<!DOCTYPE actor>"
    text = head + "".join(prolog) + doctype + "\n" + BODY
    line, col = _pos(text, "<!DOCTYPE")
    raises_at(text, line, col, ScriptSyntaxError, "DOCTYPE")


def _laughs(levels: int = 10) -> str:
    ents = '<!ENTITY a0 "lol">' + "".join(f'<!ENTITY a{i} "{("&a%d;" % (i - 1)) * 10}">' for i in range(1, levels))
    return (f'<?xml version="1.0"?>\n<!DOCTYPE actor [\n  {ents}\n]>\n<actor name="&a{levels - 1};">\n'
            f'  <activities><activity id="a"><clip name="c"/></activity></activities>\n</actor>\n')


def test_entity_amplification_is_refused_at_the_doctype_before_any_expansion():
    # before: "Maximum entity amplification factor exceeded" at 1:5, a position inside the expansion
    raises_at(_laughs(), 2, 1, ScriptSyntaxError, "DOCTYPE")


def test_an_undeclared_entity_is_reported_where_it_is_used():
    text = BODY.replace('id="a"', 'id="&nope;"')
    line, col = _pos(text, "&nope;")
    err = raises_at(text, line, None, ScriptSyntaxError)
    assert err.column is not None and abs(err.column - col) <= len("&nope;"), str(err)


# --- <use> chains: depth and expansion -------------------------------------------------------------

def _chain(n: int) -> str:
    """Activity -> use d0 -> define d0 = <speed><use d1/></speed> ... -> d{n-1} = clip: n+1 nodes deep."""
    defs = "\n".join(f'  <define id="d{i}"><speed scale="1"><use ref="d{i + 1}"/></speed></define>' for i in range(n))
    return (f'<actor>\n{defs}\n  <define id="d{n}"><clip name="c"/></define>\n'
            f'  <activities><activity id="x"><use ref="d0"/></activity></activities>\n</actor>\n')


def _plain_chain(n: int) -> str:
    """Defines that only forward to the next one (the 330+ case that hit RecursionError)."""
    defs = "\n".join(f'  <define id="d{i}"><use ref="d{i + 1}"/></define>' for i in range(n))
    return (f'<actor>\n{defs}\n  <define id="d{n}"><clip name="c"/></define>\n'
            f'  <activities><activity id="x"><use ref="d0"/></activity></activities>\n</actor>\n')


def test_a_chain_at_the_depth_limit_parses_and_compiles():
    n = limits.SCRIPT_MAX_DEPTH - 1  # n speed nodes and the clip
    script = parse(_chain(n))
    compile_tree(script.activities["x"], ClipLibrary(SKEL, script.clips))


def test_a_chain_one_deeper_is_a_located_error():
    n = limits.SCRIPT_MAX_DEPTH
    text = _chain(n)  # its last <use> is the first node past the limit
    err = raises_at(text, *_pos(text, f'<use ref="d{n}"'), ScriptValueError, "deep")
    assert str(limits.SCRIPT_MAX_DEPTH) in err.message


def test_nesting_one_deeper_than_the_limit_is_refused_at_the_first_node_too_deep():
    n = limits.SCRIPT_MAX_DEPTH + 1
    text = ('<actor><activities><activity id="a">\n' + "".join('<speed scale="1">\n' for _ in range(n)) +
            '<clip name="c"/>' + "</speed>" * n + "</activity></activities></actor>")
    raises_at(text, *_pos(text, "<speed", n - 1), ScriptValueError, "deep")
    parse(text.replace('<speed scale="1">\n', "", 2).replace("</speed>", "", 2))  # at the limit: fine


@pytest.mark.parametrize("n", [400, 2000])
def test_a_long_forwarding_chain_is_a_script_error_not_a_recursion_error(n):
    with pytest.raises(ScriptError) as info:  # before: RecursionError
        parse(_plain_chain(n))
    assert info.value.line is not None


def test_a_define_reused_deeper_than_its_first_use_is_still_bounded():
    deep = limits.SCRIPT_MAX_DEPTH - 2
    nest = '<speed scale="1">' * deep + '<clip name="c"/>' + "</speed>" * deep
    text = (f'<actor>\n  <define id="d">{nest}</define>\n  <activities>\n'
            f'    <activity id="a"><use ref="d"/></activity>\n'  # depth = SCRIPT_MAX_DEPTH - 1: fine
            f'    <activity id="b"><speed scale="1"><speed scale="1"><use ref="d"/></speed></speed></activity>\n'
            f'  </activities>\n</actor>\n')
    raises_at(text, *_pos(text, "<use", 1), ScriptValueError, "deep")


def test_an_exponential_expansion_is_refused():
    n = 30  # 2**30 nodes once expanded
    defs = "\n".join(f'  <define id="d{i}"><blend weights="1 1"><use ref="d{i + 1}"/><use ref="d{i + 1}"/></blend>'
                     f'</define>' for i in range(n))
    text = (f'<actor>\n{defs}\n  <define id="d{n}"><clip name="c"/></define>\n'
            f'  <activities><activity id="x"><use ref="d0"/></activity></activities>\n</actor>\n')
    # d{i} expands to 2**(n+1-i) - 1 nodes; the deepest (first compiled) one over the limit is reported
    first = max(i for i in range(n) if 2 ** (n + 1 - i) - 1 > limits.SCRIPT_MAX_NODES)
    err = raises_at(text, *_pos(text, "<blend", first), ScriptValueError, "nodes")
    assert str(limits.SCRIPT_MAX_NODES) in err.message


# --- numbers beyond the documented bounds ---------------------------------------------------------

SEQ = """<actor>
  <params><param name="p" default="1"/><param name="w" default="1 1"/></params>
  <activities fade="250">
    <activity id="a" fade="100">
      <sequence>
        <stage overlap="10" duration="500"><clip name="c" speed="1"/></stage>
        <stage><timescale scale="1"><blend weights="1 1"><clip name="c"/><clip name="c"/></blend></timescale></stage>
        <stage><blendspace param="p" thresholds="0 1"><clip name="c"/><clip name="c"/></blendspace></stage>
        <stage><additive reference="c" weight="1"><base><clip name="c"/></base><delta><clip name="c"/></delta></additive></stage>
      </sequence>
    </activity>
  </activities>
</actor>
"""

# (the attribute text to replace, its replacement, the attribute name to point at)
NUMBER_CASES = [
    ('fade="250"', 'fade="1e308"', "fade"),
    ('fade="100"', 'fade="3.7e6"', "fade"),
    ('overlap="10"', 'overlap="1e300"', "overlap"),
    ('duration="500"', 'duration="1e40"', "duration"),
    ('speed="1"', 'speed="1e39"', "speed"),
    ('speed="1"', 'speed="-2e6"', "speed"),
    ('scale="1"', 'scale="1e20"', "scale"),
    ('weights="1 1"', 'weights="1 1e39"', "weights"),
    ('thresholds="0 1"', 'thresholds="0 1e39"', "thresholds"),
    ('weight="1"', 'weight="1e7"', "weight"),
    ('name="p" default="1"', 'name="p" default="1e39"', "default"),
    ('name="w" default="1 1"', 'name="w" default="1 -1e30"', "default"),
]


def test_the_seed_with_every_number_in_bounds_parses():
    parse(SEQ)


@pytest.mark.parametrize("old,new,attr", NUMBER_CASES, ids=[c[1] for c in NUMBER_CASES])
def test_a_number_beyond_its_bound_is_refused_at_its_attribute(old, new, attr):
    assert old in SEQ
    text = SEQ.replace(old, new, 1)
    i = text.index(new) + new.index(f"{attr}=")  # where the attribute's name starts
    line, col = text.count("\n", 0, i) + 1, i - (text.rfind("\n", 0, i) + 1) + 1
    err = raises_at(text, line, col, ScriptValueError, attr)
    assert "cannot run" not in err.message  # caught by the parser, not later by the tree compiler


@HYPO
@given(st.floats(min_value=0.0, max_value=1e300, allow_nan=False))
def test_fades_are_checked_against_max_fade_ms(fade):
    text = SEQ.replace('fade="250"', f'fade="{fade!r}"')
    if fade <= limits.MAX_FADE_MS:
        assert parse(text).fade_ms["a"] == 100.0
    else:
        raises_at(text, *_pos(text, "fade=", 0), ScriptValueError, "fade")


@HYPO
@given(st.floats(min_value=-1e300, max_value=1e300, allow_nan=False))
def test_speeds_are_checked_against_param_limit(speed):
    text = BODY.replace('<clip name="c"/>', f'<clip name="c" speed="{speed!r}"/>')
    if abs(speed) <= limits.PARAM_LIMIT:
        assert parse(text).activities["a"].root.speed == speed
    else:
        raises_at(text, *_pos(text, "speed="), ScriptValueError, "speed")


def test_blend_weight_parameter_defaults_must_be_a_weight_vector():
    text = SEQ.replace('<blend weights="1 1">', '<blend param="w">').replace('default="1 1"', 'default="0 0"')
    raises_at(text, *_pos(text, "<blend"), ScriptValueError, "weight")


@pytest.mark.parametrize("name", ["", "   "])
def test_an_empty_event_name_is_a_located_script_error(name):
    # before: a bare LociValueError from Marker, without file or line (found by the structural fuzz)
    text = BODY.replace('<clip name="c"/>', f'<clip name="c"><event name="{name}" time="0.5"/></clip>')
    raises_at(text, *_pos(text, 'name="' + name + '" time'), ScriptValueError, "event name")


# --- size limits ----------------------------------------------------------------------------------

def _stages(n: int) -> str:
    st_ = "\n".join('<stage><clip name="c"/></stage>' for _ in range(n))
    return f'<actor><activities><activity id="x"><sequence>\n{st_}\n</sequence></activity></activities></actor>'


def test_a_sequence_at_the_children_limit_parses():
    script = parse(_stages(limits.SCRIPT_MAX_CHILDREN))
    assert len(script.activities["x"].root.stages) == limits.SCRIPT_MAX_CHILDREN


def test_one_child_too_many_is_refused_at_that_child():
    n = limits.SCRIPT_MAX_CHILDREN + 1
    text = _stages(n)
    err = raises_at(text, *_pos(text, "<stage", n - 1), ScriptValueError, "children")
    assert str(limits.SCRIPT_MAX_CHILDREN) in err.message


def test_the_node_limit_counts_all_activities_together():
    # e: a blend of m clips (m + 1 nodes); d: a blend of k uses of e; each activity uses d
    k = 4
    m = limits.SCRIPT_MAX_NODES // (4 * k) - 2
    size = 1 + k * (m + 1)
    assert 4 * size <= limits.SCRIPT_MAX_NODES < 5 * size and m <= limits.SCRIPT_MAX_CHILDREN * 2
    half = m // 2  # two nested blends keep every element under the children limit
    clips = '<blend weights="{}">{}</blend>'
    e = clips.format(" ".join(["1"] * (m - half + 1)), '<clip name="c"/>' * (m - half) +
                     clips.format(" ".join(["1"] * (half - 1)), '<clip name="c"/>' * (half - 1)))
    d = clips.format(" ".join(["1"] * k), '<use ref="e"/>' * k)
    acts = "\n".join(f'<activity id="a{j}"><use ref="d"/></activity>' for j in range(5))
    text = f'<actor><define id="e">{e}</define><define id="d">{d}</define><activities>\n{acts}\n</activities></actor>'
    err = raises_at(text, *_pos(text, "<activity", 4), ScriptValueError, "nodes")
    assert str(limits.SCRIPT_MAX_NODES) in err.message
    parse(text.replace('\n<activity id="a4"><use ref="d"/></activity>', ""))  # four: fine


def test_too_many_elements_is_refused():
    per = 1000
    groups = limits.SCRIPT_MAX_ELEMENTS // (2 * per) + 1
    seq = '<sequence>' + '<stage><clip name="c"/></stage>' * per + '</sequence>'
    acts = "\n".join(f'<activity id="a{j}">{seq}</activity>' for j in range(groups))
    with pytest.raises(ScriptValueError, match="elements") as info:
        parse(f"<actor><activities>\n{acts}\n</activities></actor>")
    assert str(limits.SCRIPT_MAX_ELEMENTS) in info.value.message
    assert info.value.line is not None and info.value.line > 1


def test_a_text_beyond_the_byte_limit_is_refused():
    text = BODY.replace("<activities>", "<!--" + " " * limits.SCRIPT_MAX_BYTES + "--><activities>")
    with pytest.raises(ScriptError, match="bytes"):
        parse(text)


def test_a_file_beyond_the_byte_limit_is_refused(tmp_path):
    p = tmp_path / "big.xml"
    p.write_text(BODY.replace("<activities>", "<!--" + " " * limits.SCRIPT_MAX_BYTES + "--><activities>"))
    with pytest.raises(ScriptError, match="bytes") as info:
        load_script(p, clip_loader=loader)
    assert info.value.path == str(p)


# --- files that are not files ---------------------------------------------------------------------

@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_load_script_on_a_fifo_does_not_block(tmp_path):
    fifo = tmp_path / "script.xml"
    os.mkfifo(fifo)
    box: dict = {}

    def run():
        try:
            load_script(fifo, clip_loader=loader)
        except BaseException as exc:  # recorded for the assertions below
            box["exc"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(10.0)
    if t.is_alive():  # unblock the reader so the test process can end, then fail
        with open(fifo, "w") as fh:
            fh.write(BODY)
        t.join(5.0)
        pytest.fail("load_script blocked on a FIFO")
    assert isinstance(box.get("exc"), ScriptError), box
    assert "FIFO" in str(box["exc"]) and box["exc"].path == str(fifo)


def test_load_script_on_a_directory_is_a_script_error(tmp_path):
    with pytest.raises(ScriptError, match="directory"):
        load_script(tmp_path, clip_loader=loader)
