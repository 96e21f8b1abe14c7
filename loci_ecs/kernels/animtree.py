"""Anim-tree program kernels: playhead advance and weight propagation, batched over actor rows.

The program is a compiled template's flat post-order node table (see
:mod:`loci_ecs.animtree.template`): the root is the last node and every parent comes after its
children, so walking the table backwards visits parents first. The per-actor walk is inside the
kernels; Python never loops over actors. Scratch arrays sized by the template (never by the actor
count) are passed in by the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from loci_ecs.kernels.blending import WEIGHT_EPS
from loci_ecs.kernels.sampling import clamped_cell
from loci_ecs.kernels.tables import ProgramTables, SequenceTables, StateTables, WeightScratch

__all__ = ["KIND_CLIP", "KIND_BLEND", "KIND_SPACE", "KIND_MASK", "KIND_ADD", "KIND_SEQ", "KIND_SCALE",
           "advance_rows", "weights_rows", "advance_weights_rows", "stage_weights", "active_time", "synced_time", "floor_lift_rows"]

KIND_CLIP, KIND_BLEND, KIND_SPACE, KIND_MASK, KIND_ADD, KIND_SEQ, KIND_SCALE = range(7)


@njit(cache=True, error_model="numpy", inline="always")
def _value(params, a, col, const):
    if col < 0:
        return const
    return np.float64(params[a, col])


@njit(cache=True, error_model="numpy", inline="always")
def _blend_weights(params, a, k, pc, pk, v0, cc, values, kbuf):
    """Normalised child weights of a Blend (``k == KIND_BLEND``) or BlendSpace1D node into ``kbuf[:cc]``."""
    if k == KIND_BLEND:
        tot = 0.0
        for c in range(cc):
            v = _value(params, a, pc + c if pc >= 0 else -1, values[v0 + c] if pc < 0 else 0.0)
            v = v if v > 0.0 else 0.0
            kbuf[c] = v
            tot += v
        for c in range(cc):
            kbuf[c] = kbuf[c] / tot if tot > 1e-12 else 1.0 / cc
        return
    x = _value(params, a, pc, pk)
    for c in range(cc):
        kbuf[c] = 0.0
    if cc == 1 or x <= values[v0]:
        kbuf[0] = 1.0
    elif x >= values[v0 + cc - 1]:
        kbuf[cc - 1] = 1.0
    else:
        i = 0
        while i < cc - 2 and x >= values[v0 + i + 1]:
            i += 1
        u = (x - values[v0 + i]) / (values[v0 + i + 1] - values[v0 + i])
        kbuf[i] = 1.0 - u
        kbuf[i + 1] = u


@njit(cache=True, error_model="numpy")
def _joined_members(params, a, node, sg, scale, program, sub):
    """(weight sum, weighted rate sum, count, rate sum) of the group ``sg`` members under the joined
    blend ``node`` of row ``a``, weighted by their weight in it times ``scale`` (its own weight);
    ``sub`` : scratch for its child weights. A function of its own, not inlined: the advance loop
    stays as small as it was for trees without joined blends (inlined, it measured 10% slower)."""
    cs = program.child_start[node]
    cc = program.child_count[node]
    _blend_weights(params, a, program.kind[node], program.pcol[node], program.pconst[node], program.vstart[node], cc,
                   program.values, sub)
    wsum = 0.0
    fsum = 0.0
    nmem = 0
    usum = 0.0
    for c in range(cc):
        ch = program.children[cs + c]
        lf = program.leaf[ch]
        if lf >= 0 and program.leaf_sync[lf] == sg:
            fr = _value(params, a, program.pcol[ch], program.pconst[ch]) * (program.knot_count[lf] - 1) \
                / program.leaf_duration[lf]
            wsum += scale * sub[c]
            fsum += scale * sub[c] * fr
            nmem += 1
            usum += fr
    return wsum, fsum, nmem, usum


@njit(cache=True, error_model="numpy", inline="always")
def synced_time(phase, knots, start, count):
    """Unwrapped playhead of a synced leaf at group phase ``phase`` (segments):
    ``floor(phase / K) * D + warp(phase mod K)``.

    ``knots[start:start + count]`` are the clip times at phases ``0, 1, ..., K`` (``count = K + 1``;
    the last is the first plus the clip duration D).
    """
    k = count - 1
    t0 = knots[start]
    d = knots[start + k] - t0
    cyc = np.floor(phase / k)
    i, f = clamped_cell(phase - cyc * k, k - 1)
    return cyc * d + knots[start + i] + f * (knots[start + i + 1] - knots[start + i])


@njit(cache=True, error_model="numpy", inline="always")
def active_time(tau, loop, period, start, length):
    """Unwrapped time a stage has played at sequence clock ``tau`` (monotonic in ``tau``).

    Non-looping: ``clip(tau - start, 0, length)``. Looping with period T: the stage has played
    ``c`` whole activations plus the current one, ``c * length + clip(tau - c T - start, 0, length)``
    with ``c = floor((tau - start) / T)``.
    """
    if not loop:
        x = tau - start
        return 0.0 if x < 0.0 else (length if x > length else x)
    c = np.floor((tau - start) / period)
    x = tau - c * period - start
    x = 0.0 if x < 0.0 else (length if x > length else x)
    return c * length + x


@njit(cache=True, error_model="numpy")
def stage_weights(tau, loop, period, total, starts, lengths, overlaps, out):
    """Crossfade weights of a sequence's stages at clock ``tau`` into ``out (S,)`` (sum 1).

    Stage i plays on ``[start_i, start_i + length_i)`` and fades in linearly over its overlap
    ``o_i`` (the previous stage fades out over the same span). Looping: the first stage's overlap
    crossfades the end of the last stage into the next cycle's start; in the very first cycle
    (``0 <= tau < T``) the first stage starts at full weight (nothing played before it).
    """
    s = starts.shape[0]
    if not loop:
        t = 0.0 if tau < 0.0 else (total if tau > total else tau)
        for i in range(s):
            x = t - starts[i]
            if x < 0.0 or (x >= lengths[i] and i != s - 1):
                out[i] = 0.0
                continue
            fin = 1.0
            if i > 0 and overlaps[i] > 0.0:
                fin = min(1.0, x / overlaps[i])
            fout = 1.0
            if i < s - 1 and overlaps[i + 1] > 0.0:
                fout = min(1.0, (lengths[i] - x) / overlaps[i + 1])
            out[i] = fin * fout
        return out
    for i in range(s):
        c = np.floor((tau - starts[i]) / period)
        x = tau - c * period - starts[i]
        if x >= lengths[i] or x < 0.0:
            out[i] = 0.0
            continue
        o_in = overlaps[i]
        o_out = overlaps[(i + 1) % s]
        fin = 1.0
        if o_in > 0.0 and not (i == 0 and c == 0.0):
            fin = min(1.0, x / o_in)
        fout = 1.0
        if o_out > 0.0:
            fout = min(1.0, (lengths[i] - x) / o_out)
        if i == s - 1 and c == -1.0 and tau >= 0.0:
            fout = 0.0  # the "previous cycle" before the first one never played
        out[i] = fin * fout
    return out


@njit(cache=True, error_model="numpy")
def advance_rows(rows, m, dt, state, program, sequences, scratch):
    """:func:`_advance_rows` with the tables given as their NamedTuples or as plain tuples in the
    same field order: plain tuples cross the Python-to-numba boundary about twice as fast (numba
    types a NamedTuple argument field by field on every call), and are named again here."""
    _advance_rows(rows, m, dt, StateTables(*state), ProgramTables(*program), SequenceTables(*sequences),
                  WeightScratch(*scratch))


@njit(cache=True, error_model="numpy")
def _advance_rows(rows, m, dt, state, program, sequences, scratch):
    """Advance the playheads of actor rows ``rows[:m]`` by ``dt`` seconds.

    state : StateTables; program : ProgramTables; sequences : SequenceTables; scratch : WeightScratch
    (see :mod:`loci_ecs.kernels.tables`).

    Leaves outside sequences: ``prev = time; time += dt * rate`` where rate is the product of the
    clip speed and every TimeScale above it (negative plays backwards). Sequence clocks advance
    the same way (non-looping ones clamp to [0, total]); a leaf or sequence inside a stage derives
    its playhead from the enclosing sequence's clock: ``start + rate_inside * active_time``.
    A blend driving a sync group advances the group phase first (parents come before children in
    the backward walk), and its member leaves take ``synced_time`` of it (``spec.SYNC_DOC``).
    """
    params, time, prev_time, seq_time = state.params, state.time, state.prev_time, state.seq_time
    kind, child_start, child_count, children = program.kind, program.child_start, program.child_count, program.children
    pcol, pconst, scol, sconst = program.pcol, program.pconst, program.scol, program.sconst
    node_leaf, node_seq, encl_seq, encl_stage = program.leaf, program.seq, program.encl_seq, program.encl_stage
    seq_loop, seq_period, seq_total = sequences.loop, sequences.period, sequences.total
    seq_stage_off, stage_start, stage_len = sequences.stage_off, sequences.stage_start, sequences.stage_len
    node_sync, leaf_sync, leaf_duration = program.sync, program.leaf_sync, program.leaf_duration
    sync_in = program.sync_in
    knot_start, knot_count, knots, vstart, values = program.knot_start, program.knot_count, program.knots, \
        program.vstart, program.values
    sync_phase = state.sync_phase
    rate, kbuf = scratch.rate, scratch.kbuf
    nn = kind.shape[0]
    for j in range(m):
        a = rows[j]
        rate[nn - 1] = 1.0
        for idx in range(nn - 1, -1, -1):
            r = rate[idx]
            k = kind[idx]
            cs = child_start[idx]
            cc = child_count[idx]
            if k == KIND_CLIP:
                lr = r * _value(params, a, pcol[idx], pconst[idx])
                leaf = node_leaf[idx]
                prev_time[a, leaf] = time[a, leaf]
                es = encl_seq[idx]
                sg = leaf_sync[leaf]
                if sg >= 0:
                    time[a, leaf] = synced_time(sync_phase[a, sg], knots, knot_start[leaf], knot_count[leaf])
                elif es < 0:
                    time[a, leaf] = time[a, leaf] + dt * lr
                else:
                    st = seq_stage_off[es] + encl_stage[idx]
                    at = active_time(seq_time[a, es], seq_loop[es], seq_period[es], stage_start[st], stage_len[st])
                    time[a, leaf] = _value(params, a, scol[idx], sconst[idx]) + lr * at
            elif k == KIND_SEQ:
                sq = node_seq[idx]
                es = encl_seq[idx]
                if es < 0:
                    tau = seq_time[a, sq] + dt * r
                else:
                    st = seq_stage_off[es] + encl_stage[idx]
                    tau = r * active_time(seq_time[a, es], seq_loop[es], seq_period[es], stage_start[st],
                                          stage_len[st])
                if not seq_loop[sq]:
                    tau = 0.0 if tau < 0.0 else (seq_total[sq] if tau > seq_total[sq] else tau)
                seq_time[a, sq] = tau
                for c in range(cc):
                    rate[children[cs + c]] = 1.0
            elif k == KIND_SCALE:
                rate[children[cs]] = r * _value(params, a, pcol[idx], pconst[idx])
            else:
                sg = node_sync[idx]
                if sg >= 0:  # phase += dt * r * (member-weighted mean of speed * K / duration)
                    _blend_weights(params, a, k, pcol[idx], pconst[idx], vstart[idx], cc, values, kbuf)
                    wsum = 0.0
                    fsum = 0.0
                    nmem = 0
                    usum = 0.0
                    for c in range(cc):
                        ch = children[cs + c]
                        lf = node_leaf[ch]
                        if lf >= 0 and leaf_sync[lf] == sg:
                            fr = _value(params, a, pcol[ch], pconst[ch]) * (knot_count[lf] - 1) / leaf_duration[lf]
                            wsum += kbuf[c]
                            fsum += kbuf[c] * fr
                            nmem += 1
                            usum += fr
                        elif sync_in[ch] == sg:  # a synced blend that joined: its members at their weight in it
                            w2, f2, n2, u2 = _joined_members(params, a, ch, sg, kbuf[c], program, kbuf[cc:])
                            wsum += w2
                            fsum += f2
                            nmem += n2
                            usum += u2
                    f = fsum / wsum if wsum > 1e-12 else usum / nmem
                    sync_phase[a, sg] = sync_phase[a, sg] + dt * r * f
                for c in range(cc):
                    rate[children[cs + c]] = r


@njit(cache=True, error_model="numpy")
def advance_weights_rows(rows, m, dt, state, program, sequences, scratch):
    """:func:`advance_rows` then :func:`weights_rows` in one call (tables as NamedTuples or plain
    tuples): the frame's playhead stage crosses the Python-to-numba boundary, which types and
    unboxes every table array, once instead of twice."""
    state, program = StateTables(*state), ProgramTables(*program)
    sequences, scratch = SequenceTables(*sequences), WeightScratch(*scratch)
    _advance_rows(rows, m, dt, state, program, sequences, scratch)
    _weights_rows(rows, m, state, program, sequences, scratch)


@njit(cache=True, error_model="numpy", inline="always")
def _give(child, wgv, gwv, pslot, node_slot, wg, gw, fb):
    wg[child] = wgv
    gw[child] = gwv
    cslot = node_slot[child]
    if cslot >= 0:
        nb = fb.shape[1]
        for b in range(nb):
            fb[cslot, b] = 1.0 if pslot < 0 else fb[pslot, b]


@njit(cache=True, error_model="numpy", inline="always")
def _write_term(a, t, w, pslot, term_mslot, fb, term_w, term_on, term_bw):
    term_w[a, t] = w
    if pslot < 0:
        term_on[a, t] = 1 if w > WEIGHT_EPS else 0
        return 1.0
    ms = term_mslot[t]
    nb = fb.shape[1]
    mx = 0.0
    tot = 0.0
    for b in range(nb):
        v = w * fb[pslot, b]
        term_bw[a, ms, b] = v
        if v > mx:
            mx = v
        tot += fb[pslot, b]
    term_on[a, t] = 1 if mx > WEIGHT_EPS else 0
    return tot / nb


@njit(cache=True, error_model="numpy")
def weights_rows(rows, m, state, program, sequences, scratch):
    """:func:`_weights_rows` with the tables as NamedTuples or plain tuples (see :func:`advance_rows`)."""
    _weights_rows(rows, m, StateTables(*state), ProgramTables(*program), SequenceTables(*sequences),
                  WeightScratch(*scratch))


@njit(cache=True, error_model="numpy")
def _weights_rows(rows, m, state, program, sequences, scratch):
    """Propagate weights top-down for actor rows ``rows[:m]``.

    state : StateTables; program : ProgramTables; sequences : SequenceTables; scratch : WeightScratch.

    Writes, per row: ``term_w`` (scalar weight of each term inside its accumulation group),
    ``term_bw`` (per-bone weights of masked terms), ``term_on`` (skip flags, weight <= WEIGHT_EPS on
    every bone -> 0), ``group_on``, ``add_alpha`` and ``weight`` (each leaf's global scalar weight:
    the product of the path weights, masked stretches counted by their mean over bones, additive
    deltas scaled by their additive weight).
    """
    params, seq_time, weight = state.params, state.seq_time, state.weight
    term_w, term_on, term_bw, group_on, add_alpha = state.term_w, state.term_on, state.term_bw, state.group_on, \
        state.add_alpha
    kind, child_start, child_count, children = program.kind, program.child_start, program.child_count, program.children
    pcol, pconst, vstart, values = program.pcol, program.pconst, program.vstart, program.values
    node_leaf, node_term, node_slot, node_mask = program.leaf, program.term, program.slot, program.mask
    node_seq, node_add, node_group = program.seq, program.add, program.group
    term_mslot, masks = program.term_mslot, program.masks
    add_base_group, add_delta_group = program.add_base_group, program.add_delta_group
    seq_loop, seq_period, seq_total = sequences.loop, sequences.period, sequences.total
    seq_stage_off, seq_n_stages = sequences.stage_off, sequences.n_stages
    stage_start, stage_len, stage_overlap = sequences.stage_start, sequences.stage_len, sequences.stage_overlap
    wg, gw, fb, kbuf = scratch.wg, scratch.gw, scratch.fb, scratch.kbuf
    nn = kind.shape[0]
    nb = fb.shape[1]
    for j in range(m):
        a = rows[j]
        wg[nn - 1] = 1.0
        gw[nn - 1] = 1.0
        group_on[a, 0] = 1
        for idx in range(nn - 1, -1, -1):
            k = kind[idx]
            cs = child_start[idx]
            cc = child_count[idx]
            w = wg[idx]
            g = gw[idx]
            ps = node_slot[idx]
            if k == KIND_CLIP:
                meanf = _write_term(a, node_term[idx], w, ps, term_mslot, fb, term_w, term_on, term_bw)
                weight[a, node_leaf[idx]] = g * meanf
            elif k == KIND_BLEND or k == KIND_SPACE:
                _blend_weights(params, a, k, pcol[idx], pconst[idx], vstart[idx], cc, values, kbuf)
                for c in range(cc):
                    _give(children[cs + c], w * kbuf[c], g * kbuf[c], ps, node_slot, wg, gw, fb)
            elif k == KIND_MASK:
                mw = _value(params, a, pcol[idx], pconst[idx])
                mw = 0.0 if mw < 0.0 else (1.0 if mw > 1.0 else mw)
                base = children[cs]
                layer = children[cs + 1]
                mk = node_mask[idx]
                wg[base] = w
                gw[base] = g
                wg[layer] = w
                gw[layer] = g
                sb = node_slot[base]
                sl = node_slot[layer]
                for b in range(nb):
                    pf = 1.0 if ps < 0 else fb[ps, b]
                    lw = mw * masks[mk, b]
                    fb[sb, b] = pf * (1.0 - lw)
                    fb[sl, b] = pf * lw
            elif k == KIND_ADD:
                t = node_term[idx]
                meanf = _write_term(a, t, w, ps, term_mslot, fb, term_w, term_on, term_bw)
                ad = node_add[idx]
                al = _value(params, a, pcol[idx], pconst[idx])
                add_alpha[a, ad] = al
                on = 1 if (term_on[a, t] == 1 and group_on[a, node_group[idx]] == 1) else 0
                group_on[a, add_base_group[ad]] = on
                group_on[a, add_delta_group[ad]] = 1 if (on == 1 and abs(al) > WEIGHT_EPS) else 0
                _give(children[cs], 1.0, g * meanf, -1, node_slot, wg, gw, fb)
                _give(children[cs + 1], 1.0, g * meanf * al, -1, node_slot, wg, gw, fb)
            elif k == KIND_SEQ:
                sq = node_seq[idx]
                o = seq_stage_off[sq]
                ns = seq_n_stages[sq]
                stage_weights(seq_time[a, sq], seq_loop[sq], seq_period[sq], seq_total[sq],
                              stage_start[o:o + ns], stage_len[o:o + ns], stage_overlap[o:o + ns], kbuf[:ns])
                for c in range(cc):
                    _give(children[cs + c], w * kbuf[c], g * kbuf[c], ps, node_slot, wg, gw, fb)
            else:  # time scale: weights pass through
                _give(children[cs], w, g, ps, node_slot, wg, gw, fb)


@njit(cache=True, error_model="numpy")
def floor_lift_rows(n, weight, sync_phase, lift, out_root):
    """Raise ``out_root[:n, 1]`` by the root sync group's floor lift and move its x, z by the
    planting offsets (``loci_ecs.animtree.lift``).

    weight : (cap, L) f32 leaf weights; sync_phase : (cap, n_sync) f64; lift : LiftTables;
    out_root : (>= n, 3) f32. The pair is the neighbouring members with the largest summed weight,
    ``u`` the second's share; the tables are read bilinearly in (u, phase mod period).
    """
    leaves, table, period, g, plant = lift.leaves, lift.table, lift.period, lift.group, lift.plant
    npair = table.shape[0]
    nu = table.shape[1]
    ns = table.shape[2] - 1
    for a in range(n):
        best = -1.0
        i = 0
        for p in range(npair):
            v = weight[a, leaves[p]] + weight[a, leaves[p + 1]]
            if v > best:
                best = v
                i = p
        u = weight[a, leaves[i + 1]] / best if best > 1e-12 else 0.0
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        k, fu = clamped_cell(u * (nu - 1), nu - 2)  # u in [0, 1]: the lower clamp never binds
        ph = sync_phase[a, g]
        s, fs = clamped_cell((ph - np.floor(ph / period) * period) / period * ns, ns - 1)
        lo = table[i, k, s] + fs * (table[i, k, s + 1] - table[i, k, s])
        hi = table[i, k + 1, s] + fs * (table[i, k + 1, s + 1] - table[i, k + 1, s])
        out_root[a, 1] += lo + fu * (hi - lo)
        for c in range(2):
            lo = plant[i, k, s, c] + fs * (plant[i, k, s + 1, c] - plant[i, k, s, c])
            hi = plant[i, k + 1, s, c] + fs * (plant[i, k + 1, s + 1, c] - plant[i, k + 1, s, c])
            out_root[a, 2 * c] += lo + fu * (hi - lo)
