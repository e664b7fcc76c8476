"""The flight envelope's rules, on cells whose heights are given by hand."""

import numpy as np
import pytest

from uavpath.errors import ParameterError
from uavpath.world.envelope import Envelope

INF = np.inf


def env(ground_max, ground_min, roof, clearance=10.0, ceiling=120.0):
    a = lambda v: np.array([[v]], float)  # noqa: E731
    return Envelope(a(ground_max), a(ground_min), a(roof), clearance, ceiling, "test")


def test_a_fixed_altitude_is_blocked_where_ground_or_roof_plus_clearance_reach_it():
    e = env(10.0, 5.0, -INF)
    assert e.blocked_at(20.0)[0, 0]  # ground 10 + clearance 10 reaches 20
    assert not e.blocked_at(20.01)[0, 0]
    assert not e.blocked_at(125.0)[0, 0]  # the lowest ground 5 + the ceiling 120
    assert e.blocked_at(125.01)[0, 0]
    roofed = env(10.0, 5.0, 35.0)
    assert roofed.blocked_at(45.0)[0, 0] and not roofed.blocked_at(45.5)[0, 0]
    assert env(10.0, 5.0, INF).blocked_at(1e4)[0, 0]  # unknown height: as tall as the sky
    with pytest.raises(ParameterError):
        e.blocked_at(float("nan"))


@pytest.mark.parametrize(
    "ground_max, ground_min, roof, band, want",
    [
        (10.0, 5.0, -INF, (30, 120), (4, 12)),  # >= 40 (ground + MIN), <= 125 (min + MAX)
        (10.0, 5.0, 35.0, (30, 120), (5, 12)),  # > 45 (roof + clearance)
        (10.0, 5.0, 40.0, (30, 120), (6, 12)),  # 50 is not above 40 + 10: strictly
        (0.0, 0.0, -INF, (5, 40), (2, 4)),  # > 10 (ground + clearance) beats >= 5
        (100.0, 5.0, -INF, (30, 120), (13, 12)),  # 130 > 125: a slope too steep for the band
        (10.0, 5.0, INF, (30, 120), None),
    ],
)
def test_levels_are_the_band_above_the_ground_and_the_roofs(
    ground_max, ground_min, roof, band, want
):
    floor, ceil = env(ground_max, ground_min, roof).levels(band, 10.0)
    if want is None or want[0] > want[1]:
        assert floor[0, 0] > ceil[0, 0]
    else:
        assert (int(floor[0, 0]), int(ceil[0, 0])) == want


def test_a_band_over_the_ceiling_is_cut_by_it():
    floor, ceil = env(0.0, 0.0, -INF, ceiling=60.0).levels((30, 120), 10.0)
    assert (int(floor[0, 0]), int(ceil[0, 0])) == (3, 6)


def _levels_by_expressions(e, agl, step):
    """The levels as whole-array expressions, the way they were first written (the kept
    reference for the in-place arithmetic)."""
    lo, hi = agl
    with np.errstate(invalid="ignore", over="ignore"):
        k_strict = np.floor(e.lowest() / step) + 1
        k_min = np.ceil((e.ground_max + lo) / step)
        k_max = np.floor(np.minimum(e.ground_min + hi, e.highest()) / step)
    floor = np.maximum(k_strict, k_min)
    bad = ~np.isfinite(floor) | (floor > k_max)
    limit = np.iinfo(np.int32).max // 2
    return (np.where(bad, limit, floor).astype(np.int32),
            np.where(bad, -limit, k_max).astype(np.int32))  # fmt: skip


def test_levels_are_the_expressions_bit_for_bit_and_each_caller_gets_its_own():
    rng = np.random.default_rng(6)
    shape = (300, 400)
    g_min = rng.uniform(-5, 600, shape)
    g_max = g_min + rng.exponential(4.0, shape)
    roof = np.where(rng.random(shape) < 0.4, -INF, g_max + rng.uniform(0, 60, shape))
    roof[rng.random(shape) < 0.05] = INF  # unknown heights, no-fly zones
    e = Envelope(g_max, g_min, roof, 10.0, 120.0, "test")
    for agl, step in [((30, 120), 10.0), ((5.5, 80.25), 2.5), ((0, 120), 7.0)]:
        want = _levels_by_expressions(e, agl, step)
        first = e.levels(agl, step)
        assert all(a.tobytes() == b.tobytes() for a, b in zip(first, want, strict=True))
        assert (first[0] > first[1]).any() and (first[0] <= first[1]).any()
        first[0][:] = 0  # a caller writing into its copy changes nothing for the next
        again = e.levels(agl, step)
        assert all(a.tobytes() == b.tobytes() for a, b in zip(again, want, strict=True))
    # an envelope made from another (replace) has its own levels, not the other's
    import dataclasses

    lower = dataclasses.replace(e, roof_max=np.full(shape, -INF))
    got = lower.levels((30, 120), 10.0)
    want = _levels_by_expressions(lower, (30, 120), 10.0)
    assert all(a.tobytes() == b.tobytes() for a, b in zip(got, want, strict=True))
    assert not np.array_equal(got[0], e.levels((30, 120), 10.0)[0])
