"""Plain-Python references shared by several test files (not collected: no test_ prefix)."""

from __future__ import annotations

import math

import numpy as np


def brute(marker_clip, marker_time, duration, leaf_clip, leaf_loop, prev, cur, weight, thr):
    out = []
    for r in range(prev.shape[0]):
        for l in range(len(leaf_clip)):
            if weight[r, l] < thr:
                continue
            a, b = prev[r, l], cur[r, l]
            if a == b:
                continue
            c = leaf_clip[l]
            d = duration[c]
            for m in np.nonzero(marker_clip == c)[0]:
                t = marker_time[m]
                if leaf_loop[l]:
                    t = t - math.floor(t / d) * d
                    if t >= d:
                        t = 0.0
                    lo = math.floor(min(a, b) / d) - 2
                    hi = math.floor(max(a, b) / d) + 2
                    for k in range(lo, hi + 1):
                        x = t + k * d
                        if (b > a and a < x <= b) or (b < a and b <= x < a):
                            out.append((r, l, m, x))
                else:
                    ca, cb = min(max(a, 0), d), min(max(b, 0), d)
                    if (b > a and ca < t <= cb) or (b < a and cb <= t < ca):
                        out.append((r, l, m, t))
    return sorted(out)
