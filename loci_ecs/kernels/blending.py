"""Weighted quaternion accumulation, normalisation, additive layers and the fused group blend.

Blending follows the seed's design: every contribution adds ``w * sign * q`` into ONE accumulator
per (actor, bone), and the sum is normalised at the end (weights sum to 1; per-bone weights allowed).

Smooth hemisphere alignment. ``q`` and ``-q`` are the same rotation, so each contribution is
aligned to the accumulator's hemisphere. A hard ``sign(dot)`` flips the whole contribution when
``dot`` crosses 0 and the blended bone jumps. Here the sign is ``s = clip(d / eps, -1, 1)`` with
``d = dot(acc / |acc|, q)`` the *normalised* dot and ``eps =`` :data:`HEMISPHERE_EPS`: outside
``|d| < eps`` it is the hard sign, inside it fades linearly through 0, so a contribution that is
crossing the hemisphere boundary fades out and back in instead of flipping. ``eps = 0.1`` touches
only contributions more than ~168.5 degrees away from the accumulated pose. The first
contribution (empty accumulator) always enters with ``s = 1``.

Rest fill. Where a bone's total weight ``W`` is below :data:`REST_FILL_WEIGHT`, the rest rotation
is added with weight ``REST_FILL_WEIGHT - W`` (and the rest root position likewise), so a pose
whose weights vanish fades continuously into the rest pose instead of normalising noise; an
accumulator that cancels to ~0 also becomes the rest rotation.

Translations. Bones with a translation track (``clips.trans_bones``, none for 3-channel
skeletons) blend their local translations as a weighted sum with the same (per-bone) weights as
their rotations, rest-filled like the root position and divided by the total weight.

Skipping. Contributions whose weight is ``<= 0`` for a bone are not sampled for it; terms whose
weight is ``<= WEIGHT_EPS`` for an actor are skipped by the template (see ``term_on``).

Layout (speed only; the values are those of a plain per-bone loop). Clip terms with a scalar
weight (no mask) read ``clips.rotations_soa`` (F, 4, Bp), the library's rotations component-major
with the bones padded by identities to a multiple of 8, and accumulate into a component-major
``acc (5, Bp)``, so LLVM vectorises their loops over bones with no scalar remainder. Their
smooth sign runs in two passes: every bone outside the fade zone (the hard sign, which needs no
``sqrt(|acc|^2)``) in the vector loop, then the few inside it one by one. Masked terms and
additive outputs keep the per-bone loop. The small helpers are inlined at numba IR level
(``inline="always"``): as calls they cost ~180 ns per actor in B1.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

# fast-math without nnan/ninf: the NaN/zero guards below must stay real
_FAST = {"contract", "afn", "arcp", "reassoc", "nsz"}
PARALLEL_CHUNKS = 64  # row chunks of the *_parallel kernels (a constant keeps them cacheable)

from loci_ecs.kernels.sampling import frame_pair
from loci_ecs.kernels.tables import ClipTables, GroupTerms, LeafTables, RestPose, StateTables

__all__ = [
    "HEMISPHERE_EPS", "REST_FILL_WEIGHT", "WEIGHT_EPS",
    "smooth_sign", "blend_group", "blend_group_parallel", "additive_combine", "additive_translations",
]

HEMISPHERE_EPS = 0.1
REST_FILL_WEIGHT = 1e-3
WEIGHT_EPS = 1e-6


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def smooth_sign(d, n2, eps):
    """Continuous sign of ``d = dot(acc, q)`` given ``n2 = |acc|^2``: ``clip(d / (eps |acc|), -1, 1)``.

    An empty accumulator (``n2 ~ 0``) gives 1.
    """
    if n2 <= 1e-30:
        return 1.0
    if d * d >= eps * eps * n2:
        return 1.0 if d > 0.0 else -1.0
    return d / (eps * np.sqrt(n2))


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _finish_filled(acc, out_rot, a, wsum, rest_rot, fill, eps):
    """Per bone: rest fill where ``wsum < fill``, normalise ``acc[:4]``, rest rotation where it cancelled."""
    for b in range(out_rot.shape[1]):
        ax = acc[0, b]
        ay = acc[1, b]
        az = acc[2, b]
        aw = acc[3, b]
        f = fill - wsum[b]
        if f > 0.0:
            rx = rest_rot[b, 0]
            ry = rest_rot[b, 1]
            rz = rest_rot[b, 2]
            rw = rest_rot[b, 3]
            s = f * smooth_sign(ax * rx + ay * ry + az * rz + aw * rw, ax * ax + ay * ay + az * az + aw * aw, eps)
            ax += s * rx
            ay += s * ry
            az += s * rz
            aw += s * rw
        n2 = ax * ax + ay * ay + az * az + aw * aw
        if n2 < 1e-20:
            out_rot[a, b, 0] = rest_rot[b, 0]
            out_rot[a, b, 1] = rest_rot[b, 1]
            out_rot[a, b, 2] = rest_rot[b, 2]
            out_rot[a, b, 3] = rest_rot[b, 3]
        else:
            inv = 1.0 / np.sqrt(n2)
            out_rot[a, b, 0] = ax * inv
            out_rot[a, b, 1] = ay * inv
            out_rot[a, b, 2] = az * inv
            out_rot[a, b, 3] = aw * inv


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _finish_actor(acc, out_rot, out_root, a, acc_root0, acc_root1, acc_root2, wsum, rest_rot, rest_root, fill, eps):
    """Rest fill + normalise the accumulator ``acc[:4] (4, B)`` f64 into row ``a`` of ``out_rot``; root from its sums.

    When every bone's weight reaches ``fill`` (a pose whose weights sum to 1) the bones are
    normalised in one loop over B that LLVM vectorises (in place, a bone that cancelled to ~0
    becomes exactly 0), then copied out; otherwise :func:`_finish_filled` runs per bone. The
    maths is the same either way.
    """
    nb = out_rot.shape[1]
    need = 0
    for b in range(nb):
        need += 1 if fill - wsum[b] > 0.0 else 0
    if need:
        _finish_filled(acc, out_rot, a, wsum, rest_rot, fill, eps)
    else:
        small = 0
        for b in range(acc.shape[1]):  # padded bones too: no scalar remainder
            ax = acc[0, b]
            ay = acc[1, b]
            az = acc[2, b]
            aw = acc[3, b]
            n2 = ax * ax + ay * ay + az * az + aw * aw
            tiny = n2 < 1e-20
            small += 1 if tiny else 0
            inv = 1.0 / np.sqrt(n2)
            inv = 0.0 if tiny else inv
            acc[0, b] = ax * inv
            acc[1, b] = ay * inv
            acc[2, b] = az * inv
            acc[3, b] = aw * inv
        for b in range(nb):
            out_rot[a, b, 0] = acc[0, b]
            out_rot[a, b, 1] = acc[1, b]
            out_rot[a, b, 2] = acc[2, b]
            out_rot[a, b, 3] = acc[3, b]
        if small:
            for b in range(nb):
                if acc[0, b] == 0.0 and acc[1, b] == 0.0 and acc[2, b] == 0.0 and acc[3, b] == 0.0:
                    out_rot[a, b, 0] = rest_rot[b, 0]
                    out_rot[a, b, 1] = rest_rot[b, 1]
                    out_rot[a, b, 2] = rest_rot[b, 2]
                    out_rot[a, b, 3] = rest_rot[b, 3]
    w0 = wsum[0]
    f0 = fill - w0
    if f0 > 0.0:
        acc_root0 += f0 * rest_root[0]
        acc_root1 += f0 * rest_root[1]
        acc_root2 += f0 * rest_root[2]
        w0 = fill
    out_root[a, 0] = acc_root0 / w0
    out_root[a, 1] = acc_root1 / w0
    out_root[a, 2] = acc_root2 / w0


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _finish_trans(tacc, out_trans, a, trans_bones, wsum, rest_trans, fill):
    """Rest fill + divide the translation sums ``tacc (T, 3)`` into row ``a`` of ``out_trans``."""
    for j in range(tacc.shape[0]):
        w = wsum[trans_bones[j]]
        f = fill - w
        if f > 0.0:
            tacc[j, 0] += f * rest_trans[j, 0]
            tacc[j, 1] += f * rest_trans[j, 1]
            tacc[j, 2] += f * rest_trans[j, 2]
            w = fill
        out_trans[a, j, 0] = tacc[j, 0] / w
        out_trans[a, j, 1] = tacc[j, 1] / w
        out_trans[a, j, 2] = tacc[j, 2] / w


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _zero(acc, wsum):
    for b in range(acc.shape[1]):
        wsum[b] = 0.0
        acc[0, b] = 0.0
        acc[1, b] = 0.0
        acc[2, b] = 0.0
        acc[3, b] = 0.0


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _first_clip(rot, f0, f1, u, v, ws, acc, wsum):
    """First contribution of an actor, scalar weight ``ws``: the accumulator is 0, so s = 1 on every bone.

    rot : (F, 4, Bp) f32, the library's rotations component-major (bones padded with the identity to
    Bp = ``acc.shape[1]``), so this loop over bones (and :func:`_add_clip`'s) vectorises."""
    for b in range(acc.shape[1]):
        qx = v * rot[f0, 0, b] + u * rot[f1, 0, b]
        qy = v * rot[f0, 1, b] + u * rot[f1, 1, b]
        qz = v * rot[f0, 2, b] + u * rot[f1, 2, b]
        qw = v * rot[f0, 3, b] + u * rot[f1, 3, b]
        s = ws / np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        acc[0, b] = s * qx
        acc[1, b] = s * qy
        acc[2, b] = s * qz
        acc[3, b] = s * qw
        wsum[b] = ws


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _add_smooth(acc, b, qx, qy, qz, qw, w, eps):
    """Add ``w`` times the unit quaternion along ``(qx, qy, qz, qw)`` (not normalised) to bone ``b``
    of the component-major accumulator ``acc (5, Bp)``, signed by :func:`smooth_sign` against it."""
    inv = 1.0 / np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    ax = acc[0, b]
    ay = acc[1, b]
    az = acc[2, b]
    aw = acc[3, b]
    d = (ax * qx + ay * qy + az * qz + aw * qw) * inv
    s = w * inv * smooth_sign(d, ax * ax + ay * ay + az * az + aw * aw, eps)
    acc[0, b] = ax + s * qx
    acc[1, b] = ay + s * qy
    acc[2, b] = az + s * qz
    acc[3, b] = aw + s * qw


@njit(cache=True, error_model="numpy", fastmath=_FAST, inline="always")
def _add_clip(rot, f0, f1, u, v, ws, acc, wsum, eps):
    """A further contribution with scalar weight ``ws``.

    The loop over bones vectorises with the hard sign (``|d| >= eps |acc|``, or an empty
    accumulator: :func:`smooth_sign`'s outer cases), which needs no square root of ``|acc|^2``;
    a bone inside the fade zone is left alone and flagged in ``acc[4]``, and only when some bone
    is flagged does a second loop add those bones with the full :func:`smooth_sign`. The values
    are the same as one loop with :func:`smooth_sign`.
    """
    e2 = eps * eps
    nb = acc.shape[1]
    zone = 0
    for b in range(nb):
        qx = v * rot[f0, 0, b] + u * rot[f1, 0, b]
        qy = v * rot[f0, 1, b] + u * rot[f1, 1, b]
        qz = v * rot[f0, 2, b] + u * rot[f1, 2, b]
        qw = v * rot[f0, 3, b] + u * rot[f1, 3, b]
        inv = 1.0 / np.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        ax = acc[0, b]
        ay = acc[1, b]
        az = acc[2, b]
        aw = acc[3, b]
        d = (ax * qx + ay * qy + az * qz + aw * qw) * inv
        n2 = ax * ax + ay * ay + az * az + aw * aw
        empty = n2 <= 1e-30
        fade = (d * d < e2 * n2) & (n2 > 1e-30)
        hard = 1.0 if (d > 0.0) | empty else -1.0
        s = 0.0 if fade else ws * inv * hard
        zone += 1 if fade else 0
        acc[4, b] = 1.0 if fade else 0.0
        acc[0, b] = ax + s * qx
        acc[1, b] = ay + s * qy
        acc[2, b] = az + s * qz
        acc[3, b] = aw + s * qw
        wsum[b] += ws
    if zone:
        for b in range(nb):
            if acc[4, b] == 0.0:
                continue
            qx = v * rot[f0, 0, b] + u * rot[f1, 0, b]
            qy = v * rot[f0, 1, b] + u * rot[f1, 1, b]
            qz = v * rot[f0, 2, b] + u * rot[f1, 2, b]
            qw = v * rot[f0, 3, b] + u * rot[f1, 3, b]
            _add_smooth(acc, b, qx, qy, qz, qw, ws, eps)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def _blend_group_rows(lo, hi, g, clips, leaves, terms, state, rest, wsum, acc, tacc, out_rot, out_root, out_trans):
    """:func:`blend_group` for rows [lo, hi) (the shared body of the serial and parallel kernels)."""
    lib_rot, lib_root, clip_offset = clips.rotations, clips.root_positions, clips.offset
    soa = clips.rotations_soa
    lib_trans, trans_bones, buf_trans, rest_trans = clips.translations, clips.trans_bones, state.buf_trans, \
        rest.translations
    nt = trans_bones.shape[0]
    clip_n_frames, clip_frame_time, clip_duration = clips.n_frames, clips.frame_time, clips.duration
    leaf_clip, leaf_loop = leaves.clip, leaves.loop
    term_kind, term_ref, term_index, term_mslot = terms.kind, terms.ref, terms.index, terms.mslot
    time, term_w, term_on, term_bw, group_on = state.time, state.term_w, state.term_on, state.term_bw, state.group_on
    bufs, buf_root = state.bufs, state.buf_root
    rest_rot, rest_root, fill, eps = rest.rotations, rest.root, rest.fill, rest.eps
    nb = lib_rot.shape[1]
    nterms = term_kind.shape[0]
    for a in range(lo, hi):
        if group_on[a, g] == 0:
            continue
        r0x = 0.0
        r0y = 0.0
        r0z = 0.0
        empty = True
        for j in range(nt):
            tacc[j, 0] = 0.0
            tacc[j, 1] = 0.0
            tacc[j, 2] = 0.0
        for k in range(nterms):
            ti = term_index[k]
            if term_on[a, ti] == 0:
                continue
            ws = term_w[a, ti]
            ms = term_mslot[k]
            if term_kind[k] == 0:
                leaf = term_ref[k]
                c = leaf_clip[leaf]
                i0, i1, u = frame_pair(time[a, leaf], clip_duration[c], leaf_loop[leaf], clip_n_frames[c],
                                       clip_frame_time[c])
                f0 = clip_offset[c] + i0
                f1 = clip_offset[c] + i1
                v = 1.0 - u
                if empty and ms >= 0:
                    _zero(acc, wsum)
                if ms < 0 and empty:
                    _first_clip(soa, f0, f1, u, v, ws, acc, wsum)
                elif ms < 0:
                    _add_clip(soa, f0, f1, u, v, ws, acc, wsum, eps)
                else:
                    for b in range(nb):
                        w = term_bw[a, ms, b]
                        if w <= 0.0:
                            continue
                        qx = v * lib_rot[f0, b, 0] + u * lib_rot[f1, b, 0]
                        qy = v * lib_rot[f0, b, 1] + u * lib_rot[f1, b, 1]
                        qz = v * lib_rot[f0, b, 2] + u * lib_rot[f1, b, 2]
                        qw = v * lib_rot[f0, b, 3] + u * lib_rot[f1, b, 3]
                        _add_smooth(acc, b, qx, qy, qz, qw, w, eps)
                        wsum[b] += w
                for j in range(nt):
                    w = ws if ms < 0 else term_bw[a, ms, trans_bones[j]]
                    if w > 0.0:
                        tacc[j, 0] += w * (v * lib_trans[f0, j, 0] + u * lib_trans[f1, j, 0])
                        tacc[j, 1] += w * (v * lib_trans[f0, j, 1] + u * lib_trans[f1, j, 1])
                        tacc[j, 2] += w * (v * lib_trans[f0, j, 2] + u * lib_trans[f1, j, 2])
                w0 = ws if ms < 0 else term_bw[a, ms, 0]
                if w0 > 0.0:
                    r0x += w0 * (v * lib_root[f0, 0] + u * lib_root[f1, 0])
                    r0y += w0 * (v * lib_root[f0, 1] + u * lib_root[f1, 1])
                    r0z += w0 * (v * lib_root[f0, 2] + u * lib_root[f1, 2])
                empty = False
            else:
                src = term_ref[k]
                if empty:
                    _zero(acc, wsum)
                for b in range(nb):
                    w = ws if ms < 0 else term_bw[a, ms, b]
                    if w <= 0.0:
                        continue
                    qx = bufs[src, a, b, 0]
                    qy = bufs[src, a, b, 1]
                    qz = bufs[src, a, b, 2]
                    qw = bufs[src, a, b, 3]
                    ax = acc[0, b]
                    ay = acc[1, b]
                    az = acc[2, b]
                    aw = acc[3, b]
                    s = w * smooth_sign(ax * qx + ay * qy + az * qz + aw * qw, ax * ax + ay * ay + az * az + aw * aw, eps)
                    acc[0, b] = ax + s * qx
                    acc[1, b] = ay + s * qy
                    acc[2, b] = az + s * qz
                    acc[3, b] = aw + s * qw
                    wsum[b] += w
                for j in range(nt):
                    w = ws if ms < 0 else term_bw[a, ms, trans_bones[j]]
                    if w > 0.0:
                        tacc[j, 0] += w * buf_trans[src, a, j, 0]
                        tacc[j, 1] += w * buf_trans[src, a, j, 1]
                        tacc[j, 2] += w * buf_trans[src, a, j, 2]
                w0 = ws if ms < 0 else term_bw[a, ms, 0]
                if w0 > 0.0:
                    r0x += w0 * buf_root[src, a, 0]
                    r0y += w0 * buf_root[src, a, 1]
                    r0z += w0 * buf_root[src, a, 2]
                empty = False
        if empty:
            _zero(acc, wsum)
        _finish_actor(acc, out_rot, out_root, a, r0x, r0y, r0z, wsum, rest_rot, rest_root, fill, eps)
        if nt:
            _finish_trans(tacc, out_trans, a, trans_bones, wsum, rest_trans, fill)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def blend_group(n, g, clips, leaves, terms, state, rest, wsum, acc, tacc, out_rot, out_root, out_trans):
    """Sample + accumulate + normalise one accumulation group ``g`` of a template, rows [0, n).

    clips : ClipTables; leaves : LeafTables; terms : GroupTerms of group ``g``; state : StateTables;
    rest : RestPose (see :mod:`loci_ecs.kernels.tables`). Each table may also be a plain tuple in
    its NamedTuple's field order: plain tuples cross the Python-to-numba boundary about twice as
    fast, and are named again here.
    The group's terms (in post-order) are clip leaves (``terms.kind 0``, ``terms.ref`` = leaf) or
    the outputs of additive sub-groups (``kind 1``, ``ref`` = buffer index into ``state.bufs``).
    Rows whose group is inactive (``state.group_on``) are left untouched.
    wsum : (Bp,) f64, acc : (5, Bp) f64 (component-major; row 4 flags bones for a second pass) and
    tacc : (T, 3) f64 scratch (one actor's accumulators, float64); Bp = ``clips.rotations_soa.shape[2]`` >= B.
    out_rot : (>=n, B, 4) f32 or f64, out_root : (>=n, 3) f32 or f64, out_trans : (>=n, T, 3) f32 or
    f64 (may be one of ``state.bufs`` / ``buf_root`` / ``buf_trans``).
    """
    _blend_group_rows(0, n, g, ClipTables(*clips), LeafTables(*leaves), GroupTerms(*terms), StateTables(*state),
                      RestPose(*rest), wsum, acc, tacc, out_rot, out_root, out_trans)


@njit(cache=True, error_model="numpy", fastmath=_FAST, parallel=True)
def blend_group_parallel(n, g, clips, leaves, terms, state, rest, wsum, acc, tacc, out_rot, out_root, out_trans):
    """:func:`blend_group` with rows split into ``PARALLEL_CHUNKS`` chunks shared out over numba's
    threads; each chunk gets its own ``wsum``/``acc``/``tacc`` scratch (three (B,)/(T,)-sized arrays per chunk per
    call, never per actor)."""
    clips, leaves, terms = ClipTables(*clips), LeafTables(*leaves), GroupTerms(*terms)
    state, rest = StateTables(*state), RestPose(*rest)  # NamedTuples or plain tuples (see blend_group)
    chunks = min(PARALLEL_CHUNKS, max(n, 1))
    for c in prange(chunks):
        lo = c * n // chunks
        hi = (c + 1) * n // chunks
        w = np.empty_like(wsum)
        ac = np.empty_like(acc)
        tc = np.empty_like(tacc)
        _blend_group_rows(lo, hi, g, clips, leaves, terms, state, rest, w, ac, tc, out_rot, out_root, out_trans)


@njit(cache=True, error_model="numpy", fastmath=_FAST)
def additive_combine(n, base_group, delta_group, group_on, alpha, ref_rot, ref_root, base_rot, base_root,
                     delta_rot, delta_root):
    """``base = base * (ref^-1 * delta)^alpha`` per bone and ``root += alpha (delta_root - ref_root)``.

    alpha : (>=n,) f64 additive weight per actor; ref_rot : (B, 4) f32 and ref_root : (3,) f32, the
    reference clip's first frame; base_rot/delta_rot : (>=n, B, 4); base_root/delta_root : (>=n, 3)
    (float32 or float64; the maths is float64). Translated bones: :func:`additive_translations`.
    The power is exact (axis-angle scaled by alpha); rows whose delta group is off keep the base.
    """
    nb = base_rot.shape[1]
    for a in range(n):
        if group_on[a, base_group] == 0 or group_on[a, delta_group] == 0:
            continue
        al = np.float64(alpha[a])  # float64 maths: float32 here was amplified by later smooth-sign blends
        for b in range(nb):
            # delta = conj(ref) * d
            rx = -np.float64(ref_rot[b, 0])
            ry = -np.float64(ref_rot[b, 1])
            rz = -np.float64(ref_rot[b, 2])
            rw = np.float64(ref_rot[b, 3])
            dx = np.float64(delta_rot[a, b, 0])
            dy = np.float64(delta_rot[a, b, 1])
            dz = np.float64(delta_rot[a, b, 2])
            dw = np.float64(delta_rot[a, b, 3])
            x = rw * dx + rx * dw + ry * dz - rz * dy
            y = rw * dy - rx * dz + ry * dw + rz * dx
            z = rw * dz + rx * dy - ry * dx + rz * dw
            w = rw * dw - rx * dx - ry * dy - rz * dz
            if w < 0.0:
                x = -x
                y = -y
                z = -z
                w = -w
            sn = np.sqrt(x * x + y * y + z * z)
            half = np.arctan2(sn, w)
            if sn > 1e-12:
                k = np.sin(al * half) / sn
                x *= k
                y *= k
                z *= k
                w = np.cos(al * half)
            else:
                x *= al
                y *= al
                z *= al
                w = 1.0
            bx = np.float64(base_rot[a, b, 0])
            by = np.float64(base_rot[a, b, 1])
            bz = np.float64(base_rot[a, b, 2])
            bw = np.float64(base_rot[a, b, 3])
            ox = bw * x + bx * w + by * z - bz * y
            oy = bw * y - bx * z + by * w + bz * x
            oz = bw * z + bx * y - by * x + bz * w
            ow = bw * w - bx * x - by * y - bz * z
            inv = 1.0 / np.sqrt(ox * ox + oy * oy + oz * oz + ow * ow)
            base_rot[a, b, 0] = ox * inv
            base_rot[a, b, 1] = oy * inv
            base_rot[a, b, 2] = oz * inv
            base_rot[a, b, 3] = ow * inv
        for k in range(3):
            base_root[a, k] = np.float64(base_root[a, k]) + al * (np.float64(delta_root[a, k]) - np.float64(ref_root[k]))



@njit(cache=True, error_model="numpy", fastmath=_FAST)
def additive_translations(n, base_group, delta_group, group_on, alpha, ref_trans, base_trans, delta_trans):
    """The translation part of :func:`additive_combine`: ``trans += alpha (delta_trans - ref_trans)``.

    ref_trans : (T, 3) f32, the reference clip's first frame; base_trans/delta_trans : (>=n, T, 3)
    (float32 or float64). Called only for libraries with translation tracks (T > 0).
    """
    nt = ref_trans.shape[0]
    for a in range(n):
        if group_on[a, base_group] == 0 or group_on[a, delta_group] == 0:
            continue
        al = np.float64(alpha[a])
        for j in range(nt):
            for k in range(3):
                base_trans[a, j, k] = np.float64(base_trans[a, j, k]) + al * (np.float64(delta_trans[a, j, k])
                                                                              - np.float64(ref_trans[j, k]))
